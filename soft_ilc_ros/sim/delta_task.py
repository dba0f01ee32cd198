# Copyright 2026 soft_ilc_ros maintainers
#
# Redistribution and use in source and binary forms, with or without
# modification, are permitted provided that the following conditions are met:
#
#    * Redistributions of source code must retain the above copyright
#      notice, this list of conditions and the following disclaimer.
#
#    * Redistributions in binary form must reproduce the above copyright
#      notice, this list of conditions and the following disclaimer in the
#      documentation and/or other materials provided with the distribution.
#
#    * Neither the name of the copyright holder nor the names of its
#      contributors may be used to endorse or promote products derived from
#      this software without specific prior written permission.
#
# THIS SOFTWARE IS PROVIDED BY THE COPYRIGHT HOLDERS AND CONTRIBUTORS "AS IS"
# AND ANY EXPRESS OR IMPLIED WARRANTIES, INCLUDING, BUT NOT LIMITED TO, THE
# IMPLIED WARRANTIES OF MERCHANTABILITY AND FITNESS FOR A PARTICULAR PURPOSE
# ARE DISCLAIMED. IN NO EVENT SHALL THE COPYRIGHT HOLDER OR CONTRIBUTORS BE
# LIABLE FOR ANY DIRECT, INDIRECT, INCIDENTAL, SPECIAL, EXEMPLARY, OR
# CONSEQUENTIAL DAMAGES (INCLUDING, BUT NOT LIMITED TO, PROCUREMENT OF
# SUBSTITUTE GOODS OR SERVICES; LOSS OF USE, DATA, OR PROFITS; OR BUSINESS
# INTERRUPTION) HOWEVER CAUSED AND ON ANY THEORY OF LIABILITY, WHETHER IN
# CONTRACT, STRICT LIABILITY, OR TORT (INCLUDING NEGLIGENCE OR OTHERWISE)
# ARISING IN ANY WAY OUT OF THE USE OF THIS SOFTWARE, EVEN IF ADVISED OF THE
# POSSIBILITY OF SUCH DAMAGE.


"""
Paper Experiment 4 (Sec. IV-D, Figs. 11-13): the qbdelta's rest-to-rest task through obstacles.

The scene (base frame of :mod:`soft_ilc_ros.model.delta`: origin at the centre of the motor
plane, ``z`` up, the plate below; the MuJoCo world is this frame raised by ``base_height``):

* the end-effector carries a tool, a rod of radius ``tool_radius`` hanging ``tool_length`` below
  the plate (the gripper of the real robot); the task is about its tip;
* T1, T2: the targets, plate-centre positions at the working height, the tool tip
  ``tip_clearance`` above a red dot;
* O1: two vertical columns either side of the path, the tool passes between them (the plate
  passes over their tops);
* O2: a barricade across the path, the tool jumps over it.

The desired end-effector motion (the demonstration) rests at T1 for ``hold_start``, moves along
``y`` for ``move_time`` (a minimum-jerk time law along a straight line in ``y``; the height rises
by ``jump_height`` in a smooth ``sin^4`` bump centred on O2, after the tool has left O1's
columns), and rests at T2 for ``hold_end``.  It is turned into joint space by the inverse
kinematics (:func:`~soft_ilc_ros.model.delta.inverse_kinematics`) and sampled into the CSV
format of :class:`~soft_ilc_ros.ilc.trajectory.SampledTrajectory` (the quintic spline through
the samples makes the derivatives exact).  The stiffness input d(t) (the same on every joint) is
``d_stiff`` while positioning over the targets and ``d_soft`` while passing the obstacles, with
``ramp`` s linear transitions.

The obstacles sit where the desired tool path clears them by ``margin`` or more, while the first
trial -- the initial guess r^0 of (11), which ignores the gravity change along the path and the
coupling of the parallel structure, with the soft feedback of R = 3 -- sags and lags into them
(measured in ``test/unit/test_delta_task.py``).

:func:`evaluate_task` tells from a trial's tool-tip path and per-obstacle contact forces whether
the task was done: passed between O1's columns without touching them, cleared O2 without
touching it, and stopped within ``tolerance`` (5 mm) of T2.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
from typing import Sequence

import numpy as np

from soft_ilc_ros.model.delta import inverse_kinematics, QBDELTA
from soft_ilc_ros.sim.config import QBMOVE_CURRENT_LIMIT, QBMOVE_ENCODER_RESOLUTION
from soft_ilc_ros.sim.mujoco_robot import DeltaConfig, MujocoObstacle, PLATE_HALF_HEIGHT

__all__ = ['Exp4Task', 'EXP4', 'evaluate_task', 'exp4_robot', 'write_task_files']

#: Names of the obstacle geoms of each obstacle.
O1_GEOMS = ('O1_left', 'O1_right')
O2_GEOMS = ('O2',)


@dataclass(frozen=True)
class Exp4Task:
    """
    Geometry and timing of Experiment 4 (lengths in m, base frame; times in s; d in rad).

    Attributes
    ----------
    z_work : float
        Plate-centre height of the targets and of the passage through O1.
    x_T1, y_T1, y_T2 : float
        Targets T1 at ``(x_T1, y_T1, z_work)``, T2 at ``(0, y_T2, z_work)``: the path swerves
        from ``x_T1`` into the line ``x = 0`` before O1 (so it enters O1 on a curve).
    tool_length, tool_radius : float
        The tool below the plate (see :class:`~soft_ilc_ros.sim.mujoco_robot.DeltaConfig`).
    y_O1, column_gap, column_radius, column_top : float
        O1: columns at ``y_O1``, centres ``+-column_gap / 2`` in ``x``; their tops
        ``column_top`` below the plate's lower face at ``z_work``.
    y_O2, barricade_half_width, barricade_thickness, barricade_top : float
        O2: a box at ``y_O2`` spanning ``+-barricade_half_width`` in ``x``; its top
        ``barricade_top`` above the tool tip at ``z_work``.
    jump_height : float
        Rise of the plate over O2.
    hold_start, move_time, hold_end : float
        Rest at T1, motion, rest at T2.
    d_stiff, d_soft, ramp : float
        Stiffness input over the targets, past the obstacles, duration of the transitions.
    base_height : float
        Motor plane above the world floor (qbdelta.urdf: 0.45).
    tolerance : float
        Largest final distance of the plate centre from T2 for a successful task (5 mm).

    """

    z_work: float = -0.16
    x_T1: float = 0.03
    y_T1: float = -0.06
    y_T2: float = 0.06
    tool_length: float = 0.04
    tool_radius: float = 0.005
    y_O1: float = -0.03
    column_gap: float = 0.026
    column_radius: float = 0.006
    column_top: float = 0.012
    y_O2: float = 0.018
    barricade_half_width: float = 0.05
    barricade_thickness: float = 0.006
    barricade_top: float = 0.012
    jump_height: float = 0.03
    hold_start: float = 1.0
    move_time: float = 3.5
    hold_end: float = 1.5
    d_stiff: float = 0.45
    d_soft: float = 0.0
    ramp: float = 0.4
    base_height: float = 0.45
    tolerance: float = 0.005

    # -- geometry
    @property
    def T1(self) -> np.ndarray:
        """Return the start target (plate centre), shape (3,)."""
        return np.array([self.x_T1, self.y_T1, self.z_work])

    @property
    def T2(self) -> np.ndarray:
        """Return the goal target (plate centre), shape (3,)."""
        return np.array([0.0, self.y_T2, self.z_work])

    @property
    def duration(self) -> float:
        """Return the trial duration t_f."""
        return self.hold_start + self.move_time + self.hold_end

    def tip_offset(self) -> float:
        """Distance of the tool tip below the plate centre."""
        return PLATE_HALF_HEIGHT + self.tool_length

    def obstacles(self) -> tuple:
        """O1's columns and O2's barricade as MuJoCo geometry (world frame)."""
        zb = self.base_height
        plate_bottom = zb + self.z_work - PLATE_HALF_HEIGHT
        top1 = plate_bottom - self.column_top
        tip = zb + self.z_work - self.tip_offset()
        top2 = tip + self.barricade_top
        cols = tuple(MujocoObstacle(name, 'cylinder', (self.column_radius, 0.5 * top1),
                                    (sx * 0.5 * self.column_gap, self.y_O1, 0.5 * top1))
                     for name, sx in zip(O1_GEOMS, (-1.0, 1.0)))
        bar = MujocoObstacle(O2_GEOMS[0], 'box', (self.barricade_half_width,
                                                  0.5 * self.barricade_thickness, 0.5 * top2),
                             (0.0, self.y_O2, 0.5 * top2))
        return cols + (bar,)

    # -- the demonstration
    def _y_of_s(self, s):
        return self.y_T1 + (self.y_T2 - self.y_T1) * s

    def _s_of_y(self, y) -> float:
        return (y - self.y_T1) / (self.y_T2 - self.y_T1)

    def _x_of_s(self, s):
        # the swerve ends (x = 0) where the tool reaches the columns' front
        s_x = self._s_of_y(self.y_O1 - self.column_radius - self.tool_radius - 0.002)
        w = np.clip(s / s_x, 0.0, 1.0)
        return self.x_T1 * (1.0 - w ** 3 * (10.0 - 15.0 * w + 6.0 * w * w))

    def _bump_window(self) -> tuple:
        """Path parameter interval of the jump: leave O1 first, peak over O2."""
        span = self.y_T2 - self.y_T1
        s_clear = (self.y_O1 + self.column_radius + self.tool_radius + 0.004 - self.y_T1) / span
        s_peak = (self.y_O2 - self.y_T1) / span
        half = s_peak - s_clear
        return s_peak - half, s_peak + half

    def path(self, t) -> np.ndarray:
        """Desired plate-centre position p(t) (N, 3) of the demonstration."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        u = np.clip((t - self.hold_start) / self.move_time, 0.0, 1.0)
        s = u ** 3 * (10.0 - 15.0 * u + 6.0 * u * u)             # minimum-jerk time law
        sa, sb = self._bump_window()
        w = np.clip((s - sa) / (sb - sa), 0.0, 1.0)
        bump = np.sin(math.pi * w) ** 4
        return np.column_stack([self._x_of_s(s), self._y_of_s(s),
                                self.z_work + self.jump_height * bump])

    def hand_path(self, h: float = 1e-4):
        """
        Return the demonstration as a scripted hand's end-effector path ``path(t) -> (p, pd)``.

        ``p`` (3,) is :meth:`path` (plate centre, m) and ``pd`` its central difference over
        ``h`` s (exactly 0 at rest); ``path.duration`` is :attr:`duration`.  Turned into joint
        space by :func:`~soft_ilc_ros.experiment.teach.cartesian_path` with the Delta IK, it is
        the hand of ``soft-ilc teach`` on the Exp. 4 scene.
        """
        def path(t: float):
            p = self.path(t)[0]
            if t <= self.hold_start or t >= self.hold_start + self.move_time:
                return p, np.zeros(3)
            return p, (self.path(t + h)[0] - self.path(t - h)[0]) / (2.0 * h)

        path.duration = self.duration
        return path

    def joint_samples(self, rate: float = 100.0) -> tuple:
        """Return ``t, q`` (N,), (N, 3): the demonstration sampled and solved by the IK."""
        n = int(round(self.duration * rate))
        t = np.arange(n + 1) / rate
        return t, inverse_kinematics(self.path(t), QBDELTA)

    def stiffness_knots(self) -> tuple:
        """Return ``times, values`` (K,), (K, 3) of the piecewise-linear d(t)."""
        t1, t2 = self.hold_start, self.hold_start + self.move_time
        times = [0.0, max(t1 - self.ramp, 0.0), t1, t2, t2 + self.ramp, self.duration]
        d = [self.d_stiff, self.d_stiff, self.d_soft, self.d_soft, self.d_stiff, self.d_stiff]
        return np.array(times), np.repeat(np.array(d)[:, None], 3, axis=1)


#: The task of config/paper_exp4_delta.yaml.
EXP4 = Exp4Task()


def exp4_robot(task: Exp4Task = EXP4, obstacles: bool = True, **kw) -> DeltaConfig:
    """
    Return the qbdelta of Experiment 4: the lab imperfections of the serial presets, the tool.

    As the serial lab presets: 10 ms motor servo lag, 8 rad/s motor speed limit, the 12-bit
    AS5045 encoders on the shaft and both motors (``QBMOVE_ENCODER_RESOLUTION`` = 2 pi / 4096 rad
    per count), the firmware's motor current limit (``QBMOVE_CURRENT_LIMIT`` = 1.5 A: 0.9 N m per
    motor, a motor pushing an obstacle stalls there); Coulomb friction 0.004 N m, damping
    0.014 N m s/rad; ``kw`` overrides DeltaConfig fields.
    """
    args = {'servo_time_constant': 0.01, 'servo_velocity_limit': 8.0,
            'quantization': QBMOVE_ENCODER_RESOLUTION, 'motor_current_limit': QBMOVE_CURRENT_LIMIT,
            'damping': (0.014,), 'coulomb': (0.004,),
            'base_height': task.base_height, 'tool_length': task.tool_length,
            'tool_radius': task.tool_radius, 'obstacles': task.obstacles() if obstacles else (),
            'task': task if obstacles else None, 'name': 'qbdelta_exp4'}
    args.update(kw)
    return DeltaConfig(**args)


def evaluate_task(task: Exp4Task, tip, forces: dict, p_final=None,
                  settle_window: int = 50) -> dict:
    """
    Tell whether one trial did the task (paper Fig. 13).

    Parameters
    ----------
    task : Exp4Task
        The task (targets, obstacles, tolerance).
    tip : array (N, 3)
        Tool-tip path of the trial (base frame).
    forces : mapping name -> array (N,)
        Normal contact force of each obstacle geom over the trial (N).
    p_final : array (3,), optional
        Final plate-centre position, where the robot stopped; default the median of the last
        ``settle_window`` of ``tip``, raised by the tool.
    settle_window : int
        Samples of the end of the trial over which the stop position is the median (the last
        grid sample alone carries the terminal layer of (19), where K_on drops to 0).

    Returns
    -------
    dict
        ``passed_O1`` (the tip crossed O1's line between the columns, no O1 contact),
        ``crossed_O2`` (the tip got past O2's line, touching it or not), ``cleared_O2`` (it
        crossed O2's line above the barricade, no O2 contact), ``final_error``
        (m, plate centre to T2), ``at_T2`` (within ``tolerance``), ``task_success`` (all
        three), ``contact_O1`` / ``contact_O2`` (peak force, N).

    """
    tip = np.asarray(tip, dtype=float)
    f1 = max((float(np.max(forces[g])) if len(forces.get(g, ())) else 0.0) for g in O1_GEOMS)
    f2 = max((float(np.max(forces[g])) if len(forces.get(g, ())) else 0.0) for g in O2_GEOMS)
    inner = 0.5 * task.column_gap - task.column_radius
    top2 = task.z_work - task.tip_offset() + task.barricade_top

    def crossing(y_line):
        idx = np.flatnonzero((tip[:-1, 1] < y_line) & (tip[1:, 1] >= y_line))
        return tip[idx[0] + 1] if idx.size else None

    c1, c2 = crossing(task.y_O1), crossing(task.y_O2)
    passed = bool(c1 is not None and abs(c1[0]) < inner and f1 == 0.0)
    cleared = bool(c2 is not None and c2[2] > top2 and f2 == 0.0)
    if p_final is None:
        p_final = (np.median(tip[-max(1, int(settle_window)):], axis=0)
                   + np.array([0.0, 0.0, task.tip_offset()]))
    err = float(np.linalg.norm(np.asarray(p_final, dtype=float) - task.T2))
    return {'passed_O1': passed, 'crossed_O2': c2 is not None, 'cleared_O2': cleared,
            'final_error': err,
            'at_T2': err <= task.tolerance, 'task_success': passed and cleared
            and err <= task.tolerance, 'contact_O1': f1, 'contact_O2': f2}


def write_task_files(directory, task: Exp4Task = EXP4, rate: float = 100.0,
                     stem: str = 'paper_exp4_delta') -> Sequence[Path]:
    """
    Write the task files of a config into ``directory``; return both paths.

    The demonstration as ``<stem>_trajectory.csv`` (t, q_1..q_3) and d(t) as
    ``<stem>_stiffness.csv`` (t, d_1..d_3).
    """
    directory = Path(directory)
    t, q = task.joint_samples(rate)
    traj = directory / f'{stem}_trajectory.csv'
    lines = ['# Experiment 4 (qbdelta): the demonstrated end-effector path T1 -> O1 -> O2 -> T2 '
             'solved by the IK; generated by soft_ilc_ros.sim.delta_task.write_task_files',
             't,q_1,q_2,q_3']
    lines += [f'{ti:.4f},{a:.9f},{b:.9f},{c:.9f}' for ti, (a, b, c) in zip(t, q)]
    traj.write_text('\n'.join(lines) + '\n')
    times, values = task.stiffness_knots()
    stiff = directory / f'{stem}_stiffness.csv'
    lines = ['# Experiment 4 (qbdelta): d(t), stiff over the targets, soft past the obstacles; '
             'generated by soft_ilc_ros.sim.delta_task.write_task_files', 't,d_1,d_2,d_3']
    lines += [f'{ti:.4f},' + ','.join(f'{x:.6f}' for x in row) for ti, row in zip(times, values)]
    stiff.write_text('\n'.join(lines) + '\n')
    return traj, stiff
