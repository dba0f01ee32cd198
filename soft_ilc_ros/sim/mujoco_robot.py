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
Simulated qbmove robots on the MuJoCo physics engine: planar serial chains and the qbdelta.

The same interface as :class:`~soft_ilc_ros.sim.robot.SimulatedRobot` (``reset``,
``set_command``, ``advance``, ``measure`` returning a
:class:`~soft_ilc_ros.sim.robot.Measurement`, the state properties), for robots the planar
chain cannot express: closed kinematic chains and contacts with arbitrary obstacle geometry.

MuJoCo integrates the rigid-body dynamics, the loop closures and the contacts; the actuators are
applied as generalized forces on each qbmove joint, computed every step by the project's own
models, exactly as in :mod:`soft_ilc_ros.sim.robot`::

    f_i = -tau_i(q_i - r_i, d_i) - F_c,i tanh(q'_i / v_s) - k_par,i (q_i - q_rest,i)

with ``tau`` the transmission of :mod:`soft_ilc_ros.model.spring` (eq. (25) for a qbmove),
``r = (theta1 + theta2) / 2`` and ``d = (theta1 - theta2) / 2`` from the *actual* motor positions
of a first-order position servo (exact over the step, optional speed limit, references clamped
to the position limits).  Viscous joint damping ``beta`` is MuJoCo's joint damping, implicit in
the ``implicitfast`` integrator.  The MJCF model is written from the configuration
(:func:`serial_mjcf`, :func:`delta_mjcf`).

Robots:

* :class:`~soft_ilc_ros.sim.config.RobotConfig` -- the planar chain of
  :mod:`soft_ilc_ros.sim.chain`: nested bodies with hinges about ``z`` (relative angles), link
  mass / centre of mass / inertia as configured, in-plane gravity ``g sin(plane_tilt)`` towards
  ``gravity_direction``.  The optional wall is a MuJoCo box touched by a small sphere at the
  configured link point (MuJoCo's soft contact, not the penalty law of the planar simulator).
* :class:`DeltaConfig` -- the qbdelta (geometry of :mod:`soft_ilc_ros.model.delta`).  Each arm is
  a hinge (the qbmove joint) carrying its upper arm; each forearm hangs from its elbow on a
  universal joint (two hinges); the end-effector plate moves on three world-aligned slides (the
  parallelograms keep it from rotating, as in qbrobotics' ``qbdelta.urdf`` whose plate frame
  hangs on x/y/z prismatic joints); a ``connect`` equality constraint per arm closes the loop
  between the forearm's tip and its joint on the plate.  12 degrees of freedom, 9 constraint
  rows, 3 net degrees of freedom.

Joint ``q_i`` reported and commanded is the qbmove shaft angle (for the Delta the hinge angle plus
the mounting offset ``q_0``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any, Optional, Sequence, Union
from xml.sax.saxutils import quoteattr

import mujoco
import numpy as np

from soft_ilc_ros.errors import ConfigError, InfeasibleTrajectoryError, SimulationError
from soft_ilc_ros.model.delta import DeltaGeometry, forward_kinematics, QBDELTA
from soft_ilc_ros.model.spring import QbmoveSpring
from soft_ilc_ros.sim.actuator import ActuatedRobot
from soft_ilc_ros.sim.config import (check_actuation, check_fields, check_number,
                                     check_per_joint, QBMOVE_D_MAX, QBMOVE_POSITION_LIMIT,
                                     RobotConfig)

__all__ = ['DeltaConfig', 'MujocoObstacle', 'MujocoRobot', 'delta_mjcf', 'mjcf', 'serial_mjcf']

#: DeltaConfig fields checked against their RobotConfig spec of
#: :data:`~soft_ilc_ros.params.schema.ROBOT_SCHEMA` (with ``gravity``; the ones depending on others
#: by :func:`~soft_ilc_ros.sim.config.check_actuation`).
DELTA_SPEC_FIELDS = ('g', 'damping', 'coulomb', 'coulomb_velocity', 'servo_time_constant',
                     'servo_velocity_limit', 'motor_current_limit', 'quantization', 'noise_std',
                     'sim_dt', 'motor_torque_constant')

#: Smallest mass / inertia given to a MuJoCo body that the configuration makes massless.
_EPS_INERTIA = 1e-9
#: MuJoCo's instability warnings: on each it resets the state to ``qpos0`` (the loops open).
_BAD_STATE_WARNINGS = (('QPOS', mujoco.mjtWarning.mjWARN_BADQPOS),
                       ('QVEL', mujoco.mjtWarning.mjWARN_BADQVEL),
                       ('QACC', mujoco.mjtWarning.mjWARN_BADQACC))


@dataclass(frozen=True)
class MujocoObstacle:
    """
    A fixed obstacle of the MuJoCo scene (world frame).

    Parameters
    ----------
    name : str
        Geom name (unique).
    kind : {'box', 'cylinder', 'sphere', 'capsule'}
        MuJoCo geom type.
    size : tuple of float
        MuJoCo ``size`` of that type (half-sizes for a box; radius, half-length for a
        cylinder), m.
    pos : tuple of float
        Centre (m).
    euler : tuple of float
        Orientation, xyz Euler angles (rad).

    """

    name: str
    kind: str = 'box'
    size: Sequence[float] = (0.01, 0.01, 0.01)
    pos: Sequence[float] = (0.0, 0.0, 0.0)
    euler: Sequence[float] = (0.0, 0.0, 0.0)

    def __post_init__(self):
        if self.kind not in ('box', 'cylinder', 'sphere', 'capsule'):
            raise ConfigError(f'obstacle {self.name!r}.kind: must be box, cylinder, sphere or '
                              f'capsule, got {self.kind!r}')
        for key in ('size', 'pos', 'euler'):
            vals = getattr(self, key)
            if not all(math.isfinite(float(x)) for x in vals):
                raise ConfigError(f'obstacle {self.name!r}.{key}: must be finite, got {vals!r}')

    def xml(self) -> str:
        """Return the MJCF ``<geom>`` element (obstacle collision class)."""
        return (f'<geom name={quoteattr(self.name)} type="{self.kind}" '
                f'size="{_fmt(self.size)}" pos="{_fmt(self.pos)}" euler="{_fmt(self.euler)}" '
                f'class="obstacle"/>')


@dataclass
class DeltaConfig:
    """
    The qbdelta simulated on MuJoCo (validated on construction; named ``delta.<field>``).

    Actuator, sensor and integration fields have the meaning and ranges of
    :class:`~soft_ilc_ros.sim.config.RobotConfig` (per-joint fields: scalar or 3 values).

    Attributes
    ----------
    geometry : DeltaGeometry
        Kinematic dimensions (default the qbdelta).
    base_height : float
        Height of the motor plane above the floor ``z = 0`` of the world (m); qbdelta.urdf: 0.45.
    arm_mass, arm_inertia : float, tuple of float
        Rotating part of each qbmove joint with its upper arm: the qbmove shaft of the URDF,
        0.05 kg, principal inertia (about radial, motor axis, vertical) 1.2e-5, 1.2e-5, 2.3e-5
        kg m^2; the upper arm (C flange) is massless in the URDF.
    forearm_mass : float
        Mass of each forearm (kg), spread along it as a thin rod; massless in the URDF, MuJoCo
        needs a positive value for the moving forearm bodies.
    platform_mass : float
        End-effector plate with the gripper qbmove (URDF: cube 0.6 kg + two motors 0.05 kg + shaft
        0.05 kg; the plate is massless) (kg).
    platform_inertia : float
        Rotational inertia of the plate (kg m^2); the plate only translates, MuJoCo needs it > 0.
    gravity, g : bool, float
        Gravity along ``-z`` on/off and its magnitude (m/s^2).
    damping, coulomb, coulomb_velocity, springs, servo_time_constant, servo_velocity_limit,
    motor_current_limit, position_limits, d_max, quantization, noise_std, seed, sim_dt,
    motor_torque_constant
        As in :class:`~soft_ilc_ros.sim.config.RobotConfig`.
    loop_timeconst : float or None
        MuJoCo ``solref`` time constant of the loop-closure constraints (s, >= 2 sim_dt);
        None = ``2 sim_dt``, the stiffest MuJoCo integrates stably (the plate then sits within
        0.1 mm of the kinematic position under gravity).
    obstacles : tuple of MujocoObstacle
        Fixed obstacle geometry.
    tool_length, tool_radius : float
        A rod hanging from the plate centre (the end-effector tool, a capsule of that radius
        whose tip is ``tool_length`` below the plate's lower face; m); 0 = none.
    task : object or None
        The task this scene belongs to (an :class:`~soft_ilc_ros.sim.delta_task.Exp4Task`),
        which evaluates each trial; None = none.
    name : str
        Label.

    """

    geometry: DeltaGeometry = QBDELTA
    base_height: float = 0.45
    arm_mass: float = 0.05
    arm_inertia: Sequence[float] = (1.2e-5, 1.2e-5, 2.3e-5)
    forearm_mass: float = 0.01
    platform_mass: float = 0.75
    platform_inertia: float = 1e-3
    gravity: bool = True
    g: float = 9.81
    damping: Sequence[float] = (0.02,)
    coulomb: Sequence[float] = (0.0,)
    coulomb_velocity: float = 0.02
    springs: Any = field(default_factory=lambda: (QbmoveSpring(),))
    servo_time_constant: float = 0.0
    servo_velocity_limit: float = 0.0
    motor_current_limit: float = 0.0
    position_limits: Sequence[float] = (-QBMOVE_POSITION_LIMIT, QBMOVE_POSITION_LIMIT)
    d_max: float = QBMOVE_D_MAX
    quantization: float = 0.0
    noise_std: float = 0.0
    seed: Optional[int] = 0
    sim_dt: float = 1e-3
    motor_torque_constant: float = 0.6
    loop_timeconst: Optional[float] = None
    obstacles: Sequence[MujocoObstacle] = ()
    tool_length: float = 0.0
    tool_radius: float = 0.005
    task: Any = None
    name: str = 'qbdelta'

    n_joints = 3
    parallel_stiffness = (0.0, 0.0, 0.0)
    parallel_rest = (0.0, 0.0, 0.0)

    def __post_init__(self):
        p = 'delta.'
        if not isinstance(self.geometry, DeltaGeometry):
            raise ConfigError(f'{p}geometry: expected a DeltaGeometry, got {self.geometry!r}')
        self.base_height = check_number(p + 'base_height', self.base_height, 0.0, 10.0)
        self.arm_mass = check_number(p + 'arm_mass', self.arm_mass, 0.0, 100.0, lo_open=True)
        self.arm_inertia = check_per_joint(p + 'arm_inertia', self.arm_inertia, 3, lo=0.0,
                                           hi=100.0, lo_open=True)
        self.forearm_mass = check_number(p + 'forearm_mass', self.forearm_mass, 0.0, 100.0,
                                         lo_open=True)
        self.platform_mass = check_number(p + 'platform_mass', self.platform_mass, 0.0, 100.0,
                                          lo_open=True)
        self.platform_inertia = check_number(p + 'platform_inertia', self.platform_inertia, 0.0,
                                             100.0, lo_open=True)
        check_fields(self, ('gravity',) + DELTA_SPEC_FIELDS, 3, p)
        check_actuation(self, 3, p)
        if self.loop_timeconst is None:
            self.loop_timeconst = 2.0 * self.sim_dt
        self.loop_timeconst = check_number(p + 'loop_timeconst', self.loop_timeconst,
                                           2.0 * self.sim_dt, 1.0)
        self.tool_length = check_number(p + 'tool_length', self.tool_length, 0.0, 1.0)
        self.tool_radius = check_number(p + 'tool_radius', self.tool_radius, 0.0, 0.1,
                                        lo_open=True)
        self.obstacles = tuple(self.obstacles)
        if not all(isinstance(o, MujocoObstacle) for o in self.obstacles):
            raise ConfigError(f'{p}obstacles: expected MujocoObstacle objects, got '
                              f'{self.obstacles!r}')


def _fmt(values) -> str:
    return ' '.join(repr(float(x)) for x in values)


_DEFAULTS = ('<default><default class="robot"><geom contype="1" conaffinity="2" '
             'rgba="0.35 0.35 0.35 1"/></default><default class="obstacle"><geom contype="2" '
             'conaffinity="1" rgba="0.8 0.8 0.8 1"/></default></default>')


def _inertial(mass: float, pos, diag) -> str:
    diag = [max(float(x), _EPS_INERTIA) for x in diag]
    return (f'<inertial pos="{_fmt(pos)}" mass="{max(float(mass), _EPS_INERTIA)!r}" '
            f'diaginertia="{_fmt(diag)}"/>')


def serial_mjcf(cfg: RobotConfig) -> str:
    """
    MJCF of the planar serial chain of ``cfg`` (hinges about ``z``, chain in the xy plane).

    Joint ``i`` is named ``joint{i}``; the wall (if any) is the box ``wall`` and the contact
    point the sphere ``contact_point``.
    """
    gp = cfg.g_plane
    gravity = (gp * math.cos(cfg.gravity_direction), gp * math.sin(cfg.gravity_direction), 0.0)
    ob = cfg.obstacle
    probe = 0.002                                   # radius of the contact-point sphere (m)
    body, close = [], []
    for i in range(cfg.n_joints):
        pos = (0.0, 0.0, 0.0) if i == 0 else (cfg.link_length[i - 1], 0.0, 0.0)
        J = cfg.link_inertia[i]
        body.append(f'<body name="link{i}" pos="{_fmt(pos)}">')
        body.append(_inertial(cfg.link_mass[i], (cfg.link_com[i], 0.0, 0.0),
                              (0.5 * J, 0.5 * J, J)))
        body.append(f'<joint name="joint{i}" type="hinge" axis="0 0 1" '
                    f'damping="{cfg.damping[i]!r}"/>')
        body.append(f'<geom type="capsule" fromto="0 0 0 {cfg.link_length[i]!r} 0 0" '
                    f'size="0.008" mass="0" class="robot" contype="0" conaffinity="0"/>')
        if ob is not None and ob.link == i:
            body.append(f'<geom name="contact_point" type="sphere" size="{probe!r}" '
                        f'pos="{float(ob.point)!r} 0 0" mass="0" class="robot"/>')
        close.append('</body>')
    world = ''.join(body) + ''.join(reversed(close))
    if ob is not None:
        nx, ny = math.cos(ob.normal_angle), math.sin(ob.normal_angle)
        half = 0.05
        # the box's free face is the wall line, shifted by the probe radius
        cx, cy = ob.x - (half + probe) * nx, ob.y - (half + probe) * ny
        world += (f'<geom name="wall" type="box" size="{half!r} 1.0 0.05" '
                  f'pos="{cx!r} {cy!r} 0" euler="0 0 {ob.normal_angle!r}" class="obstacle" '
                  f'solref="{-ob.stiffness!r} {-ob.damping!r}"/>')
    return (f'<mujoco model={quoteattr(cfg.name)}><compiler angle="radian"/>'
            f'<option timestep="{cfg.sim_dt!r}" gravity="{_fmt(gravity)}" '
            f'integrator="implicitfast"/>{_DEFAULTS}<worldbody>{world}</worldbody></mujoco>')


def delta_mjcf(cfg: DeltaConfig) -> str:
    """
    MJCF of the qbdelta of ``cfg`` (see the module docstring for the structure).

    Names: arm hinges ``joint{i}``, forearm universal joints ``elbow{i}_a`` / ``elbow{i}_b``, plate
    slides ``plate_x/y/z``, plate body ``plate``, loop constraints between the sites
    ``forearm{i}_tip`` and ``plate{i}``.
    """
    geo = cfg.geometry
    lm, lf, re, rm = geo.upper_arm, geo.forearm, geo.platform_radius, geo.motor_radius
    gravity = (0.0, 0.0, -cfg.g if cfg.gravity else 0.0)
    mf = cfg.forearm_mass
    rod = mf * lf * lf / 12.0
    parts = []
    plate_sites = []
    equality = []
    for i, phi in enumerate(geo.motor_angles):
        c, s = math.cos(phi), math.sin(phi)
        pos = (rm * c, rm * s, 0.0)
        # the arm frame: x radial, y tangential; the hinge about -y lifts the arm for q' > 0
        parts.append(f'<body name="arm{i}" pos="{_fmt(pos)}" euler="0 0 {phi!r}">'
                     + _inertial(cfg.arm_mass, (0, 0, 0), cfg.arm_inertia)
                     + f'<joint name="joint{i}" type="hinge" axis="0 -1 0" '
                     f'ref="{geo.joint_offset!r}" damping="{cfg.damping[i]!r}"/>'
                     f'<geom type="capsule" fromto="0 0 0 {lm!r} 0 0" size="0.01" mass="0" '
                     f'class="robot"/>'
                     f'<body name="forearm{i}" pos="{lm!r} 0 0">'
                     + _inertial(mf, (0, 0, -0.5 * lf), (rod, rod, 1e-3 * rod + _EPS_INERTIA))
                     + f'<joint name="elbow{i}_a" type="hinge" axis="0 1 0"/>'
                     f'<joint name="elbow{i}_b" type="hinge" axis="1 0 0"/>'
                     f'<geom type="capsule" fromto="0 0 0 0 0 {-lf!r}" size="0.005" mass="0" '
                     f'class="robot"/>'
                     f'<site name="forearm{i}_tip" pos="0 0 {-lf!r}"/></body></body>')
        plate_sites.append(f'<site name="plate{i}" pos="{re * c!r} {re * s!r} 0"/>')
        equality.append(f'<connect site1="forearm{i}_tip" site2="plate{i}" '
                        f'solref="{cfg.loop_timeconst!r} 1" solimp="0.99 0.999 0.001"/>')
    ip = cfg.platform_inertia
    parts.append('<body name="plate" pos="0 0 0">'
                 + _inertial(cfg.platform_mass, (0, 0, 0), (ip, ip, ip))
                 + '<joint name="plate_x" type="slide" axis="1 0 0"/>'
                 '<joint name="plate_y" type="slide" axis="0 1 0"/>'
                 '<joint name="plate_z" type="slide" axis="0 0 1"/>'
                 f'<geom name="plate_geom" type="cylinder" '
                 f'size="{re + 0.01!r} {PLATE_HALF_HEIGHT!r}" mass="0" '
                 f'class="robot"/>' + _tool(cfg) + ''.join(plate_sites) + '</body>')
    obstacles = ''.join(o.xml() for o in cfg.obstacles)
    return (f'<mujoco model={quoteattr(cfg.name)}><compiler angle="radian"/>'
            f'<option timestep="{cfg.sim_dt!r}" gravity="{_fmt(gravity)}" '
            f'integrator="implicitfast"/>{_DEFAULTS}<worldbody>'
            f'<body name="base" pos="0 0 {cfg.base_height!r}">{"".join(parts)}</body>'
            f'{obstacles}</worldbody><equality>{"".join(equality)}</equality></mujoco>')


#: Half-height of the plate cylinder (m).
PLATE_HALF_HEIGHT = 0.01


def _tool(cfg: DeltaConfig) -> str:
    """Return the tool capsule ``tool`` and its tip site ``tool_tip`` (empty without a tool)."""
    if cfg.tool_length <= 0.0:
        return ''
    rt = cfg.tool_radius
    z_tip = -(PLATE_HALF_HEIGHT + cfg.tool_length)
    # the capsule's lower cap ends at the tip
    return (f'<geom name="tool" type="capsule" fromto="0 0 {-PLATE_HALF_HEIGHT!r} 0 0 '
            f'{z_tip + rt!r}" size="{rt!r}" mass="0" class="robot"/>'
            f'<site name="tool_tip" pos="0 0 {z_tip!r}"/>')


def mjcf(config: Union[RobotConfig, DeltaConfig]) -> str:
    """Return the MJCF text of a serial-chain or Delta configuration."""
    if isinstance(config, DeltaConfig):
        return delta_mjcf(config)
    if isinstance(config, RobotConfig):
        return serial_mjcf(config)
    raise ConfigError(f'robot: expected a RobotConfig or DeltaConfig, got '
                      f'{type(config).__name__}')


class MujocoRobot(ActuatedRobot):
    """
    A simulated qbmove robot on MuJoCo, with the interface of ``SimulatedRobot``.

    The motors, transmissions and sensors are those of :class:`~soft_ilc_ros.sim.actuator.
    ActuatedRobot`; MuJoCo integrates the links, the loop closures and the contacts.

    Parameters
    ----------
    config : RobotConfig or DeltaConfig
        A planar serial chain or the qbdelta.

    Attributes
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
        The MuJoCo model built from :func:`mjcf` and its state.
    xml : str
        The MJCF text of the model.
    is_delta : bool
        True for a :class:`DeltaConfig`.

    The attributes of :class:`~soft_ilc_ros.sim.actuator.ActuatedRobot` too (``n_joints``,
    ``time``, ``config``, ``springs``).

    """

    def __init__(self, config: Union[RobotConfig, DeltaConfig]):
        self.xml = mjcf(config)
        super().__init__(config)
        n = self.n_joints
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        self.is_delta = isinstance(config, DeltaConfig)
        m = self.model
        ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, f'joint{i}') for i in range(n)]
        self._qadr = np.array([m.jnt_qposadr[j] for j in ids])
        self._vadr = np.array([m.jnt_dofadr[j] for j in ids])
        self._qadr_l = self._qadr.tolist()
        self._vadr_l = self._vadr.tolist()
        self._dep = np.array([k for k in range(m.nv) if k not in set(self._vadr_l)], dtype=int)
        robot_bodies = set(range(1, m.nbody))
        self._obstacle_geoms = {g for g in range(m.ngeom) if m.geom_conaffinity[g] == 1
                                and m.geom_contype[g] == 2}
        self._robot_geoms = {g for g in range(m.ngeom) if m.geom_bodyid[g] in robot_bodies
                             and g not in self._obstacle_geoms}
        self._obstacle_names = {g: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f'geom{g}'
                                for g in sorted(self._obstacle_geoms)}
        self._f6 = np.zeros(6)
        self._bad = [self.data.warning[int(w)] for _, w in _BAD_STATE_WARNINGS]
        self.failure = ''
        q0 = np.full(n, self.config.geometry.joint_offset) if self.is_delta else np.zeros(n)
        try:
            self.reset(q0)
        except InfeasibleTrajectoryError:
            self._place(q0, np.zeros(n))

    # -- state
    # ------------------------------------------------------------------------------------------
    @property
    def q(self) -> np.ndarray:
        """Return the true joint positions (J,), rad."""
        return self.data.qpos[self._qadr].copy()

    @property
    def qd(self) -> np.ndarray:
        """Return the true joint velocities (J,), rad/s."""
        return self.data.qvel[self._vadr].copy()

    def end_effector(self) -> np.ndarray:
        """Position (3,) of the Delta plate centre relative to the motor plane centre (m)."""
        if not self.is_delta:
            raise ConfigError('end_effector: only the Delta has a plate')
        adr = self.model.jnt_qposadr[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT,
                                                       'plate_x')]
        return self.data.qpos[adr:adr + 3].copy()

    def loop_error(self) -> float:
        """Largest loop-closure violation (m): distance of a forearm tip from its plate joint."""
        if not self.is_delta:
            return 0.0
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)
        err = 0.0
        for i in range(3):
            a = d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f'forearm{i}_tip')]
            b = d.site_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f'plate{i}')]
            err = max(err, float(np.linalg.norm(a - b)))
        return err

    def _velocity_map(self) -> np.ndarray:
        """Return ``T`` (nv, J): full velocity ``v = T q'`` of the constrained mechanism."""
        m, d = self.model, self.data
        T = np.zeros((m.nv, self.n_joints))
        T[self._vadr, np.arange(self.n_joints)] = 1.0
        if self._dep.size:
            mujoco.mj_forward(m, d)
            rows = np.flatnonzero(d.efc_type[:d.nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
            Jc = _efc_jacobian(m, d)[rows]
            T[self._dep] = -np.linalg.lstsq(Jc[:, self._dep], Jc[:, self._vadr], rcond=None)[0]
        return T

    def _gravity_torque(self, q: np.ndarray) -> np.ndarray:
        """
        Return the generalized gravity force on the joints at ``q`` (J,), N m.

        MuJoCo's ``qfrc_bias(q, 0)`` projected onto the joints through the velocity map of the
        loop constraints, ``T^T qfrc_bias``; the state is restored afterwards.
        """
        saved = self.data.qpos.copy(), self.data.qvel.copy()
        try:
            self._place(q, np.zeros(self.n_joints))
            T = self._velocity_map()
            mujoco.mj_forward(self.model, self.data)
            return T.T @ self.data.qfrc_bias
        finally:
            self.data.qpos[:], self.data.qvel[:] = saved
            mujoco.mj_forward(self.model, self.data)

    def _contacts(self):
        """Yield ``(world force on the robot (3,), world point (3,))`` of each obstacle contact."""
        m, d = self.model, self.data
        for i in range(d.ncon):
            con = d.contact[i]
            g1, g2 = con.geom1, con.geom2
            if g2 in self._robot_geoms and g1 in self._obstacle_geoms:
                sign = 1.0
            elif g1 in self._robot_geoms and g2 in self._obstacle_geoms:
                sign = -1.0
            else:
                continue
            mujoco.mj_contactForce(m, d, i, self._f6)
            yield sign * (con.frame.reshape(3, 3).T @ self._f6[:3]), con.pos.copy()

    def contact_force(self) -> float:
        """Sum of the obstacle normal force magnitudes on the robot at the current state (N)."""
        total = 0.0
        for i in range(self.data.ncon):
            con = self.data.contact[i]
            pair = {con.geom1, con.geom2}
            if pair & self._robot_geoms and pair & self._obstacle_geoms:
                mujoco.mj_contactForce(self.model, self.data, i, self._f6)
                total += abs(float(self._f6[0]))
        return total

    def contact_wrench(self) -> np.ndarray:
        """
        Total obstacle wrench on the robot (6,): force (N) and moment about the origin (N m).

        World frame; the moment is ``sum p x f`` over the contact points ``p``.
        """
        w = np.zeros(6)
        for f, p in self._contacts():
            w[:3] += f
            w[3:] += np.cross(p, f)
        return w

    def contact_count(self) -> int:
        """Return the number of robot-obstacle contacts at the current state."""
        return sum(1 for _ in self._contacts())

    def obstacle_forces(self) -> dict:
        """
        Return the normal contact force (N) of each obstacle geom on the robot, by name.

        Every obstacle of the configuration is a key (0.0 when not touched).
        """
        m, d = self.model, self.data
        out = {name: 0.0 for name in self._obstacle_names.values()}
        for i in range(d.ncon):
            con = d.contact[i]
            g1, g2 = con.geom1, con.geom2
            if g1 in self._obstacle_geoms and g2 in self._robot_geoms:
                g = g1
            elif g2 in self._obstacle_geoms and g1 in self._robot_geoms:
                g = g2
            else:
                continue
            mujoco.mj_contactForce(m, d, i, self._f6)
            out[self._obstacle_names[g]] += abs(float(self._f6[0]))
        return out

    def tool_tip(self) -> np.ndarray:
        """Position (3,) of the Delta tool tip relative to the motor plane centre (m)."""
        if not self.is_delta:
            raise ConfigError('tool_tip: only the Delta has a tool')
        tip = self.end_effector()
        tip[2] -= PLATE_HALF_HEIGHT + self.config.tool_length
        return tip

    def _rigid_energy(self) -> float:
        """Return MuJoCo's kinetic plus gravity energy (J); contacts and loop constraints none."""
        m, d = self.model, self.data
        mujoco.mj_forward(m, d)
        mujoco.mj_energyPos(m, d)
        mujoco.mj_energyVel(m, d)
        return float(d.energy[0] + d.energy[1])

    # -- placement
    # --------------------------------------------------------------------------------------
    def _place(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Set the MuJoCo state to joints ``q``, ``qd`` with the loops closed (Delta)."""
        m, d = self.model, self.data
        d.qpos[:] = m.qpos0
        d.qvel[:] = 0.0
        for w in self._bad:                 # a new state: MuJoCo's instability counters restart
            w.number = 0
        self.failure = ''
        d.qpos[self._qadr] = q
        if self.is_delta:
            self._close_loops(q)
        d.qvel[:] = self._velocity_map() @ qd if self._dep.size else 0.0
        d.qvel[self._vadr] = qd
        d.qacc_warmstart[:] = 0.0
        mujoco.mj_forward(m, d)

    def _close_loops(self, q: np.ndarray) -> None:
        """Place the plate at ``forward_kinematics(q)`` and point each forearm at its joint."""
        m, d, geo = self.model, self.data, self.config.geometry
        p = forward_kinematics(q, geo)
        adr = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, 'plate_x')]
        d.qpos[adr:adr + 3] = p
        theta = q - geo.joint_offset
        for i, phi in enumerate(geo.motor_angles):
            c, s = math.cos(phi), math.sin(phi)
            elbow = np.array([(geo.motor_radius + geo.upper_arm * math.cos(theta[i])) * c,
                              (geo.motor_radius + geo.upper_arm * math.cos(theta[i])) * s,
                              geo.upper_arm * math.sin(theta[i])])
            w = p + geo.platform_radius * np.array([c, s, 0.0]) - elbow
            # into the arm frame (x radial, y tangential), then undo the arm's lift theta
            wa = np.array([c * w[0] + s * w[1], -s * w[0] + c * w[1], w[2]])
            ct, st = math.cos(theta[i]), math.sin(theta[i])
            wr = np.array([ct * wa[0] + st * wa[2], wa[1], -st * wa[0] + ct * wa[2]])
            wr /= np.linalg.norm(wr)
            # rod (0, 0, -1) after hinge a (about y) then hinge b (about x):
            # (-cos b sin a, sin b, -cos b cos a)
            b = math.asin(max(-1.0, min(1.0, wr[1])))
            a = math.atan2(-wr[0], -wr[2])
            for name, val in ((f'elbow{i}_a', a), (f'elbow{i}_b', b)):
                d.qpos[m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)]] = val

    # -- integration
    # ------------------------------------------------------------------------------------
    def _integrate(self, steps: int, h: float) -> None:
        """
        Integrate ``steps`` MuJoCo steps of ``h`` s (``h`` <= ``sim_dt``, see ``advance``).

        Raises
        ------
        SimulationError
            The simulation became unstable: MuJoCo met a NaN, infinite or huge position,
            velocity or acceleration (and reset its state, the loops open), the state is not
            finite, or the spring torque overflowed.  The robot stays failed (every further
            ``advance`` raises the same error) until :meth:`reset`.

        """
        if self.failure:
            raise SimulationError(self.failure)
        cfg = self.config
        m, d = self.model, self.data
        m.opt.timestep = h
        rng = range(self.n_joints)
        qpos, qvel, frc = d.qpos, d.qvel, d.qfrc_applied
        qadr, vadr = self._qadr_l, self._vadr_l
        th1, th2 = self._th1, self._th2
        spring_torque = [s.torque_scalar for s in self.springs]
        fc, vs = cfg.coulomb, cfg.coulomb_velocity
        has_fc = any(x > 0.0 for x in fc)
        kp, qr = cfg.parallel_stiffness, cfg.parallel_rest
        has_par = any(x > 0.0 for x in kp)
        servo = self._servo(h)
        tanh = math.tanh
        step = mujoco.mj_step
        t0 = float(d.time)
        try:
            for _ in range(steps):
                if servo is not None:
                    servo()
                for k in rng:
                    qk = qpos[qadr[k]]
                    f = -spring_torque[k](qk - 0.5 * (th1[k] + th2[k]), 0.5 * (th1[k] - th2[k]))
                    if has_fc:
                        f -= fc[k] * tanh(qvel[vadr[k]] / vs)
                    if has_par:
                        f -= kp[k] * (qk - qr[k])
                    frc[vadr[k]] = f
                step(m, d)
        except (OverflowError, ValueError) as exc:
            self._fail(f'the spring torque failed ({exc!r})', t0)
        bad = [name for (name, _), w in zip(_BAD_STATE_WARNINGS, self._bad) if w.number > 0]
        if bad:
            self._fail(f'MuJoCo met a NaN, infinite or huge value in {"/".join(bad)} and reset '
                       'its state', t0)
        if not (np.isfinite(qpos).all() and np.isfinite(qvel).all()):
            self._fail('the state is not finite', t0)

    def _fail(self, what: str, t0: float) -> None:
        """Mark the robot failed and raise SimulationError (``t0``: MuJoCo time of the call)."""
        self.failure = (f'{self.config.name}: MuJoCo simulation unstable in the step from '
                        f't = {t0:.4f} s (robot time {self.time:.4f} s): {what}; the state is '
                        'lost until reset() (a diverging closed loop, e.g. feedback gains '
                        'too high for the loop delay, or an impossible command)')
        raise SimulationError(self.failure)


def _efc_jacobian(m, d) -> np.ndarray:
    """Return the constraint Jacobian ``efc_J`` as a dense (nefc, nv) array."""
    if mujoco.mj_isSparse(m):
        dense = np.zeros((d.nefc, m.nv))
        mujoco.mju_sparse2dense(dense, d.efc_J, d.efc_J_rownnz, d.efc_J_rowadr, d.efc_J_colind)
        return dense
    return d.efc_J[:d.nefc * m.nv].reshape(d.nefc, m.nv)
