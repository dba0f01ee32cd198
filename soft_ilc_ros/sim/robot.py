"""Simulated qbmove soft robot: planar chain (3) + antagonistic VSA springs + lab imperfections.

``M(q) q'' + C(q, q') q' + G(q) + T(q - r, d) + tau_par(q) + beta q' + F_c tanh(q'/v_s) = T_ext``   (3)

* ``T`` -- the true elastic transmission of each joint (:class:`~soft_ilc_ros.model.spring.QbmoveSpring` by
  default), with ``r = (theta1 + theta2) / 2`` and ``d = (theta1 - theta2) / 2`` from the *actual* motor
  positions;
* motors: first-order position servo ``theta' = (theta_ref - theta) / T_servo`` (0 = ideal), optional speed
  limit, references ``theta1_ref = r + d``, ``theta2_ref = r - d`` held between :meth:`SimulatedRobot.set_command`
  calls (zero-order hold), clamped to the motor position limits;
* optional parallel spring per joint ``tau_par = k_par (q - q_rest)`` (the 3-dof setup of Experiment 2);
* optional obstacle (the bar of Experiment 1): a wall with a smooth penalty force acting on one link point;
* measurement: encoder quantization (qbmove: pi/16384 rad per tick) and Gaussian noise (seeded) on
  ``q, theta1, theta2``.

Integrator (fixed step ``sim_dt``, default 1 ms): drift-kick-drift leapfrog (position Verlet).  Per step
``q_m = q + h/2 v``; all position forces (springs, gravity, parallel springs, wall) and ``M(q_m)`` at the
midpoint, the Coriolis terms at the midpoint velocity predicted with the previous acceleration; the kick is
linearly implicit in joint damping and smoothed Coulomb friction, ``(M + h D) dv = h f``,
``D = diag(beta + F_c / v_s sech^2(v / v_s))`` (so a tiny ``v_s`` never destabilises it); then
``q = q_m + h/2 (v + dv)``.  One spring evaluation per step; second order (energy error of the 3-dof chain
without dissipation ~2e-4 J over 3 s at 1 ms, 16x smaller at 0.25 ms).  The springs are explicit: stable for
``h omega < 2``, relative frequency error ``~(h omega)^2 / 24``.  The stiffest setting the paper uses,
``d = 0.44`` rad, gives ``sigma = 3.4`` N m/rad at ``phi = 0`` and 11.5 N m/rad at ``phi = 0.3``; with the
smallest joint inertia of the presets (~7e-4 kg m^2, distal joint of the 3-dof chain) ``h omega = 0.13`` at
1 ms (frequency error < 0.1 %).  Even at the end of the deflection range (0.8 rad, ``sigma ~ 300`` N m/rad)
``h omega ~ 0.65 < 2`` stays stable.  Near and in contact each step is divided into ``contact_substeps``
sub-steps (the wall is much stiffer than the springs).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from soft_ilc_ros.errors import ConfigError, InfeasibleTrajectoryError
from soft_ilc_ros.model.spring import ElasticTransmission, QbmoveSpring, make_spring
from soft_ilc_ros.sim.chain import MAX_JOINTS, PlanarChain, solve_small

__all__ = ['ObstacleConfig', 'RobotConfig', 'Measurement', 'SimulatedRobot', 'robot_config_from_dict',
           'robot_preset', 'ROBOT_PRESETS', 'QBMOVE_TICK', 'spring_energy']

#: qbmove encoder resolution as reported by the firmware (res = 1): pi / 2**14 rad per tick.
QBMOVE_TICK = math.pi / 16384.0
#: Default motor position limits of the qbmove firmware: +-15000 ticks.
QBMOVE_POSITION_LIMIT = 15000 * QBMOVE_TICK
#: Default maximum stiffness preset d of the qbmove firmware: 3000 ticks (~0.575 rad).
QBMOVE_D_MAX = 3000 * QBMOVE_TICK


# ---------------------------------------------------------------------------------------------------------
# configuration
# ---------------------------------------------------------------------------------------------------------
def _num(name: str, value: Any, lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False,
         hi_open: bool = False) -> float:
    """A finite float in the given range, or ConfigError naming ``name`` and the range."""
    rng = f'{"(" if lo_open else "["}{lo:g}, {hi:g}{")" if hi_open else "]"}'
    if isinstance(value, bool):
        raise ConfigError(f'{name}: must be a number in {rng}, got {value!r}')
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'{name}: must be a number in {rng}, got {value!r}') from exc
    ok = math.isfinite(x) and (x > lo if lo_open else x >= lo) and (x < hi if hi_open else x <= hi)
    if not ok:
        raise ConfigError(f'{name}: must be a finite number in {rng}, got {value!r}')
    return x


def _per_joint(name: str, value: Any, n: int, **bounds) -> tuple:
    """Scalar (broadcast), length-1 or length-n sequence of numbers -> tuple of n floats."""
    if isinstance(value, (list, tuple, np.ndarray)):
        vals = list(value)
        if len(vals) == 1:
            vals = vals * n
        if len(vals) != n:
            raise ConfigError(f'{name}: expected 1 or {n} values (one per joint), got {len(vals)}: {list(value)}')
    else:
        vals = [value] * n
    return tuple(_num(f'{name}[{i}]' if n > 1 else name, v, **bounds) for i, v in enumerate(vals))


@dataclass
class ObstacleConfig:
    """A rigid wall (the bar of Experiment 1) acting on one point of the chain by a smooth penalty force.

    The wall is the line through ``(x, y)`` with unit normal ``(cos normal_angle, sin normal_angle)`` pointing
    into free space.  The penetration of the contact point ``p`` is ``delta = -n . (p - p0)``; the normal
    force (N) is ``F = k delta^2 / (2 w)`` for ``0 < delta < w``, ``k (delta - w/2)`` beyond (C^1 at both
    ends, zero away from the wall) plus the damping ``b delta' min(delta / w, 1)``, never pulling.

    Parameters
    ----------
    x, y : float
        A point of the wall in the base frame (m).
    normal_angle : float
        Direction of the free-space normal (rad).
    stiffness : float
        ``k`` (N/m, > 0).
    damping : float
        ``b`` (N s/m, >= 0).
    smoothness : float
        ``w`` (m, > 0): width of the quadratic onset.
    link : int
        0-based link carrying the contact point; -1 = last link.
    point : float or None
        Distance of the contact point from the joint of that link (m); None = the link tip.
    enabled : bool
        False switches the obstacle off (kept for configuration files).
    """

    x: float = 0.0
    y: float = 0.0
    normal_angle: float = 0.0
    stiffness: float = 5000.0
    damping: float = 20.0
    smoothness: float = 5e-4
    link: int = -1
    point: Optional[float] = None
    enabled: bool = True

    @classmethod
    def bar_at_angle(cls, angle: float, radius: float, **kw) -> 'ObstacleConfig':
        """A bar along the ray at ``angle`` from the base: a link rotating positively hits it at ``q = angle``."""
        return cls(x=radius * math.cos(angle), y=radius * math.sin(angle), normal_angle=angle - math.pi / 2, **kw)


@dataclass
class RobotConfig:
    """Everything the simulated robot needs (validated on construction; fields named ``robot.<field>``).

    Per-joint fields accept a scalar or a 1-element sequence (broadcast) or one value per joint.

    Attributes
    ----------
    n_joints : int
        1..3 joints (links), base first.
    link_mass, link_length, link_com, link_inertia : tuple of float
        Per link: mass (kg, > 0; includes the next qbmove carried at its tip), length joint-to-joint (m, > 0),
        centre-of-mass distance from its joint (m, >= 0), inertia about the centre of mass (kg m^2, >= 0).
    gravity : bool
        Gravity on/off.
    g : float
        Gravitational acceleration (m/s^2).
    plane_tilt : float
        Inclination of the plane of motion from horizontal (rad, [0, pi/2]; pi/2 = vertical plane); the
        in-plane gravity is ``g sin(plane_tilt)``.
    gravity_direction : float
        Direction of in-plane gravity measured from the ``q = 0`` axis of the base joint (rad).  The chain
        hangs at rest with all links along this direction.
    damping : tuple of float
        Viscous joint damping (N m s/rad, >= 0).
    coulomb : tuple of float
        Coulomb friction level (N m, >= 0), smoothed as ``coulomb tanh(q' / coulomb_velocity)``.
    coulomb_velocity : float
        Velocity scale of the friction smoothing (rad/s, > 0).
    parallel_stiffness, parallel_rest : tuple of float
        Spring in parallel with each joint ``k_par (q - q_rest)`` (N m/rad >= 0, rad); 0 = none.
    springs : tuple of ElasticTransmission
        The true transmission of each joint.
    servo_time_constant : float
        First-order motor position lag (s, [0, 1]; 0 = ideal servo).
    servo_velocity_limit : float
        Motor speed limit (rad/s, >= 0; 0 = unlimited).
    position_limits : tuple (lower, upper)
        Motor position limits (rad); motor references are clamped into them.
    d_max : float
        Largest admissible stiffness input ``d`` (rad).
    quantization : float
        Encoder resolution on measured q, theta1, theta2 (rad per tick, >= 0; 0 = none).
    noise_std : float
        Standard deviation of Gaussian measurement noise on q, theta1, theta2 (rad, >= 0).
    seed : int or None
        Seed of the noise generator (reproducible runs).
    sim_dt : float
        Internal integration step (s, (0, 0.005]).
    contact_substeps : int
        Sub-steps per step near or in contact with the obstacle (1..100).
    motor_torque_constant : float
        Output-side torque per ampere used for the motor-current estimate (N m/A, > 0).
    obstacle : ObstacleConfig or None
        The optional wall.
    name : str
        Label (preset name or 'custom').
    """

    n_joints: int = 1
    link_mass: Sequence[float] = (0.40,)
    link_length: Sequence[float] = (0.15,)
    link_com: Sequence[float] = (0.11,)
    link_inertia: Sequence[float] = (1.6e-3,)
    gravity: bool = False
    g: float = 9.81
    plane_tilt: float = math.pi / 2
    gravity_direction: float = -math.pi / 2
    damping: Sequence[float] = (0.014,)
    coulomb: Sequence[float] = (0.0,)
    coulomb_velocity: float = 0.02
    parallel_stiffness: Sequence[float] = (0.0,)
    parallel_rest: Sequence[float] = (0.0,)
    springs: Any = field(default_factory=lambda: (QbmoveSpring(),))
    servo_time_constant: float = 0.0
    servo_velocity_limit: float = 0.0
    position_limits: Sequence[float] = (-QBMOVE_POSITION_LIMIT, QBMOVE_POSITION_LIMIT)
    d_max: float = QBMOVE_D_MAX
    quantization: float = 0.0
    noise_std: float = 0.0
    seed: Optional[int] = 0
    sim_dt: float = 1e-3
    contact_substeps: int = 5
    motor_torque_constant: float = 0.6
    obstacle: Optional[ObstacleConfig] = None
    name: str = 'custom'

    def __post_init__(self):
        p = 'robot.'
        if isinstance(self.n_joints, bool) or not isinstance(self.n_joints, (int, np.integer)) \
                or not 1 <= int(self.n_joints) <= MAX_JOINTS:
            raise ConfigError(f'{p}n_joints: must be an integer in [1, {MAX_JOINTS}], got {self.n_joints!r}')
        n = self.n_joints = int(self.n_joints)
        self.link_mass = _per_joint(p + 'link_mass', self.link_mass, n, lo=0.0, hi=100.0, lo_open=True)
        self.link_length = _per_joint(p + 'link_length', self.link_length, n, lo=0.0, hi=10.0, lo_open=True)
        self.link_com = _per_joint(p + 'link_com', self.link_com, n, lo=0.0, hi=10.0)
        self.link_inertia = _per_joint(p + 'link_inertia', self.link_inertia, n, lo=0.0, hi=100.0)
        if not isinstance(self.gravity, (bool, np.bool_)):
            raise ConfigError(f'{p}gravity: must be true or false, got {self.gravity!r}')
        self.gravity = bool(self.gravity)
        self.g = _num(p + 'g', self.g, 0.0, 100.0)
        self.plane_tilt = _num(p + 'plane_tilt', self.plane_tilt, 0.0, math.pi / 2)
        self.gravity_direction = _num(p + 'gravity_direction', self.gravity_direction, -2 * math.pi, 2 * math.pi)
        self.damping = _per_joint(p + 'damping', self.damping, n, lo=0.0, hi=100.0)
        self.coulomb = _per_joint(p + 'coulomb', self.coulomb, n, lo=0.0, hi=100.0)
        self.coulomb_velocity = _num(p + 'coulomb_velocity', self.coulomb_velocity, 0.0, 100.0, lo_open=True)
        self.parallel_stiffness = _per_joint(p + 'parallel_stiffness', self.parallel_stiffness, n, lo=0.0,
                                             hi=1000.0)
        self.parallel_rest = _per_joint(p + 'parallel_rest', self.parallel_rest, n, lo=-2 * math.pi,
                                        hi=2 * math.pi)
        springs = self.springs
        if isinstance(springs, ElasticTransmission):
            springs = (springs,)
        springs = tuple(springs)
        if len(springs) == 1:
            springs = springs * n
        if len(springs) != n or not all(isinstance(s, ElasticTransmission) for s in springs):
            raise ConfigError(f'{p}springs: expected 1 or {n} ElasticTransmission objects, got {springs!r}')
        self.springs = springs
        self.servo_time_constant = _num(p + 'servo_time_constant', self.servo_time_constant, 0.0, 1.0)
        self.servo_velocity_limit = _num(p + 'servo_velocity_limit', self.servo_velocity_limit, 0.0, 1000.0)
        lim = self.position_limits
        if not isinstance(lim, (list, tuple, np.ndarray)) or len(lim) != 2:
            raise ConfigError(f'{p}position_limits: expected [lower, upper] (rad), got {lim!r}')
        lo = _num(p + 'position_limits[0]', lim[0], -4 * math.pi, 4 * math.pi)
        hi = _num(p + 'position_limits[1]', lim[1], -4 * math.pi, 4 * math.pi)
        if not lo < hi:
            raise ConfigError(f'{p}position_limits: lower must be < upper, got [{lo:g}, {hi:g}]')
        self.position_limits = (lo, hi)
        self.d_max = _num(p + 'd_max', self.d_max, 0.0, (hi - lo) / 2, lo_open=True)
        self.quantization = _num(p + 'quantization', self.quantization, 0.0, 0.1)
        self.noise_std = _num(p + 'noise_std', self.noise_std, 0.0, 1.0)
        if self.seed is not None and (isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer))
                                      or self.seed < 0):
            raise ConfigError(f'{p}seed: must be an integer >= 0 or null, got {self.seed!r}')
        self.sim_dt = _num(p + 'sim_dt', self.sim_dt, 0.0, 0.005, lo_open=True)
        if isinstance(self.contact_substeps, bool) or not isinstance(self.contact_substeps, (int, np.integer)) \
                or not 1 <= self.contact_substeps <= 100:
            raise ConfigError(f'{p}contact_substeps: must be an integer in [1, 100], got {self.contact_substeps!r}')
        self.motor_torque_constant = _num(p + 'motor_torque_constant', self.motor_torque_constant, 0.0, 100.0,
                                          lo_open=True)
        ob = self.obstacle
        if ob is not None:
            if not isinstance(ob, ObstacleConfig):
                raise ConfigError(f'{p}obstacle: expected an ObstacleConfig or None, got {ob!r}')
            q = p + 'obstacle.'
            ob.x = _num(q + 'x', ob.x, -10.0, 10.0)
            ob.y = _num(q + 'y', ob.y, -10.0, 10.0)
            ob.normal_angle = _num(q + 'normal_angle', ob.normal_angle, -2 * math.pi, 2 * math.pi)
            ob.stiffness = _num(q + 'stiffness', ob.stiffness, 0.0, 1e7, lo_open=True)
            ob.damping = _num(q + 'damping', ob.damping, 0.0, 1e5)
            ob.smoothness = _num(q + 'smoothness', ob.smoothness, 0.0, 0.1, lo_open=True)
            if isinstance(ob.link, bool) or not isinstance(ob.link, (int, np.integer)) or not -n <= ob.link < n:
                raise ConfigError(f'{q}link: must be an integer in [{-n}, {n - 1}] (-1 = last link), got {ob.link!r}')
            ob.link = int(ob.link) % n
            length = self.link_length[ob.link]
            ob.point = length if ob.point is None else _num(q + 'point', ob.point, 0.0, length)
            ob.enabled = bool(ob.enabled)
            if not ob.enabled:
                self.obstacle = None

    @property
    def g_plane(self) -> float:
        """In-plane gravity magnitude (m/s^2): ``g sin(plane_tilt)`` if gravity is on, else 0."""
        return self.g * math.sin(self.plane_tilt) if self.gravity else 0.0

    def chain(self) -> PlanarChain:
        """The rigid-body chain of this configuration."""
        return PlanarChain(self.link_mass, self.link_length, self.link_com, self.link_inertia,
                           g_plane=self.g_plane, gamma=self.gravity_direction)

    def to_dict(self) -> dict:
        """Plain-data description (springs via their ``to_dict``)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == 'springs':
                v = [s.to_dict() for s in v]
            elif f.name == 'obstacle':
                v = dataclasses.asdict(v) if v is not None else None
            elif isinstance(v, tuple):
                v = list(v)
            out[f.name] = v
        return out


# ---------------------------------------------------------------------------------------------------------
# presets
# ---------------------------------------------------------------------------------------------------------
# Links: the 1-dof / distal link is a 0.15 m bar with flange (0.40 kg, com 0.11 m, J = 1.6e-3 kg m^2), giving
# I = J + m c^2 = 6.44e-3 kg m^2 seen by the joint: +29 % w.r.t. the paper's identified 0.005, and damping
# 0.014 N m s/rad (-30 % w.r.t. 0.02), so the nominal model of the controller is wrong by tens of percent.
# A proximal link of a chain carries the next qbmove (0.45 kg) at its tip: 0.55 kg, 0.10 m, com 0.09 m.
_DISTAL = dict(m=0.40, l=0.15, c=0.11, J=1.6e-3)
_PROXIMAL = dict(m=0.55, l=0.10, c=0.09, J=6.2e-4)
_FLANGE = dict(m=0.15, l=0.10, c=0.06, J=2.0e-4)
_LAB = dict(servo_time_constant=0.01, servo_velocity_limit=8.0, quantization=QBMOVE_TICK, noise_std=0.0)


def _links(*links) -> dict:
    return dict(n_joints=len(links), link_mass=[k['m'] for k in links], link_length=[k['l'] for k in links],
                link_com=[k['c'] for k in links], link_inertia=[k['J'] for k in links])


def _preset_ideal_1dof() -> RobotConfig:
    # exactly the paper's nominal model: I = 0.005 (point mass 0.5 kg at 0.1 m), beta = 0.02, no imperfections
    return RobotConfig(n_joints=1, link_mass=[0.5], link_length=[0.12], link_com=[0.1], link_inertia=[0.0],
                       damping=[0.02], name='ideal_1dof')


def _preset_exp1_1dof() -> RobotConfig:
    return RobotConfig(**_links(_DISTAL), damping=[0.014], coulomb=[0.004], **_LAB, name='exp1_1dof')


def _preset_exp1_impact() -> RobotConfig:
    cfg = _preset_exp1_1dof()
    # the bar is hit at q ~ 0.5 rad, i.e. ~1.4 s into the ramp (27)
    return dataclasses.replace(cfg, obstacle=ObstacleConfig.bar_at_angle(0.5, 0.12), name='exp1_impact')


def _preset_exp2_2dof() -> RobotConfig:
    return RobotConfig(**_links(_PROXIMAL, _DISTAL), damping=[0.02, 0.014], coulomb=[0.005, 0.004], **_LAB,
                       name='exp2_2dof')


def _preset_exp2_3dof() -> RobotConfig:
    # vertical plane, q = 0 stretched horizontally; the base parallel spring balances gravity at q = 0:
    # base gravity torque g (W1 + W2 + W3) = 1.89 N m = 2.0 N m/rad * 0.945 rad
    cfg = RobotConfig(**_links(_PROXIMAL, _PROXIMAL, _FLANGE), damping=[0.02, 0.02, 0.012],
                      coulomb=[0.005, 0.005, 0.003], gravity=True, gravity_direction=-math.pi / 2,
                      parallel_stiffness=[2.0, 0.0, 0.0], parallel_rest=[0.0, 0.0, 0.0], **_LAB, name='exp2_3dof')
    g0 = float(cfg.chain().gravity_torque(np.zeros(3))[0])
    return dataclasses.replace(cfg, parallel_rest=[g0 / 2.0, 0.0, 0.0])


def _preset_exp3_vertical() -> RobotConfig:
    # vertical plane, hanging down at q = pi/4: along (30) (0 .. pi/2) the gravity torque changes sign
    return RobotConfig(**_links(_DISTAL), damping=[0.014], coulomb=[0.004], gravity=True,
                       gravity_direction=math.pi / 4, **_LAB, name='exp3_vertical')


#: Named RobotConfig factories (each call returns a fresh config).
ROBOT_PRESETS = {
    'ideal_1dof': _preset_ideal_1dof,
    'exp1_1dof': _preset_exp1_1dof,
    'exp2_1dof': lambda: dataclasses.replace(_preset_exp1_1dof(), name='exp2_1dof'),
    'exp1_impact': _preset_exp1_impact,
    'exp2_2dof': _preset_exp2_2dof,
    'exp2_3dof': _preset_exp2_3dof,
    'exp3_vertical': _preset_exp3_vertical,
}


def robot_preset(name: str) -> RobotConfig:
    """A fresh :class:`RobotConfig` of the named preset (see :data:`ROBOT_PRESETS`; 'custom' = defaults)."""
    if name == 'custom':
        return RobotConfig()
    if name not in ROBOT_PRESETS:
        raise ConfigError(f'robot.preset: must be one of {["custom"] + sorted(ROBOT_PRESETS)}, got {name!r}')
    return ROBOT_PRESETS[name]()


# ---------------------------------------------------------------------------------------------------------
# builder from parameters
# ---------------------------------------------------------------------------------------------------------
_SCALAR_FIELDS = {f.name for f in dataclasses.fields(RobotConfig)} - {'springs', 'obstacle', 'name'}
_OBSTACLE_FIELDS = {f.name for f in dataclasses.fields(ObstacleConfig)}
_SPRING_PARAMS = ('a', 'k', 'm', 'stiffness', 'max_deflection')


def _flatten(data: Mapping, prefix: str = '') -> dict:
    out = {}
    for k, v in data.items():
        if isinstance(v, Mapping):
            out.update(_flatten(v, f'{prefix}{k}.'))
        else:
            out[f'{prefix}{k}'] = v
    return out


def _as_bool(name: str, v: Any) -> bool:
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, str) and v.lower() in ('true', 'false'):
        return v.lower() == 'true'
    raise ConfigError(f'{name}: must be true or false, got {v!r}')


def _as_int(name: str, v: Any) -> int:
    if isinstance(v, bool) or not (isinstance(v, (int, np.integer)) or (isinstance(v, float) and v.is_integer())):
        raise ConfigError(f'{name}: must be an integer, got {v!r}')
    return int(v)


def robot_config_from_dict(data: Mapping[str, Any], prefix: str = 'robot.') -> RobotConfig:
    """Build and validate a :class:`RobotConfig` from parameters.

    Parameters
    ----------
    data : mapping
        Nested (``{'obstacle': {'enabled': True}}``) or flat dotted (``{'obstacle.enabled': True}``) parameters,
        with or without ``prefix`` in front of the names.  Keys: ``preset`` (start from
        :func:`robot_preset`, default 'custom'), every scalar/per-joint field of :class:`RobotConfig`,
        ``spring`` ('qbmove' | 'linear') with ``spring.a``, ``spring.k``, ``spring.m``, ``spring.stiffness``,
        ``spring.max_deflection`` (scalar or one per joint), ``obstacle.enabled`` and ``obstacle.<field>`` of
        :class:`ObstacleConfig`, or ``obstacle.angle`` (+ optional ``obstacle.radius``) for a bar along a ray
        from the base.
    prefix : str
        Prefix stripped from the keys and used in error messages.

    Returns
    -------
    RobotConfig

    Raises
    ------
    ConfigError
        Unknown key or bad value; the message names ``<prefix><key>``, the allowed range and what came.
    """
    flat = _flatten(data)
    pre = prefix.rstrip('.') + '.' if prefix else ''
    flat = {(k[len(pre):] if pre and k.startswith(pre) else k): v for k, v in flat.items()}
    name = flat.pop('preset', 'custom')
    if not isinstance(name, str):
        raise ConfigError(f'{pre}preset: must be a preset name, got {name!r}')
    base = robot_preset(name)
    kw: dict = {}
    spring_kind = None
    spring_params: dict = {}
    ob_kw: dict = {}
    for key, v in sorted(flat.items()):
        full = pre + key
        if key in _SCALAR_FIELDS:
            if key == 'gravity':
                v = _as_bool(full, v)
            elif key in ('n_joints', 'contact_substeps'):
                v = _as_int(full, v)
            elif key == 'seed':
                v = None if v is None or (not isinstance(v, bool) and isinstance(v, (int, float)) and v < 0) \
                    else _as_int(full, v)
            kw[key] = v
        elif key == 'spring':
            spring_kind = v
        elif key.startswith('spring.') and key[7:] in _SPRING_PARAMS:
            spring_params[key[7:]] = v
        elif key.startswith('obstacle.') and (key[9:] in _OBSTACLE_FIELDS or key[9:] in ('angle', 'radius')):
            ob_kw[key[9:]] = v
        else:
            allowed = sorted(_SCALAR_FIELDS | {'preset', 'spring'} | {f'spring.{p}' for p in _SPRING_PARAMS}
                             | {f'obstacle.{p}' for p in sorted(_OBSTACLE_FIELDS | {'angle', 'radius'})})
            raise ConfigError(f'{full}: unknown robot parameter (allowed: {", ".join(allowed)})')
    n = kw.get('n_joints', base.n_joints)
    if not isinstance(n, int) or not 1 <= n <= MAX_JOINTS:
        raise ConfigError(f'{pre}n_joints: must be an integer in [1, {MAX_JOINTS}], got {n!r}')
    if n != base.n_joints:
        # per-joint fields of the base that the user did not give are broadcast from its first joint
        for f in ('link_mass', 'link_length', 'link_com', 'link_inertia', 'damping', 'coulomb',
                  'parallel_stiffness', 'parallel_rest'):
            kw.setdefault(f, [getattr(base, f)[0]])
        kw.setdefault('springs', (base.springs[0],))
    if spring_kind is not None or spring_params:
        kind = spring_kind if spring_kind is not None else base.springs[0].kind
        if kind not in ('qbmove', 'linear'):
            raise ConfigError(f"{pre}spring: must be 'qbmove' or 'linear', got {kind!r}")
        per = {}
        for p, v in spring_params.items():
            vals = list(v) if isinstance(v, (list, tuple)) else [v]
            if len(vals) == 1:
                vals = vals * n
            if len(vals) != n:
                raise ConfigError(f'{pre}spring.{p}: expected 1 or {n} values, got {len(vals)}')
            per[p] = vals
        springs = []
        for j in range(n):
            try:
                springs.append(make_spring(kind, **{p: vals[j] for p, vals in per.items()}))
            except ConfigError as exc:
                msg = str(exc)
                raise ConfigError(f'{pre}{msg}' if msg.startswith('spring') else f'{pre}spring: {msg}') from exc
        kw['springs'] = tuple(springs)
    if ob_kw:
        enabled = _as_bool(pre + 'obstacle.enabled', ob_kw.pop('enabled', True))
        if not enabled:
            kw['obstacle'] = None
        else:
            if 'link' in ob_kw:
                ob_kw['link'] = _as_int(pre + 'obstacle.link', ob_kw['link'])
            base_ob = base.obstacle
            if 'angle' in ob_kw:
                clash = sorted({'x', 'y', 'normal_angle'} & set(ob_kw))
                if clash:
                    raise ConfigError(f'{pre}obstacle.angle: give either angle (+ radius) or x, y, normal_angle, '
                                      f'not both (also got {", ".join(clash)})')
                angle = _num(pre + 'obstacle.angle', ob_kw.pop('angle'), -2 * math.pi, 2 * math.pi)
                radius = _num(pre + 'obstacle.radius', ob_kw.pop('radius', 0.1), 0.0, 10.0, lo_open=True)
                ob_kw.update(x=radius * math.cos(angle), y=radius * math.sin(angle),
                             normal_angle=angle - math.pi / 2)
            elif 'radius' in ob_kw:
                raise ConfigError(f'{pre}obstacle.radius: only meaningful together with obstacle.angle')
            start = dataclasses.asdict(base_ob) if base_ob is not None else {}
            start.update(ob_kw)
            start['enabled'] = True
            kw['obstacle'] = ObstacleConfig(**start)
    kw['name'] = name
    try:
        return dataclasses.replace(base, **kw)
    except ConfigError as exc:
        msg = str(exc)
        if pre and msg.startswith('robot.') and pre != 'robot.':
            raise ConfigError(pre + msg[len('robot.'):]) from exc
        raise


# ---------------------------------------------------------------------------------------------------------
# simulation
# ---------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Measurement:
    """What the robot's sensors report at one instant.

    Attributes
    ----------
    time : float
        Simulation time (s).
    q : numpy.ndarray
        (J,) link positions as measured (quantized / noisy if configured), rad.
    qd_true : numpy.ndarray
        (J,) true link velocities, rad/s (the hardware has no velocity sensor).
    theta1, theta2 : numpy.ndarray
        (J,) measured motor positions, rad.
    tau : numpy.ndarray
        (J,) elastic torque ``tau(q - r, d)`` of the true spring model, N m.
    motor_current : numpy.ndarray
        (J, 2) model-based motor currents [motor 1, motor 2], A: the torque each motor needs to hold its half
        of the antagonistic spring, ``-tau(q - theta_k, 0) / 2`` divided by ``motor_torque_constant``.
    contact_force : float
        Normal force magnitude of the obstacle on the robot, N (0 without obstacle or contact).
    """

    time: float
    q: np.ndarray
    qd_true: np.ndarray
    theta1: np.ndarray
    theta2: np.ndarray
    tau: np.ndarray
    motor_current: np.ndarray
    contact_force: float


_GL_X, _GL_W = np.polynomial.legendre.leggauss(24)


def spring_energy(spring: ElasticTransmission, phi, d=0.0) -> np.ndarray:
    """Elastic potential ``U(phi, d) = int_0^phi tau(x, d) dx`` (J), Gauss-Legendre (24 nodes), vectorised."""
    phi = np.asarray(phi, dtype=float)[..., None]
    d = np.asarray(d, dtype=float)[..., None]
    x = 0.5 * phi * (_GL_X + 1.0)
    return 0.5 * phi[..., 0] * np.sum(_GL_W * spring.torque(x, d), axis=-1)


class SimulatedRobot:
    """The simulated soft robot (see the module docstring for the model and the integrator).

    Parameters
    ----------
    config : RobotConfig

    Attributes
    ----------
    n_joints : int
    time : float
        Simulation time (s); runs on across :meth:`reset`.
    config : RobotConfig
    chain : PlanarChain
    """

    def __init__(self, config: RobotConfig):
        if not isinstance(config, RobotConfig):
            raise ConfigError(f'robot: expected a RobotConfig, got {type(config).__name__}')
        self.config = config
        self.n_joints = n = config.n_joints
        self.chain = config.chain()
        self._kernel = self.chain.make_kernel()
        self.springs = tuple(config.springs)
        self._rng = np.random.default_rng(config.seed)
        self.time = 0.0
        self._q = [0.0] * n
        self._v = [0.0] * n
        self._th1 = [0.0] * n
        self._th2 = [0.0] * n
        self._ref1 = [0.0] * n
        self._ref2 = [0.0] * n
        self._cmd_d = np.zeros(n)
        ob = config.obstacle
        self._ob = None
        if ob is not None:
            self._ob = (ob.link, float(ob.point), math.cos(ob.normal_angle), math.sin(ob.normal_angle),
                        ob.x, ob.y, ob.stiffness, ob.damping, ob.smoothness)
        self._acc = [0.0] * n
        try:
            self.reset(np.zeros(n))
        except InfeasibleTrajectoryError:
            pass            # the springs cannot hold q = 0: start there with r = 0 (it will fall)

    # -- state ------------------------------------------------------------------------------------------
    @property
    def q(self) -> np.ndarray:
        """True link positions (J,), rad."""
        return np.array(self._q)

    @property
    def qd(self) -> np.ndarray:
        """True link velocities (J,), rad/s."""
        return np.array(self._v)

    @property
    def theta1(self) -> np.ndarray:
        """True motor 1 positions (J,), rad."""
        return np.array(self._th1)

    @property
    def theta2(self) -> np.ndarray:
        """True motor 2 positions (J,), rad."""
        return np.array(self._th2)

    @property
    def r(self) -> np.ndarray:
        """Actual motor equilibrium ``(theta1 + theta2) / 2`` (J,), rad."""
        return 0.5 * (self.theta1 + self.theta2)

    @property
    def d(self) -> np.ndarray:
        """Actual stiffness input ``(theta1 - theta2) / 2`` (J,), rad."""
        return 0.5 * (self.theta1 - self.theta2)

    def elastic_torque(self) -> np.ndarray:
        """True ``tau(q - r, d)`` per joint (J,), N m."""
        phi = self.q - self.r
        d = self.d
        return np.array([float(s.torque(phi[i], d[i])) for i, s in enumerate(self.springs)])

    def static_torque(self, q) -> np.ndarray:
        """Torque ``Delta(q) = G(q) + k_par (q - q_rest)`` the springs must balance to hold pose ``q`` (J,), N m.

        In the paper's per-joint model ``I q'' + beta q' + tau + Delta = 0`` this is ``Delta`` at rest.
        """
        q = self._vec('q', q)
        cfg = self.config
        return self.chain.gravity_torque(q) + np.asarray(cfg.parallel_stiffness) * (q - np.asarray(cfg.parallel_rest))

    def contact_force(self) -> float:
        """Obstacle normal force at the current true state (N)."""
        return self._contact(self._q, self._v)[0]

    def energy(self) -> float:
        """Total mechanical energy (J): kinetic + gravity + parallel springs + elastic transmissions.

        Motors are energy sources: the sum is conserved only with fixed motors and no damping or friction.
        """
        q, qd = self.q, self.qd
        cfg = self.config
        e = self.chain.kinetic_energy(q, qd) + self.chain.potential_energy(q)
        e += 0.5 * float(np.sum(np.asarray(cfg.parallel_stiffness) * (q - np.asarray(cfg.parallel_rest)) ** 2))
        phi, d = q - self.r, self.d
        e += float(sum(spring_energy(s, phi[i], d[i]) for i, s in enumerate(self.springs)))
        if self._ob is not None:
            e += self._contact_energy(q)
        return e

    # -- commands ---------------------------------------------------------------------------------------
    def _vec(self, name: str, x) -> np.ndarray:
        a = np.asarray(x, dtype=float).reshape(-1) if np.ndim(x) else np.full(self.n_joints, float(x))
        if a.shape != (self.n_joints,):
            raise ConfigError(f'{name}: expected {self.n_joints} values (one per joint), got {a.size}')
        if not math.isfinite(float(a.sum())):     # one reduction: NaN/inf anywhere makes the sum non-finite
            raise ConfigError(f'{name}: must be finite, got {a.tolist()}')
        return a

    def _check_d(self, d) -> np.ndarray:
        d = self._vec('d', d)
        dmax = self.config.d_max
        if d.min() < 0.0 or d.max() > dmax + 1e-12:
            raise ConfigError(f'd: must be in [0, d_max={dmax:g}] rad for every joint, got {d.tolist()}')
        return d

    def reset(self, q, qd=None, d=None) -> None:
        """Place the links at ``q`` (velocity ``qd``, default 0) with the motors at the static equilibrium.

        The motor equilibrium ``r`` solves ``tau(q - r, d) = -Delta(q)`` (:meth:`static_torque`), so with
        ``qd = 0`` the robot is at rest under gravity and parallel springs (obstacle forces are not
        included).  The motor references are set to the same positions.

        Parameters
        ----------
        q : array_like (J,)
        qd : array_like (J,), optional
        d : array_like (J,), optional
            Stiffness inputs; default: the last commanded ``d`` (0 at start).

        Raises
        ------
        ConfigError
            Wrong shape / non-finite input, ``d`` outside ``[0, d_max]``.
        InfeasibleTrajectoryError
            The springs cannot hold ``q`` (torque beyond their deflection range).
        """
        q = self._vec('q', q)
        qd = np.zeros(self.n_joints) if qd is None else self._vec('qd', qd)
        d = self._cmd_d.copy() if d is None else self._check_d(d)
        delta = self.static_torque(q)
        phi = np.array([float(s.deflection(-delta[i], d[i])) for i, s in enumerate(self.springs)])
        r = q - phi
        lo, hi = self.config.position_limits
        th1 = np.clip(r + d, lo, hi)
        th2 = np.clip(r - d, lo, hi)
        self._q[:] = q.tolist()
        self._v[:] = qd.tolist()
        self._th1[:] = self._ref1[:] = th1.tolist()
        self._th2[:] = self._ref2[:] = th2.tolist()
        self._cmd_d = d
        self._acc = [0.0] * self.n_joints

    def set_command(self, r, d) -> None:
        """Motor references ``theta1_ref = r + d``, ``theta2_ref = r - d`` (clamped to the position limits),
        held until the next call.

        Raises
        ------
        ConfigError
            Wrong shape, non-finite values, ``d`` outside ``[0, d_max]`` (nothing is applied then).
        """
        r = self._vec('r', r)
        d = self._check_d(d)
        lo, hi = self.config.position_limits
        # plain floats: this runs every control period of a real-time driver
        for k, (rk, dk) in enumerate(zip(r.tolist(), d.tolist())):
            self._ref1[k] = min(hi, max(lo, rk + dk))
            self._ref2[k] = min(hi, max(lo, rk - dk))
        self._cmd_d = d
        if self.config.servo_time_constant == 0.0 and self.config.servo_velocity_limit == 0.0:
            self._th1[:] = self._ref1
            self._th2[:] = self._ref2

    # -- integration ------------------------------------------------------------------------------------
    def advance(self, duration: float) -> None:
        """Integrate the dynamics for ``duration`` seconds (steps of at most ``sim_dt``, exactly covering it)."""
        duration = _num('duration', duration, 0.0, 1e6)
        if duration == 0.0:
            return
        steps = max(1, math.ceil(duration / self.config.sim_dt - 1e-9))
        t0 = self.time
        self._integrate(steps, duration / steps, True)
        self.time = t0 + duration

    def _integrate(self, steps: int, h: float, allow_substeps: bool) -> None:
        cfg = self.config
        n = self.n_joints
        q, v, th1, th2, ref1, ref2 = self._q, self._v, self._th1, self._th2, self._ref1, self._ref2
        kernel = self._kernel
        spring_torque = [s.torque_scalar for s in self.springs]
        beta = cfg.damping
        fc = cfg.coulomb
        has_fc = any(x > 0.0 for x in fc)
        vs = cfg.coulomb_velocity
        kp = cfg.parallel_stiffness
        qr = cfg.parallel_rest
        has_par = any(x > 0.0 for x in kp)
        T = cfg.servo_time_constant
        vmax = cfg.servo_velocity_limit * h
        alpha = 1.0 - math.exp(-h / T) if T > 0.0 else 1.0
        hh = 0.5 * h
        acc = self._acc
        servo = T > 0.0 or vmax > 0.0
        ob = self._ob
        tanh = math.tanh
        rng = range(n)
        for _ in range(steps):
            if ob is not None and allow_substeps and self._near_contact(q, v, h):
                self._integrate(cfg.contact_substeps, h / cfg.contact_substeps, False)
                continue
            if servo:       # first-order lag, exact over the step, then the speed limit
                for k in rng:
                    for th, ref in ((th1, ref1), (th2, ref2)):
                        dth = (ref[k] - th[k]) * alpha
                        if vmax > 0.0:
                            dth = max(-vmax, min(vmax, dth))
                        th[k] += dth
            # drift half a step: position forces are evaluated at the midpoint (second order for them)
            for k in rng:
                q[k] += hh * v[k]
            r = [0.5 * (th1[k] + th2[k]) for k in rng]
            dd = [0.5 * (th1[k] - th2[k]) for k in rng]
            phi = [q[k] - r[k] for k in rng]
            tau = [spring_torque[k](phi[k], dd[k]) for k in rng]
            ext = self._contact(q, v)[1] if ob is not None else None
            # velocity terms (Coriolis) at the midpoint velocity predicted with the last acceleration
            M, bias = kernel(q, [v[k] + hh * acc[k] for k in rng])
            f = [-bias[k] - tau[k] - beta[k] * v[k] for k in rng]
            diag = list(beta)
            if has_fc:
                for k in rng:
                    t = tanh(v[k] / vs)
                    f[k] -= fc[k] * t
                    diag[k] += fc[k] / vs * (1.0 - t * t)
            if has_par:
                for k in rng:
                    f[k] -= kp[k] * (q[k] - qr[k])
            if ext is not None:
                for k in rng:
                    f[k] += ext[k]
            # (M + h D) dv = h f   -- linearly implicit in damping and friction
            if n == 1:
                A = (M[0] + h * diag[0],)
            elif n == 2:
                A = (M[0] + h * diag[0], M[1], M[2] + h * diag[1])
            else:
                A = (M[0] + h * diag[0], M[1], M[2], M[3] + h * diag[1], M[4], M[5] + h * diag[2])
            dv = solve_small(A, [h * x for x in f])
            for k in rng:
                v[k] += dv[k]
                q[k] += hh * v[k]
                acc[k] = dv[k] / h

    # -- obstacle ---------------------------------------------------------------------------------------
    def _contact_point(self, q, v):
        """Contact point position, velocity and Jacobian columns (lists) for the obstacle's link point."""
        link, s = self._ob[0], self._ob[1]
        lengths = self.config.link_length
        phi = 0.0
        px = py = vx = vy = 0.0
        w = 0.0
        cols = []
        arms = []
        for i in range(link + 1):
            phi += q[i]
            w += v[i]
            arm = lengths[i] if i < link else s
            c, sn = math.cos(phi), math.sin(phi)
            px += arm * c
            py += arm * sn
            vx -= arm * sn * w
            vy += arm * c * w
            arms.append((-arm * sn, arm * c))
        # column j of the Jacobian: sum of the arm derivatives of links j..link
        for j in range(self.n_joints):
            if j > link:
                cols.append((0.0, 0.0))
            else:
                cols.append((sum(a[0] for a in arms[j:]), sum(a[1] for a in arms[j:])))
        return px, py, vx, vy, cols

    def _penetration(self, q, v):
        _, _, nx, ny, x0, y0 = self._ob[:6]
        px, py, vx, vy, cols = self._contact_point(q, v)
        delta = -(nx * (px - x0) + ny * (py - y0))
        return delta, -(nx * vx + ny * vy), cols

    def _near_contact(self, q, v, h) -> bool:
        delta, ddelta, _ = self._penetration(q, v)
        return delta > -(2e-3 + 3.0 * h * abs(ddelta))

    def _contact(self, q, v):
        """(normal force N, generalized joint torques list) of the obstacle at state (q, v)."""
        if self._ob is None:
            return 0.0, [0.0] * self.n_joints
        nx, ny, k, b, w = self._ob[2], self._ob[3], self._ob[6], self._ob[7], self._ob[8]
        delta, ddelta, cols = self._penetration(q, v)
        if delta <= 0.0:
            return 0.0, [0.0] * self.n_joints
        if delta < w:
            F = k * delta * delta / (2.0 * w) + b * ddelta * delta / w
        else:
            F = k * (delta - 0.5 * w) + b * ddelta
        F = max(F, 0.0)
        # force F n on the contact point -> joint torques J^T (F n)
        return F, [F * (nx * c[0] + ny * c[1]) for c in cols]

    def _contact_energy(self, q) -> float:
        delta = self._penetration(list(q), [0.0] * self.n_joints)[0]
        k, w = self._ob[6], self._ob[8]
        if delta <= 0.0:
            return 0.0
        if delta < w:
            return k * delta ** 3 / (6.0 * w)
        return k * (w * w / 6.0 + 0.5 * (delta - 0.5 * w) ** 2 - w * w / 8.0)

    # -- sensors ----------------------------------------------------------------------------------------
    def _sense(self, x: np.ndarray) -> np.ndarray:
        cfg = self.config
        if cfg.noise_std > 0.0:
            x = x + self._rng.normal(0.0, cfg.noise_std, size=x.shape)
        if cfg.quantization > 0.0:
            x = np.round(x / cfg.quantization) * cfg.quantization
        return x

    def measure(self) -> Measurement:
        """Sensor readings now (see :class:`Measurement`)."""
        q, th1, th2 = self.q, self.theta1, self.theta2
        r, d = 0.5 * (th1 + th2), 0.5 * (th1 - th2)
        tau = np.empty(self.n_joints)
        cur = np.empty((self.n_joints, 2))
        kt = self.config.motor_torque_constant
        for i, s in enumerate(self.springs):
            qi = float(q[i])
            tau[i] = s.torque_scalar(qi - float(r[i]), float(d[i]))
            # antagonistic split tau(phi, d) = [tau(q - theta1, 0) + tau(q - theta2, 0)] / 2 (exact for (25))
            cur[i, 0] = -0.5 * s.torque_scalar(qi - float(th1[i]), 0.0) / kt
            cur[i, 1] = -0.5 * s.torque_scalar(qi - float(th2[i]), 0.0) / kt
        return Measurement(time=self.time, q=self._sense(q), qd_true=self.qd, theta1=self._sense(th1),
                           theta2=self._sense(th2), tau=tau, motor_current=cur,
                           contact_force=float(self.contact_force()))
