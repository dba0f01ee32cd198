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
Teaching by demonstration on the simulated robot: a scripted hand moves the soft joints.

On the hardware a person moves the robot while ``soft-ilc teach`` holds the joints at minimum
stiffness and records the joint states (:mod:`soft_ilc_ros.cli_ros`).  Here the person is a
:class:`ScriptedHand`: an impedance pulling the joints towards a scripted path ``q_h(t)``,

    tau_h = k_h (q_h(t) - q) + b_h (qd_h(t) - qd)

(a Cartesian path of the end-effector becomes ``q_h`` through the inverse kinematics:
:func:`planar_ik` for a 2-link serial chain, :func:`soft_ilc_ros.model.delta.inverse_kinematics`
for the qbdelta, whose Exp. 4 hand path through the obstacles is
:meth:`soft_ilc_ros.sim.delta_task.Exp4Task.hand_path`).  The hand acts through the robot's
per-joint parallel-spring term ``k_par (q - q_rest)`` (both backends integrate it inside their
step): two linear springs in parallel are one, ``k = k_par + k_h``,
``q_rest = (k_par q_par + k_h q_h') / k`` with the hand's damping folded into
``q_h' = q_h + b_h / k_h (qd_h - qd)``, refreshed every integration step (so the robot's own
parallel spring, e.g. the 3-dof setup's, is kept).  The motors meanwhile hold
(``hold``: ``r`` fixed where the motors are, ``d = d_min``) or follow the shaft (``follow``:
``r = q`` measured, the motors move with the hand), exactly what ``soft-ilc teach`` commands over
ROS (``off``: softened to ``d_min``, then unpowered, which the simulated drivers model as motors
the springs do not backdrive, i.e. the motion of ``hold``).  The measured (quantized, noisy)
joint positions are recorded at ``rate``.

On the qbdelta the joints travel ~0.4 rad through the Exp. 4 obstacles: in ``hold`` the qbmove
springs (stiffening exponentially with the deflection, (25)) resist that much and a 20 N m/rad
hand lags by up to 0.39 rad into O2, so teach it in ``follow`` with a stiffer hand (100 N m/rad,
1.5 N m s/rad: the tool then stays within 1 mm of the hand's path, gravity sagging it only by
``G(q) / k_h``).
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
import math
from typing import Callable, Sequence

import numpy as np

from soft_ilc_ros.errors import ConfigError
from soft_ilc_ros.ilc.demonstration import DemonstrationRecorder
from soft_ilc_ros.ilc.trajectory import MinimumJerk

__all__ = ['ScriptedHand', 'waypoint_path', 'cartesian_path', 'planar_ik', 'teach_in_simulation',
           'TEACH_MODES']

#: How the motors behave during the demonstration (the same over ROS).
TEACH_MODES = ('hold', 'follow', 'off')


def waypoint_path(waypoints, segment_time: float, hold: float = 0.5) -> Callable:
    """
    Make a path through ``waypoints`` (W, D): minimum-jerk segments of ``segment_time`` s each.

    Rest ``hold`` s at the first and at the last waypoint.  Returns ``path(t) -> (q (D,), qd
    (D,))`` and sets ``path.duration``.
    """
    w = np.atleast_2d(np.asarray(waypoints, dtype=float))
    if w.shape[0] < 2 or not np.all(np.isfinite(w)):
        raise ConfigError(f'waypoints: need at least 2 finite points, got {w.tolist()}')
    if not (segment_time > 0 and math.isfinite(segment_time)):
        raise ConfigError(f'segment_time: must be > 0, got {segment_time!r}')
    segs = [MinimumJerk(w[i], w[i + 1], duration=segment_time) for i in range(len(w) - 1)]
    total = 2 * hold + segment_time * len(segs)

    def path(t: float):
        s = min(max(t - hold, 0.0), segment_time * len(segs))
        i = min(int(s // segment_time), len(segs) - 1)
        q, qd, _ = segs[i].evaluate([s - i * segment_time])
        moving = hold < t < total - hold
        return q[0], (qd[0] if moving else np.zeros_like(qd[0]))

    path.duration = total
    return path


def planar_ik(p, lengths: Sequence[float], elbow: float = 1.0) -> np.ndarray:
    """
    Joint angles of a planar 2-link chain putting its tip at ``p = (x, y)`` (m).

    ``elbow`` +1 / -1 selects the elbow (sign of q_2).  Raises ConfigError out of reach.
    """
    x, y = float(p[0]), float(p[1])
    l1, l2 = float(lengths[0]), float(lengths[1])
    c2 = (x * x + y * y - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    if not -1.0 <= c2 <= 1.0:
        raise ConfigError(f'planar_ik: ({x:g}, {y:g}) m is out of reach of links {l1:g}, {l2:g} m')
    q2 = math.copysign(math.acos(c2), elbow)
    q1 = math.atan2(y, x) - math.atan2(l2 * math.sin(q2), l1 + l2 * math.cos(q2))
    return np.array([q1, q2])


def cartesian_path(path: Callable, ik: Callable, h: float = 1e-4) -> Callable:
    """
    Turn an end-effector path ``path(t) -> (p, pd)`` into a joint path through ``ik(p) -> q``.

    The joint velocity is the central difference of ``ik`` along the path (``h`` s).
    """
    def joint_path(t: float):
        p, pd = path(t)
        q = np.asarray(ik(p), float)
        if not np.any(pd):
            return q, np.zeros_like(q)
        qp = np.asarray(ik(path(t + h)[0]), float)
        qm = np.asarray(ik(path(t - h)[0]), float)
        return q, (qp - qm) / (2.0 * h)

    joint_path.duration = getattr(path, 'duration', None)
    return joint_path


@dataclass
class ScriptedHand:
    """
    The simulated person: an impedance ``k_h``, ``b_h`` pulling the joints along ``path``.

    Attributes
    ----------
    path : callable
        ``path(t) -> (q_h (J,), qd_h (J,))`` in joint space, with ``path.duration``.
    stiffness : float
        ``k_h`` (N m/rad, > 0): several times the joints' spring stiffness, so the robot follows.
    damping : float
        ``b_h`` (N m s/rad, >= 0).

    """

    path: Callable
    stiffness: float = 20.0
    damping: float = 0.3

    def __post_init__(self):
        if not (self.stiffness > 0 and math.isfinite(self.stiffness)):
            raise ConfigError(f'hand stiffness: must be > 0, got {self.stiffness!r}')
        if not (self.damping >= 0 and math.isfinite(self.damping)):
            raise ConfigError(f'hand damping: must be >= 0, got {self.damping!r}')

    @property
    def duration(self) -> float:
        return float(self.path.duration)


def teach_in_simulation(sim, hand: ScriptedHand, mode: str = 'hold', d_min: float = 0.0,
                        rate: float = 200.0, after: float = 0.5,
                        make_robot: Callable | None = None, stats: dict | None = None):
    """
    Record a demonstration on the simulated robot of ``sim`` moved by ``hand``.

    Parameters
    ----------
    sim : SimDriverConfig or RobotConfig
        The robot (copied: the hand's spring never leaks into the caller's config).
    hand : ScriptedHand
        The simulated person moving the robot.
    mode : {'hold', 'follow', 'off'}
        Motors hold ``r`` where they are / follow the measured shaft; ``d = d_min`` in both.
        ``off``: softened to ``d_min``, then unpowered; the drivers model unpowered motors as
        not backdriven by the springs (gearbox friction), so here it moves like ``hold``.
    d_min : float
        Stiffness input during the demonstration (rad; 0 = the qbmove's minimum stiffness).
    rate : float
        Recording rate (Hz), the driver's ``joint_states`` rate.
    after : float
        Recording time after the end of the hand's path (s).
    make_robot : callable, optional
        ``make_robot(robot_config) -> robot`` (default: the offline runner's).
    stats : dict, optional
        Filled with what the demonstration touched, over the recorded samples:
        ``peak_contact_force`` (N, obstacle normal force) and, for a robot with named obstacles
        (the MuJoCo qbdelta scene), ``peak_force_by_obstacle`` (name -> N).  A demonstration
        through obstacles should touch none of them.

    Returns
    -------
    t, q : numpy.ndarray
        The recording (K,), (K, J): measured positions from t = 0.

    """
    if mode not in TEACH_MODES:
        raise ConfigError(f'mode: must be one of {", ".join(TEACH_MODES)}, got {mode!r}')
    if make_robot is None:
        from soft_ilc_ros.experiment.runner import make_robot
    cfg = copy.deepcopy(getattr(sim, 'robot', sim))
    robot = make_robot(cfg)
    J = robot.n_joints
    k_par = np.asarray(cfg.parallel_stiffness, float) * np.ones(J)
    q_par = np.asarray(cfg.parallel_rest, float) * np.ones(J)
    k_h, b_h = float(hand.stiffness), float(hand.damping)
    q0, _ = hand.path(0.0)
    if np.shape(q0) != (J,):
        raise ConfigError(f'hand path: gives {np.size(q0)} joint positions, the robot has {J}')
    d = np.full(J, float(d_min))
    robot.reset(np.asarray(q0, float), d=d)
    r_hold = robot.r
    robot.set_command(r_hold, d)
    k = k_par + k_h
    cfg.parallel_stiffness = tuple(k.tolist())
    h = float(cfg.sim_dt)
    period = 1.0 / float(rate)
    per_sample = max(1, int(round(period / h)))
    h = period / per_sample
    n_samples = int(math.ceil((hand.duration + after) * rate)) + 1
    rec = DemonstrationRecorder(J)
    t0 = robot.time
    by_obstacle = getattr(robot, 'obstacle_forces', None)
    peak, peaks = 0.0, ({} if by_obstacle is None else dict.fromkeys(by_obstacle(), 0.0))
    for m in range(n_samples):
        if m:
            for _ in range(per_sample):
                t = robot.time - t0
                qh, qdh = hand.path(t)
                target = np.asarray(qh, float) + b_h / k_h * (np.asarray(qdh, float) - robot.qd)
                cfg.parallel_rest = tuple(((k_par * q_par + k_h * target) / k).tolist())
                robot.advance(h)
        meas = robot.measure()
        rec.add(meas.time - t0, meas.q)
        peak = max(peak, float(meas.contact_force))
        if by_obstacle is not None:
            for name, f in by_obstacle().items():
                peaks[name] = max(peaks[name], float(f))
        if mode == 'follow':
            robot.set_command(np.asarray(meas.q, float), d)
    if stats is not None:
        stats['peak_contact_force'] = peak
        if by_obstacle is not None:
            stats['peak_force_by_obstacle'] = peaks
    return rec.arrays()
