"""One configuration format for everything: a ROS 2 parameters YAML file.

A file holds one section per node, exactly as ``ros2 run ... --ros-args --params-file`` reads it::

    controller:                 # the ILC controller node
      ros__parameters:
        joints: [qbmove1]
        model: {inertia: [0.005]}      # nested dicts flatten to dotted names: model.inertia
        R: 1.0
    sim_driver:                 # the simulated robot
      ros__parameters:
        robot.gravity: false
    /**:                        # wildcard section: applies to every node (overridden by a named section)
      ros__parameters:
        joints: [qbmove1]

Only ROS-representable values are accepted: bool, integer, double, string and non-empty
homogeneous arrays of them.  ROS reads ``1`` as an integer and ``1.0`` as a double; this
loader accepts an integer where a double is expected (and converts it), but the shipped files
always write doubles with a dot so that the ROS nodes, which declare statically typed
parameters, accept them too (``strict=True`` checks exactly that).

Node sections are matched like ROS 2 does: ``/**`` (and ``/**/name``, ``/*/name``) wildcard
sections apply first, the section named after the node overrides them.  Relative file names
(``trajectory.path``, ``stiffness.path``) are resolved against the folder of the YAML file.
Overrides on top of a file (``soft-ilc --set controller.stiffness.value=[0.44]``) use the same
names; that is how one file (config/paper_exp3.yaml) serves the three stiffness cases of Exp. 3.

The parameter *schema* (:data:`CONTROLLER_SCHEMA`, :data:`SIM_DRIVER_SCHEMA`) is the single
source of names, types, defaults, ranges and descriptions; the ROS nodes declare their
parameters from it (:func:`descriptor_fields`) and build the same typed configs with
:meth:`ControllerConfig.from_params` / :meth:`SimDriverConfig.from_params`.
"""
from __future__ import annotations

import difflib
import hashlib
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np
import yaml

from soft_ilc_ros.errors import ConfigError

__all__ = [
    'ParamSpec', 'CONTROLLER_SCHEMA', 'SIM_DRIVER_SCHEMA', 'SCHEMAS', 'CONTROLLER_NODE',
    'SIM_DRIVER_NODE', 'load_params_file', 'parse_params', 'flatten', 'unflatten', 'node_params',
    'validate_params', 'descriptor_fields', 'ControllerConfig', 'SimDriverConfig',
    'load_experiment', 'parse_override', 'fingerprint',
]

CONTROLLER_NODE = 'controller'
SIM_DRIVER_NODE = 'sim_driver'

#: ROS 2 parameter type names and their rcl_interfaces/ParameterType ids.
ROS_TYPE_IDS = {
    'bool': 1, 'integer': 2, 'double': 3, 'string': 4,
    'bool_array': 6, 'integer_array': 7, 'double_array': 8, 'string_array': 9,
}
#: Parameters every ROS node may carry; accepted and ignored by the validation.
ROS_BUILTIN = ('use_sim_time', 'start_type_description_service')
ROS_BUILTIN_PREFIXES = ('qos_overrides.',)


# --------------------------------------------------------------------------------------------
# Schema
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ParamSpec:
    """One declared parameter.

    Attributes
    ----------
    name : str
        Dotted ROS parameter name (without the node name).
    type : str
        One of ``bool, integer, double, string`` or ``<scalar>_array``.
    default : Any
        Default value (``None``: required, no default).
    description : str
        One line for ``ros2 param describe`` and for error messages.
    min, max : float or None
        Allowed range for numbers (for arrays: for each element).
    min_open, max_open : bool
        The bound itself is excluded (``> min`` instead of ``>= min``).
    read_only : bool
        Cannot be changed while the node runs (needs a restart/reset).
    choices : tuple of str or None
        Allowed strings.
    per_joint : bool
        Array with one entry per joint (1 entry is broadcast to every joint).
    length : tuple of int or None
        Allowed array lengths (not per joint).
    optional : bool
        With ``default=None``: may stay unset (declare by type only); an unset parameter is left
        out of the validated set so that the builder's own default applies (``robot.*``: the
        preset's value).
    """

    name: str
    type: str
    default: Any
    description: str
    min: float | None = None
    max: float | None = None
    min_open: bool = False
    max_open: bool = False
    read_only: bool = False
    choices: tuple | None = None
    per_joint: bool = False
    length: tuple | None = None
    optional: bool = False

    @property
    def required(self) -> bool:
        return self.default is None and not self.optional

    @property
    def is_array(self) -> bool:
        return self.type.endswith('_array')

    @property
    def scalar_type(self) -> str:
        return self.type[:-6] if self.is_array else self.type

    def range_text(self) -> str:
        """Human text of the allowed values, e.g. ``(0, 1]`` or ``one of qbmove|linear``."""
        if self.choices:
            return 'one of ' + '|'.join(self.choices)
        if self.min is None and self.max is None:
            return ''
        lo = '-inf' if self.min is None else _fmt(self.min)
        hi = 'inf' if self.max is None else _fmt(self.max)
        return ('(' if self.min_open or self.min is None else '[') + lo + ', ' + hi + \
            (')' if self.max_open or self.max is None else ']')


def _fmt(x: float) -> str:
    return repr(float(x)) if isinstance(x, float) else str(x)


def _p(name, type_, default, description, **kw) -> ParamSpec:
    return ParamSpec(name, type_, default, description, **kw)


def _robust_default(name: str):
    """Default of a RobustOptions field as a ROS value (None -> 0.0: "off" / "use the other cut-off")."""
    from soft_ilc_ros.ilc.learner import RobustOptions
    f = RobustOptions.__dataclass_fields__[name]
    value = f.default
    return 0.0 if value is None else (float(value) if isinstance(value, int) and not isinstance(value, bool)
                                      else value)


#: Parameters of the ILC controller node (section ``controller``).
CONTROLLER_SCHEMA: tuple[ParamSpec, ...] = (
    _p('joints', 'string_array', None,
       'Names of the devices (joints) this controller drives, e.g. [qbmove1, qbmove2]', read_only=True),
    # nominal joint model used by (11), (14)-(15)
    _p('model.inertia', 'double_array', [0.005], 'I_i: inertia seen by each joint (kg m^2), (11)/(15)',
       min=0.0, max=100.0, min_open=True, per_joint=True, read_only=True),
    _p('model.damping', 'double_array', [0.02], 'beta_i: viscous damping of each joint (N m s/rad), (11)/(15)',
       min=0.0, max=100.0, per_joint=True, read_only=True),
    _p('model.load_torque', 'double_array', [0.0],
       'Delta_i: torque holding each joint at the initial pose (N m), (11)', min=-100.0, max=100.0,
       per_joint=True, read_only=True),
    _p('model.spring', 'string', 'qbmove', 'Elastic transmission model tau_i, (25)',
       choices=('qbmove', 'linear'), read_only=True),
    _p('model.qbmove.a', 'double', 6.7328, 'qbmove spring constant a (1/rad), (25)',
       min=0.0, max=100.0, min_open=True, read_only=True),
    _p('model.qbmove.k', 'double', 0.0222, 'qbmove spring constant k (N m), (25)',
       min=0.0, max=10.0, min_open=True, read_only=True),
    _p('model.qbmove.m', 'double', 0.5, 'qbmove spring constant m (N m/rad), (25)',
       min=0.0, max=100.0, read_only=True),
    _p('model.linear.stiffness', 'double_array', [1.0], 'Stiffness of a linear spring per joint (N m/rad)',
       min=0.0, max=1.0e4, min_open=True, per_joint=True, read_only=True),
    _p('model.max_deflection', 'double', 0.0,
       'Mechanical deflection range |q - r| of the spring (rad); 0 = the spring model default',
       min=0.0, max=3.2, read_only=True),
    # LQ design (17)-(24)
    _p('Q', 'double_array', [1.0, 0.01],
       'LQ state weight (17): diagonal [q_p, q_d] or the full 2x2 matrix row-major (symmetric positive definite)',
       length=(2, 4), read_only=True),
    _p('R', 'double', 1.0, 'LQ input weight (17) (used when delta = 0)', min=0.0, max=1.0e6, min_open=True,
       read_only=True),
    _p('R_joints', 'double_array', None,
       'Per-joint LQ input weights R_i (17), one per entry of joints; unset or [] = R for every joint '
       '(a larger R_i softens that joint\'s on-line feedback, e.g. light distal joints vs the loop delay)',
       min=0.0, max=1.0e6, min_open=True, per_joint=True, optional=True, read_only=True),
    _p('delta', 'double', 0.0,
       'Stiffness budget (9) in N m/rad: > 0 chooses R automatically so that max sigma|K_pon| <= delta; 0 = use R',
       min=0.0, max=1.0e3, read_only=True),
    _p('epsilon', 'double', 0.9, 'epsilon of the iterative gain (22)/(24)', min=0.0, max=1.0, max_open=True,
       read_only=True),
    _p('alpha', 'double', 1.0, 'Forgetting factor of the learning law r_ff^{k+1} = alpha r^k + K_off e^k',
       min=0.0, max=1.0, min_open=True),
    _p('control_rate', 'double', 200.0, 'Control (sampling) rate of the trial grid (Hz)', min=1.0, max=5000.0,
       read_only=True),
    # desired motion
    _p('trajectory.type', 'string', 'paper_exp1', 'Desired trajectory qhat(t)',
       choices=('paper_exp1', 'paper_exp2', 'paper_exp3', 'min_jerk', 'csv'), read_only=True),
    _p('trajectory.duration', 'double', 0.0, 'Trial duration t_f (s); 0 = the default of the trajectory type',
       min=0.0, max=3600.0, read_only=True),
    _p('trajectory.start', 'double_array', [0.0], 'min_jerk: start position per joint (rad)',
       min=-2 * math.pi, max=2 * math.pi, per_joint=True, read_only=True),
    _p('trajectory.goal', 'double_array', [0.7854], 'min_jerk: goal position per joint (rad)',
       min=-2 * math.pi, max=2 * math.pi, per_joint=True, read_only=True),
    _p('trajectory.hold_before', 'double', 0.0, 'min_jerk: rest at start before moving (s)', min=0.0, max=600.0,
       read_only=True),
    _p('trajectory.hold_after', 'double', 0.0, 'min_jerk: rest at goal after moving (s)', min=0.0, max=600.0,
       read_only=True),
    _p('trajectory.path', 'string', '', 'csv: file with columns t, q_1..q_J (relative to the YAML file)',
       read_only=True),
    _p('trajectory.smoothing', 'double', 0.0,
       'csv: smoothing of the spline through the samples (0 = the default of SampledTrajectory)',
       min=0.0, max=1.0e6, read_only=True),
    # stiffness input d(t)
    _p('stiffness.type', 'string', 'constant', 'Stiffness input profile d(t)',
       choices=('constant', 'piecewise_linear', 'csv', 'paper_exp2'), read_only=True),
    _p('stiffness.value', 'double_array', [0.0], 'constant: stiffness input d per joint (rad)',
       min=0.0, max=1.0, per_joint=True, read_only=True),
    _p('stiffness.times', 'double_array', [0.0], 'piecewise_linear: knot times (s), increasing',
       min=0.0, max=3600.0, read_only=True),
    _p('stiffness.values', 'double_array', [0.0],
       'piecewise_linear: d at the knots, row-major (len(times) x joints) (rad)', min=0.0, max=1.0,
       read_only=True),
    _p('stiffness.path', 'string', '', 'csv: file with columns t, d_1..d_J (relative to the YAML file)',
       read_only=True),
    _p('stiffness.profiles', 'string_array', ['auto'],
       "paper_exp2: profile per joint among a|b|c (Fig. 6); [auto] = the paper's assignment",
       read_only=True),
    # measurement and robustness
    _p('velocity_filter_cutoff', 'double', 15.0, 'Cut-off of the causal velocity estimator (Hz)',
       min=0.0, max=2500.0, min_open=True, read_only=True),
) + tuple(
    # robust.*: the options of soft_ilc_ros.ilc.learner.RobustOptions; defaults are read from it
    _p('robust.' + name, type_, _robust_default(field_), desc, **kw)
    for name, field_, type_, desc, kw in (
        ('q_filter_cutoff', 'q_filter_cutoff_hz', 'double',
         'Zero-phase Q-filter of the learned increment (Hz); 0 = off', dict(min=0.0, max=2500.0)),
        ('keep_best', 'keep_best', 'bool',
         'Roll back to the best trial (and shrink the learning gain) when E(k) exceeds rollback_tolerance x best',
         {}),
        ('rollback_tolerance', 'rollback_tolerance', 'double', 'Ratio E(k)/E_best that triggers a roll-back',
         dict(min=1.0, max=100.0, min_open=True)),
        ('gain', 'gain', 'double', 'Initial learning-gain scale gamma', dict(min=0.0, max=1.0, min_open=True)),
        ('gain_shrink', 'gain_shrink', 'double', 'Factor applied to gamma at each roll-back',
         dict(min=0.0, max=1.0, min_open=True)),
        ('min_gain', 'min_gain', 'double', 'Lower bound of gamma (<= robust.gain)',
         dict(min=0.0, max=1.0, min_open=True)),
        ('dead_zone', 'dead_zone', 'double', 'Position-error dead-zone of the update (rad); 0 = off',
         dict(min=0.0, max=1.0)),
        ('leak', 'leak', 'double', 'Forgetting of the update towards r0', dict(min=0.0, max=1.0, max_open=True)),
        ('offline_velocity', 'offline_velocity', 'string',
         "Velocity error of the off-line update: 'zero_phase' (derivative of the zero-phase filtered q) or "
         "'online' (the causal on-line estimate)", dict(choices=('zero_phase', 'online'))),
        ('offline_velocity_cutoff', 'offline_velocity_cutoff_hz', 'double',
         "Low-pass cut-off before differentiating for 'zero_phase' (Hz); 0 = velocity_filter_cutoff",
         dict(min=0.0, max=2500.0)),
        ('filtered_reference_velocity', 'filtered_reference_velocity', 'bool',
         'Compare the estimated velocity with the reference velocity passed through the same causal filter', {}),
    )
) + (
    # trial logistics (ROS controller node)
    _p('homing_time', 'double', 2.0, 'Time to move to qhat(0) before a trial (s)', min=0.0, max=600.0),
    _p('settle_time', 'double', 1.0, 'Rest at qhat(0) before a trial (s)', min=0.0, max=600.0),
    _p('auto_update', 'bool', True, 'learn: update the feedforward automatically after each trial'),
    _p('max_iterations', 'integer', 100, 'learn: stop after this many trials', min=1, max=1000000),
    _p('error_threshold', 'double', 0.0, 'learn: stop when E(k) (26) falls below this (rad); 0 = never',
       min=0.0, max=10.0),
    _p('abort_error', 'double', 0.5, 'Abort a trial when |qhat - q| exceeds this (rad)', min=0.0, max=10.0,
       min_open=True),
    _p('state_timeout', 'double', 0.2, 'Abort a trial when no joint state arrives for this long (s)',
       min=0.0, max=60.0, min_open=True),
    _p('storage_dir', 'string', '~/.ros/soft_ilc', 'Where the learned state is persisted', read_only=True),
    _p('record', 'bool', True, 'Record every trial to a rosbag2 (MCAP)'),
    # baseline controller (Experiment 1, impact)
    _p('baseline', 'string', 'ilc', "Controller: 'ilc' or the paper's high-gain PII feedback (28) as a baseline",
       choices=('ilc', 'pii'), read_only=True),
    _p('pii.kp', 'double', 2.0, 'PII (28): proportional gain (rad/rad)', min=0.0, max=1000.0),
    _p('pii.ki', 'double', 2.0, 'PII (28): integral gain (1/s)', min=0.0, max=1000.0),
    _p('pii.kii', 'double', 0.3, 'PII (28): double-integral gain (1/s^2)', min=0.0, max=1000.0),
)

#: Parameters of the simulated robot driver node (section ``sim_driver``); ``robot.*`` is RobotConfig.
SIM_DRIVER_SCHEMA: tuple[ParamSpec, ...] = (
    _p('joints', 'string_array', None, 'Device (joint) names of the simulated chain, base first', read_only=True),
    _p('rate', 'double', 200.0, 'joint_states publishing / command sampling rate (Hz)', min=1.0, max=5000.0,
       read_only=True),
    _p('command_timeout', 'double', 0.5, 'Hold the current position after this long without commands (s)',
       min=0.0, max=60.0, min_open=True),
    _p('initial_position', 'double_array', [0.0], 'Link positions at start-up per joint (rad)',
       min=-2 * math.pi, max=2 * math.pi, per_joint=True, read_only=True),
    _p('velocity_source', 'string', 'estimate',
       "Published shaft velocity: 'estimate' (finite difference + smoothing, as the hardware) or 'true'",
       choices=('estimate', 'true')),
    _p('velocity_smoothing', 'double', 0.2, 'Weight of the newest difference in the velocity smoothing',
       min=0.0, max=1.0, min_open=True),
    _p('loop_mode', 'string', 'thread', "Driver loop: 'thread' (absolute deadlines) or 'timer'",
       choices=('thread', 'timer'), read_only=True),
    _p('timing_report_period', 'double', 1.0, 'Period of the ~/timing report (s); 0 = off', min=0.0,
       max=3600.0),
    _p('robot.preset', 'string', 'custom',
       'RobotConfig preset the other robot.* parameters modify (custom = RobotConfig defaults)', read_only=True,
       choices=('custom', 'ideal_1dof', 'exp1_1dof', 'exp1_impact', 'exp2_1dof', 'exp2_2dof', 'exp2_3dof',
                'exp3_vertical')),
) + tuple(
    # robot.*: RobotConfig fields (sim/robot.py validates their ranges); unset = the preset's value
    _p('robot.' + name, type_, None, desc, optional=True, read_only=True, per_joint=per_joint, length=length)
    for name, type_, desc, per_joint, length in (
        ('link_mass', 'double_array', 'Link mass incl. what it carries (kg), per link', True, None),
        ('link_length', 'double_array', 'Link length joint to joint (m), per link', True, None),
        ('link_com', 'double_array', 'Centre of mass distance from the joint (m), per link', True, None),
        ('link_inertia', 'double_array', 'Link inertia about its centre of mass (kg m^2), per link', True, None),
        ('gravity', 'bool', 'Gravity on (vertical plane) or off (horizontal)', False, None),
        ('g', 'double', 'Gravitational acceleration (m/s^2)', False, None),
        ('plane_tilt', 'double', 'Inclination of the plane of motion from horizontal (rad)', False, None),
        ('gravity_direction', 'double', 'In-plane gravity direction from the q = 0 axis (rad)', False, None),
        ('damping', 'double_array', 'True viscous joint damping (N m s/rad), per joint', True, None),
        ('coulomb', 'double_array', 'Coulomb friction level (N m), per joint', True, None),
        ('coulomb_velocity', 'double', 'Velocity scale of the friction smoothing (rad/s)', False, None),
        ('parallel_stiffness', 'double_array', 'Parallel spring stiffness (N m/rad), per joint; 0 = none', True,
         None),
        ('parallel_rest', 'double_array', 'Parallel spring rest angle (rad), per joint', True, None),
        ('spring', 'string', "True transmission: 'qbmove' or 'linear'", False, None),
        ('spring.a', 'double_array', 'True qbmove constant a (1/rad), per joint', True, None),
        ('spring.k', 'double_array', 'True qbmove constant k (N m), per joint', True, None),
        ('spring.m', 'double_array', 'True qbmove constant m (N m/rad), per joint', True, None),
        ('spring.stiffness', 'double_array', 'True linear spring stiffness (N m/rad), per joint', True, None),
        ('spring.max_deflection', 'double_array', 'True deflection range (rad), per joint', True, None),
        ('servo_time_constant', 'double', 'First-order motor position lag (s); 0 = ideal servo', False, None),
        ('servo_velocity_limit', 'double', 'Motor speed limit (rad/s); 0 = unlimited', False, None),
        ('position_limits', 'double_array', 'Motor position limits [lower, upper] (rad)', False, (2,)),
        ('d_max', 'double', 'Largest admissible stiffness input d (rad)', False, None),
        ('quantization', 'double', 'Encoder resolution (rad per tick; qbmove pi/16384); 0 = none', False, None),
        ('noise_std', 'double', 'Gaussian measurement noise (rad)', False, None),
        ('seed', 'integer', 'Noise seed (>= 0; -1 = random)', False, None),
        ('sim_dt', 'double', 'Internal integration step (s)', False, None),
        ('contact_substeps', 'integer', 'Integration sub-steps near the obstacle', False, None),
        ('motor_torque_constant', 'double', 'Torque per ampere for the motor-current estimate (N m/A)', False,
         None),
        ('obstacle.enabled', 'bool', 'Obstacle (the bar of Exp. 1) present', False, None),
        ('obstacle.angle', 'double', 'Bar along the ray at this angle from the base (rad)', False, None),
        ('obstacle.radius', 'double', 'Distance of the bar point from the base for obstacle.angle (m)', False,
         None),
        ('obstacle.x', 'double', 'A point of the wall, x (m)', False, None),
        ('obstacle.y', 'double', 'A point of the wall, y (m)', False, None),
        ('obstacle.normal_angle', 'double', 'Direction of the wall normal into free space (rad)', False, None),
        ('obstacle.stiffness', 'double', 'Contact stiffness (N/m)', False, None),
        ('obstacle.damping', 'double', 'Contact damping (N s/m)', False, None),
        ('obstacle.smoothness', 'double', 'Width of the smooth contact onset (m)', False, None),
        ('obstacle.link', 'integer', 'Link carrying the contact point (0-based; -1 = last)', False, None),
        ('obstacle.point', 'double', 'Contact point distance from that link joint (m); unset = the tip', False,
         None),
    ))

SCHEMAS: dict[str, tuple[ParamSpec, ...]] = {
    CONTROLLER_NODE: CONTROLLER_SCHEMA,
    SIM_DRIVER_NODE: SIM_DRIVER_SCHEMA,
}


def descriptor_fields(spec: ParamSpec) -> dict:
    """Fields of an ``rcl_interfaces/ParameterDescriptor`` for ``spec`` (no rclpy import here).

    Returns
    -------
    dict
        ``name, type (ParameterType id), description, additional_constraints, read_only`` and,
        for numbers, ``floating_point_range`` or ``integer_range`` as ``(from, to, step)``
        (ROS ranges are closed; open bounds are checked by :func:`validate_params`).
    """
    out = {
        'name': spec.name,
        'type': ROS_TYPE_IDS[spec.type],
        'description': spec.description,
        'additional_constraints': _constraint_text(spec),
        'read_only': spec.read_only,
    }
    if not spec.is_array and spec.type in ('double', 'integer') and (spec.min is not None
                                                                       or spec.max is not None):
        lo = spec.min if spec.min is not None else -1e300
        hi = spec.max if spec.max is not None else 1e300
        if spec.type == 'double':
            out['floating_point_range'] = (float(lo), float(hi), 0.0)
        else:
            out['integer_range'] = (int(lo), int(hi), 1)
    return out


def _constraint_text(spec: ParamSpec) -> str:
    parts = []
    r = spec.range_text()
    if r:
        parts.append(('each element ' if spec.is_array else '') + r)
    if spec.per_joint:
        parts.append('one entry per joint (or one for all)')
    if spec.length:
        parts.append('length ' + ' or '.join(str(n) for n in spec.length))
    return '; '.join(parts)


# --------------------------------------------------------------------------------------------
# Reading ROS parameter files
# --------------------------------------------------------------------------------------------
def flatten(tree: Mapping, prefix: str = '', where: str = '') -> dict[str, Any]:
    """Flatten nested dicts to dotted names exactly as ROS 2 does (``a: {b: 1}`` -> ``a.b``).

    Raises
    ------
    ConfigError
        On a name given twice (nested and dotted) or on a non-string key.
    """
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if not isinstance(key, str) or not key:
            raise ConfigError(f'{where}{prefix}{key!r}: parameter names must be non-empty strings, '
                              f'got {type(key).__name__} {key!r}')
        name = prefix + key
        if isinstance(value, Mapping):
            if not value:
                raise ConfigError(f'{where}{name}: empty mapping; ROS 2 parameters need a value')
            sub = flatten(value, name + '.', where)
            dup = sorted(set(sub) & set(out))
        else:
            sub = {name: value}
            dup = [name] if name in out else []
        if dup:
            raise ConfigError(f'{where}{dup[0]}: given twice (nested and dotted spelling)')
        out.update(sub)
    return out


def unflatten(flat: Mapping[str, Any]) -> dict:
    """Inverse of :func:`flatten`: dotted names to nested dicts."""
    root: dict = {}
    for name, value in flat.items():
        node = root
        parts = name.split('.')
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return root


_FLOATLIKE = re.compile(r'^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$')


def _check_ros_value(name: str, value: Any) -> Any:
    """Reject values a ROS 2 parameters file cannot hold; return the value (lists kept)."""
    if value is None:
        raise ConfigError(f'{name}: no value given (null); ROS 2 parameters need a bool, integer, '
                          'double, string or an array of one of them')
    if isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (list, tuple)):
        if not value:
            raise ConfigError(f'{name}: empty array; ROS 2 parameter files cannot type an empty array, '
                              'give at least one element')
        kinds = {_scalar_kind(v) for v in value}
        if None in kinds:
            bad = next(v for v in value if _scalar_kind(v) is None)
            raise ConfigError(f'{name}: array elements must be bool, integer, double or string, '
                              f'got {type(bad).__name__} {bad!r}')
        if len(kinds) > 1:
            hint = ' (write every number with a dot, e.g. 1.0)' if kinds == {'integer', 'double'} else ''
            raise ConfigError(f'{name}: ROS 2 arrays must be homogeneous, got a mix of '
                              f'{" and ".join(sorted(kinds))} in {list(value)!r}{hint}')
        return list(value)
    raise ConfigError(f'{name}: value must be a bool, integer, double, string or an array of them, '
                      f'got {type(value).__name__}')


def _scalar_kind(v) -> str | None:
    if isinstance(v, bool):
        return 'bool'
    if isinstance(v, int):
        return 'integer'
    if isinstance(v, float):
        return 'double'
    if isinstance(v, str):
        return 'string'
    return None


def parse_params(doc: Any, source: str = '<params>') -> dict[str, dict[str, Any]]:
    """Split a loaded ROS 2 parameters document into ``{node_path: {flat_name: value}}``.

    Node sections may be nested namespaces (``/ns: {controller: {ros__parameters: ...}}`` is
    node ``/ns/controller``); wildcards (``/**``) are kept as written.
    """
    if not isinstance(doc, Mapping) or not doc:
        raise ConfigError(f'{source}: expected a ROS 2 parameters file (a mapping '
                          '"node_name: {ros__parameters: {...}}"), got '
                          f'{"an empty file" if not doc else type(doc).__name__}')
    nodes: dict[str, dict[str, Any]] = {}

    def walk(tree: Mapping, path: list[str]):
        for key, value in tree.items():
            if key == 'ros__parameters':
                if not path:
                    raise ConfigError(f'{source}: ros__parameters must be inside a node section')
                node = '/'.join(path)
                if value is None:
                    value = {}
                if not isinstance(value, Mapping):
                    raise ConfigError(f'{source}: {node}.ros__parameters must be a mapping of parameters, '
                                      f'got {type(value).__name__}')
                flat = flatten(value, where=f'{node}.')
                flat = {k: _check_ros_value(f'{node}.{k}', v) for k, v in flat.items()}
                if node in nodes:
                    raise ConfigError(f'{source}: node section {node!r} given twice')
                nodes[node] = flat
            elif isinstance(value, Mapping):
                walk(value, path + [str(key).strip('/')] if str(key).strip('/') else path + ['/'])
            else:
                raise ConfigError(f'{source}: {"/".join(path + [str(key)])}: expected a node section '
                                  '(a mapping containing ros__parameters), got a '
                                  f'{type(value).__name__}; did you forget "ros__parameters:"?')
    walk(doc, [])
    if not nodes:
        raise ConfigError(f'{source}: no "ros__parameters" section found')
    return nodes


def load_params_file(path: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """Read a ROS 2 parameters YAML file into ``{node_path: {flat_name: value}}``.

    Raises
    ------
    ConfigError
        File missing/unreadable, YAML syntax error, or a structure/value ROS 2 cannot load.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding='utf-8')
    except FileNotFoundError as exc:
        raise ConfigError(f'{p}: parameters file not found') from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f'{p}: cannot read parameters file ({exc})') from exc
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        at = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
        problem = getattr(exc, 'problem', None) or str(exc)
        raise ConfigError(f'{p}: invalid YAML{at}: {problem}') from exc
    return parse_params(doc, str(p))


def _match(pattern: str, node: str) -> bool:
    """ROS 2 node-name matching with ``*`` (one token) and ``**`` (any tokens)."""
    pat = [t for t in pattern.strip('/').split('/') if t]
    name = [t for t in node.strip('/').split('/') if t]

    def rec(i, j):
        if i == len(pat):
            return j == len(name)
        if pat[i] == '**':
            return any(rec(i + 1, k) for k in range(j, len(name) + 1))
        return j < len(name) and (pat[i] == '*' or pat[i] == name[j]) and rec(i + 1, j + 1)
    return rec(0, 0)


def node_params(nodes: Mapping[str, Mapping[str, Any]], node: str) -> dict[str, Any]:
    """Parameters that apply to ``node``: wildcard sections first, the named section overrides."""
    wild = [k for k in nodes if '*' in k and _match(k, node)]
    exact = [k for k in nodes if '*' not in k and _match(k, node)]
    out: dict[str, Any] = {}
    for k in wild + exact:
        out.update(nodes[k])
    return out


# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------
def _coerce_scalar(full: str, spec: ParamSpec, v: Any, strict: bool) -> Any:
    t = spec.scalar_type
    if t == 'double':
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            hint = ''
            if isinstance(v, str) and _FLOATLIKE.match(v.strip()):
                hint = ' (YAML read it as a string: write it with a dot and a signed exponent, e.g. 1.0e-4)'
            raise ConfigError(f'{full}: expected a double, got {_kind(v)} {v!r}{hint}')
        if isinstance(v, int) and strict:
            raise ConfigError(f'{full}: ROS 2 reads {v!r} as an integer but a double is declared; '
                              f'write {float(v)!r}')
        v = float(v)
        if not math.isfinite(v):
            raise ConfigError(f'{full}: must be finite, got {v!r}')
        return v
    if t == 'integer':
        if isinstance(v, bool) or not isinstance(v, int):
            raise ConfigError(f'{full}: expected an integer, got {_kind(v)} {v!r}')
        return int(v)
    if t == 'bool':
        if not isinstance(v, bool):
            raise ConfigError(f'{full}: expected a bool (true/false), got {_kind(v)} {v!r}')
        return v
    if not isinstance(v, str):
        raise ConfigError(f'{full}: expected a string, got {_kind(v)} {v!r}')
    return v


def _kind(v) -> str:
    k = _scalar_kind(v)
    return k if k else ('array' if isinstance(v, list) else type(v).__name__)


def _check_range(full: str, spec: ParamSpec, v: Any):
    if spec.choices is not None and v not in spec.choices:
        close = difflib.get_close_matches(str(v), spec.choices, n=1)
        hint = f' (did you mean {close[0]!r}?)' if close else ''
        raise ConfigError(f'{full}: must be {spec.range_text()}, got {v!r}{hint}')
    if spec.scalar_type in ('double', 'integer'):
        lo_bad = spec.min is not None and (v <= spec.min if spec.min_open else v < spec.min)
        hi_bad = spec.max is not None and (v >= spec.max if spec.max_open else v > spec.max)
        if lo_bad or hi_bad:
            raise ConfigError(f'{full}: must be in {spec.range_text()}, got {v!r}')


def validate_params(node: str, flat: Mapping[str, Any], schema: Iterable[ParamSpec] | None = None,
                    strict: bool = False, allow_unknown: bool = False) -> dict[str, Any]:
    """Check every parameter of ``node`` against its schema; return the complete set with defaults.

    Parameters
    ----------
    node : str
        Node name used in messages (``controller.R: ...``).
    flat : mapping
        Flattened parameters as given (missing ones get their default).
    schema : iterable of ParamSpec, optional
        Defaults to ``SCHEMAS[node]``.
    strict : bool
        Also reject integers given for doubles (what a statically typed ROS node would reject).
    allow_unknown : bool
        Keep names the schema does not know (otherwise: error with a "did you mean").

    Returns
    -------
    dict
        ``{name: value}`` for every schema entry, doubles as float, per-joint arrays expanded to
        one entry per joint.

    Raises
    ------
    ConfigError
        The first problem found, naming ``node.name``, the allowed range and the value given.
    """
    specs = {s.name: s for s in (SCHEMAS[node] if schema is None else schema)}
    out: dict[str, Any] = {}
    for name, value in flat.items():
        if name in specs or name in ROS_BUILTIN or name.startswith(ROS_BUILTIN_PREFIXES):
            continue
        if allow_unknown:
            out[name] = value
            continue
        close = difflib.get_close_matches(name, list(specs), n=1, cutoff=0.6)
        if close:
            raise ConfigError(f'{node}.{name}: unknown parameter; did you mean {node}.{close[0]}?')
        group = name.split('.')[0]
        known = sorted(n for n in specs if n.split('.')[0] == group) or sorted(
            {n.split('.')[0] + ('.*' if '.' in n else '') for n in specs})
        raise ConfigError(f'{node}.{name}: unknown parameter (known: {", ".join(known)})')
    n_joints = None
    order = sorted(specs.values(), key=lambda s: s.name != 'joints')   # joints first
    for spec in order:
        full = f'{node}.{spec.name}'
        if spec.name in flat:
            value = flat[spec.name]
        elif spec.required:
            raise ConfigError(f'{full}: required parameter missing ({spec.description})')
        elif spec.default is None:
            continue                       # optional and unset: the builder's default applies
        else:
            value = spec.default
        value = _check_ros_value(full, value)
        if spec.is_array:
            if not isinstance(value, list):
                if spec.per_joint and _scalar_kind(value) is not None and not strict:
                    value = [value]          # one value for every joint
                elif spec.per_joint and strict:
                    raise ConfigError(f'{full}: ROS 2 declares an array here; write [{value!r}] '
                                      '(one entry for all joints)')
                else:
                    raise ConfigError(f'{full}: expected an array of {spec.scalar_type}, '
                                      f'got {_kind(value)} {value!r}')
            value = [_coerce_scalar(f'{full}[{i}]', spec, v, strict) for i, v in enumerate(value)]
            for i, v in enumerate(value):
                _check_range(f'{full}[{i}]', spec, v)
            if spec.length and len(value) not in spec.length:
                raise ConfigError(f'{full}: must have {" or ".join(map(str, spec.length))} elements, '
                                  f'got {len(value)}: {value!r}')
            if spec.per_joint and n_joints is not None:
                if len(value) == 1:
                    value = value * n_joints
                elif len(value) != n_joints:
                    raise ConfigError(f'{full}: must have one entry per joint ({n_joints}: '
                                      f'{", ".join(out["joints"])}) or a single entry for all, '
                                      f'got {len(value)}: {value!r}')
        else:
            if isinstance(value, list):
                raise ConfigError(f'{full}: expected a single {spec.type}, got an array {value!r}')
            value = _coerce_scalar(full, spec, value, strict)
            _check_range(full, spec, value)
        if spec.name == 'joints':
            if len(set(value)) != len(value):
                dup = next(j for j in value if value.count(j) > 1)
                raise ConfigError(f'{full}: joint names must be unique, {dup!r} given twice')
            bad = [j for j in value if not re.fullmatch(r'[A-Za-z][A-Za-z0-9_]*', j)]
            if bad:
                raise ConfigError(f'{full}: joint names must be ROS names ([A-Za-z][A-Za-z0-9_]*), '
                                  f'got {bad[0]!r}')
            n_joints = len(value)
        out[spec.name] = value
    return out


# --------------------------------------------------------------------------------------------
# Overrides and fingerprints
# --------------------------------------------------------------------------------------------
def parse_override(text: str) -> tuple[str, str, Any]:
    """Parse a command-line override ``node.name=value`` (value in YAML syntax).

    ``controller.stiffness.value=[0.17]`` -> ``('controller', 'stiffness.value', [0.17])``.
    """
    if '=' not in text:
        raise ConfigError(f'--set {text!r}: expected NODE.NAME=VALUE, e.g. controller.R=3.0')
    key, _, raw = text.partition('=')
    key = key.strip()
    node, _, name = key.partition('.')
    if node not in SCHEMAS or not name:
        raise ConfigError(f'--set {text!r}: the name must start with one of '
                          f'{", ".join(n + "." for n in SCHEMAS)}, got {key!r}')
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError as exc:
        raise ConfigError(f'--set {key}: cannot parse value {raw!r} as YAML') from exc
    return node, name, _check_ros_value(key, value)


def fingerprint(params: Mapping[str, Mapping[str, Any]]) -> str:
    """sha256 (hex, 16 chars) of the canonical JSON of validated node parameters."""
    blob = json.dumps(params, sort_keys=True, separators=(',', ':'), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


# --------------------------------------------------------------------------------------------
# Typed configs
# --------------------------------------------------------------------------------------------
def _resolve(path: str, base_dir: Path | None) -> str:
    p = Path(os.path.expanduser(path))
    if not p.is_absolute() and base_dir is not None:
        p = base_dir / p
    return str(p)


def _sub(values: Mapping[str, Any], prefix: str) -> dict[str, Any]:
    """``{'trajectory.type': x, ...}`` -> ``{'type': x, ...}`` for one prefix."""
    n = len(prefix) + 1
    return {k[n:]: v for k, v in values.items() if k.startswith(prefix + '.')}


def _q_matrix(values: list[float]) -> np.ndarray:
    q = np.diag(values) if len(values) == 2 else np.asarray(values, dtype=float).reshape(2, 2)
    if not np.allclose(q, q.T, rtol=0.0, atol=1e-12):
        raise ConfigError(f'{CONTROLLER_NODE}.Q: must be symmetric positive definite, got the '
                          f'non-symmetric matrix {q.tolist()!r}')
    eig = np.linalg.eigvalsh(q)
    if eig.min() <= 0.0:
        raise ConfigError(f'{CONTROLLER_NODE}.Q: must be symmetric positive definite (all eigenvalues > 0), '
                          f'got {values!r} with eigenvalues {[float(f"{e:.6g}") for e in eig]!r}')
    return q


_SPRING_NAMES = {'spring.a': 'model.qbmove.a', 'spring.k': 'model.qbmove.k', 'spring.m': 'model.qbmove.m',
                 'spring.stiffness': 'model.linear.stiffness', 'spring.max_deflection': 'model.max_deflection'}


def _rethrow(node: str, section: str, exc: ConfigError) -> ConfigError:
    """Re-issue a builder's ConfigError (same class) with the full parameter name ``node.section.*``."""
    msg = str(exc)
    for short, long in _SPRING_NAMES.items():
        if msg.startswith(short + ':'):
            msg = long + msg[len(short):]
            break
    if msg.startswith((section + '.', section + ':')):
        msg = f'{node}.{msg}'
    elif section in ('trajectory', 'stiffness') and not msg.startswith(node + '.'):
        msg = f'{node}.{section}.path: {msg}'
    elif not msg.startswith(node + '.'):
        msg = f'{node}.{section}: {msg}'
    new = type(exc)(msg)
    new.__cause__ = exc
    return new


def _build_trajectory(v: Mapping[str, Any], J: int, base: Path | None):
    """``trajectory.*`` -> Trajectory via :func:`soft_ilc_ros.ilc.trajectory.make_trajectory`."""
    from soft_ilc_ros.ilc.trajectory import make_trajectory
    node, kind = CONTROLLER_NODE, v['trajectory.type']
    duration = v['trajectory.duration'] or None
    if kind == 'csv':
        if not v['trajectory.path']:
            raise ConfigError(f'{node}.trajectory.path: required when trajectory.type is csv '
                              '(a CSV file with columns t, q_1..q_J)')
        if duration is not None:
            raise ConfigError(f'{node}.trajectory.duration: must be 0.0 for trajectory.type csv '
                              f'(the file defines the duration), got {duration!r}')
        spec = {'path': _resolve(v['trajectory.path'], base), 'smoothing': v['trajectory.smoothing'] or None,
                'n_joints': J}
    elif kind == 'min_jerk':
        if duration is None:
            raise ConfigError(f'{node}.trajectory.duration: required (> 0 s) for trajectory.type min_jerk, got 0.0')
        spec = {'start': v['trajectory.start'], 'goal': v['trajectory.goal'], 'duration': duration,
                'hold_before': v['trajectory.hold_before'], 'hold_after': v['trajectory.hold_after'],
                'n_joints': J}
    else:
        spec = {'n_joints': J, 'duration': duration}
    try:
        return make_trajectory(kind, **spec)
    except ConfigError as exc:
        raise _rethrow(node, 'trajectory', exc) from exc


def _build_stiffness(v: Mapping[str, Any], J: int, base: Path | None):
    """``stiffness.*`` -> StiffnessProfile via :func:`soft_ilc_ros.ilc.trajectory.make_stiffness`."""
    from soft_ilc_ros.ilc.trajectory import make_stiffness
    node, kind = CONTROLLER_NODE, v['stiffness.type']
    if kind == 'constant':
        spec = {'value': v['stiffness.value']}
    elif kind == 'piecewise_linear':
        times, values = v['stiffness.times'], v['stiffness.values']
        if len(values) != len(times) * J:
            raise ConfigError(f'{node}.stiffness.values: must hold len(stiffness.times) x joints = '
                              f'{len(times)} x {J} = {len(times) * J} numbers (row-major), got {len(values)}')
        spec = {'times': times, 'values': np.asarray(values, dtype=float).reshape(len(times), J)}
    elif kind == 'csv':
        if not v['stiffness.path']:
            raise ConfigError(f'{node}.stiffness.path: required when stiffness.type is csv '
                              '(a CSV file with columns t, d_1..d_J)')
        spec = {'path': _resolve(v['stiffness.path'], base)}
    else:
        prof = v['stiffness.profiles']
        spec = {'profiles': None if prof == ['auto'] else prof}
    try:
        return make_stiffness(kind, J, **spec)
    except ConfigError as exc:
        raise _rethrow(node, 'stiffness', exc) from exc


@dataclass
class ControllerConfig:
    """Everything the ILC controller needs, validated (built from the ``controller`` section).

    ``R`` is ``None`` when a stiffness budget ``delta`` is given (R is then chosen by
    :func:`soft_ilc_ros.ilc.gains.synthesize`), ``delta`` is ``None`` when ``R`` is used; ``R`` is a
    list (one ``R_i`` per joint) when ``R_joints`` is set.
    """

    joints: list
    models: list
    Q: np.ndarray
    R: float | list | None
    delta: float | None
    trajectory: Any
    stiffness: Any
    velocity_filter_cutoff: float
    robust: Any
    epsilon: float = 0.9
    alpha: float = 1.0
    control_rate: float = 200.0
    homing_time: float = 2.0
    settle_time: float = 1.0
    auto_update: bool = True
    max_iterations: int = 100
    error_threshold: float = 0.0
    abort_error: float = 0.5
    state_timeout: float = 0.2
    storage_dir: str = '~/.ros/soft_ilc'
    record: bool = True
    baseline: str = 'ilc'
    pii_kp: float = 2.0
    pii_ki: float = 2.0
    pii_kii: float = 0.3
    params: dict = field(default_factory=dict)      # the validated flat parameters

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def pii_gains(self) -> tuple[float, float, float]:
        """``(kp, ki, kii)`` of the PII law (28)."""
        return self.pii_kp, self.pii_ki, self.pii_kii

    def reference(self):
        """The desired motion sampled on the trial grid (``control_rate``)."""
        return self.trajectory.sample(self.control_rate)

    def stiffness_samples(self, reference=None) -> np.ndarray:
        """``d(t)`` on the trial grid, shape (N, J), checked against the spring model's range."""
        ref = self.reference() if reference is None else reference
        d = np.asarray(self.stiffness.evaluate(ref.t), dtype=float)
        if d.ndim == 1:
            d = d[:, None]
        if d.shape != (len(ref.t), self.n_joints):
            raise ConfigError(f'{CONTROLLER_NODE}.stiffness: profile gives shape {d.shape}, expected '
                              f'({len(ref.t)}, {self.n_joints}) (samples x joints)')
        if not np.all(np.isfinite(d)):
            raise ConfigError(f'{CONTROLLER_NODE}.stiffness: profile contains NaN/inf')
        return d

    @classmethod
    def from_params(cls, flat: Mapping[str, Any], base_dir: str | os.PathLike | None = None,
                    strict: bool = False) -> 'ControllerConfig':
        """Validate the flat ``controller`` parameters and build the typed config.

        Parameters
        ----------
        flat : mapping
            Flattened parameters of the controller node (no node prefix).
        base_dir : path, optional
            Folder relative file names (trajectory.file, stiffness.file) are resolved against.
        strict : bool
            Reject integers written where doubles are declared (see :func:`validate_params`).
        """
        from soft_ilc_ros.ilc.gains import JointModel
        from soft_ilc_ros.ilc.learner import RobustOptions
        from soft_ilc_ros.model.spring import make_spring

        node = CONTROLLER_NODE
        v = validate_params(node, flat, strict=strict)
        base = Path(base_dir) if base_dir is not None else None
        joints = list(v['joints'])
        J = len(joints)

        models = []
        for i in range(J):
            if v['model.spring'] == 'qbmove':
                sp = {'a': v['model.qbmove.a'], 'k': v['model.qbmove.k'], 'm': v['model.qbmove.m']}
            else:
                sp = {'stiffness': v['model.linear.stiffness'][i]}
            if v['model.max_deflection'] > 0.0:
                sp['max_deflection'] = v['model.max_deflection']
            try:
                spring = make_spring(v['model.spring'], **sp)
            except ConfigError as exc:
                raise _rethrow(node, 'model', exc) from exc
            models.append(JointModel(inertia=v['model.inertia'][i], damping=v['model.damping'][i],
                                     load_torque=v['model.load_torque'][i], spring=spring))

        Q = _q_matrix(v['Q'])
        delta = v['delta'] if v['delta'] > 0.0 else None
        R = None if delta is not None else v['R']
        if 'R_joints' in v:
            if delta is not None:
                raise ConfigError(f"{node}.R_joints: per-joint weights and a stiffness budget delta = {delta:g} "
                                  'exclude each other (delta chooses one common R); set delta: 0.0 or remove '
                                  'R_joints')
            R = [float(x) for x in v['R_joints']]

        trajectory = _build_trajectory(v, J, base)
        stiffness = _build_stiffness(v, J, base)

        nyquist = v['control_rate'] / 2.0
        for name in ('velocity_filter_cutoff', 'robust.q_filter_cutoff', 'robust.offline_velocity_cutoff'):
            if v[name] >= nyquist:
                raise ConfigError(f'{node}.{name}: must be below the Nyquist frequency control_rate/2 = '
                                  f'{nyquist:g} Hz, got {v[name]!r}')
        if v['robust.min_gain'] > v['robust.gain']:
            raise ConfigError(f"{node}.robust.min_gain: must be <= robust.gain = {v['robust.gain']!r}, "
                              f"got {v['robust.min_gain']!r}")
        try:
            robust = RobustOptions(
                q_filter_cutoff_hz=v['robust.q_filter_cutoff'] or None, keep_best=v['robust.keep_best'],
                rollback_tolerance=v['robust.rollback_tolerance'], gain=v['robust.gain'],
                gain_shrink=v['robust.gain_shrink'], min_gain=v['robust.min_gain'],
                dead_zone=v['robust.dead_zone'], leak=v['robust.leak'],
                offline_velocity=v['robust.offline_velocity'],
                offline_velocity_cutoff_hz=v['robust.offline_velocity_cutoff'] or None,
                filtered_reference_velocity=v['robust.filtered_reference_velocity'])
        except ConfigError as exc:
            raise _rethrow(node, 'robust', exc) from exc

        return cls(joints=joints, models=models, Q=Q, R=R, delta=delta, trajectory=trajectory,
                   stiffness=stiffness, velocity_filter_cutoff=v['velocity_filter_cutoff'], robust=robust,
                   epsilon=v['epsilon'], alpha=v['alpha'], control_rate=v['control_rate'],
                   homing_time=v['homing_time'], settle_time=v['settle_time'], auto_update=v['auto_update'],
                   max_iterations=v['max_iterations'], error_threshold=v['error_threshold'],
                   abort_error=v['abort_error'], state_timeout=v['state_timeout'],
                   storage_dir=v['storage_dir'], record=v['record'], baseline=v['baseline'],
                   pii_kp=v['pii.kp'], pii_ki=v['pii.ki'], pii_kii=v['pii.kii'], params=v)


@dataclass
class SimDriverConfig:
    """The simulated robot driver (section ``sim_driver``): node settings plus the RobotConfig."""

    joints: list
    robot: Any
    rate: float = 200.0
    command_timeout: float = 0.5
    initial_position: list = field(default_factory=list)
    velocity_source: str = 'estimate'
    velocity_smoothing: float = 0.2
    loop_mode: str = 'thread'
    timing_report_period: float = 1.0
    params: dict = field(default_factory=dict)

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @classmethod
    def from_params(cls, flat: Mapping[str, Any], strict: bool = False) -> 'SimDriverConfig':
        """Validate the flat ``sim_driver`` parameters and build the typed config (incl. RobotConfig)."""
        from soft_ilc_ros.sim.robot import robot_config_from_dict, robot_preset

        node = SIM_DRIVER_NODE
        v = validate_params(node, flat, strict=strict)
        robot_flat = _sub(v, 'robot')
        J = len(v['joints'])
        if robot_flat.get('seed', 0) < 0:
            robot_flat['seed'] = None
        preset = robot_flat.get('preset', 'custom')
        if preset != 'custom':
            n_preset = robot_preset(preset).n_joints
            if n_preset != J:
                raise ConfigError(f'{node}.robot.preset: preset {preset!r} has {n_preset} joint(s) but '
                                  f'{node}.joints lists {J}: {v["joints"]}')
        robot_flat['n_joints'] = J
        try:
            robot = robot_config_from_dict(robot_flat, prefix='robot.')
        except ConfigError as exc:
            raise _rethrow(node, 'robot', exc) from exc
        return cls(joints=list(v['joints']), robot=robot, rate=v['rate'], command_timeout=v['command_timeout'],
                   initial_position=list(v['initial_position']), velocity_source=v['velocity_source'],
                   velocity_smoothing=v['velocity_smoothing'], loop_mode=v['loop_mode'],
                   timing_report_period=v['timing_report_period'], params=v)


@dataclass
class Experiment:
    """A loaded experiment file: both typed configs plus provenance."""

    controller: ControllerConfig
    sim: SimDriverConfig
    path: str
    fingerprint: str

    def __iter__(self):            # ``ctrl, sim = load_experiment(path)``
        return iter((self.controller, self.sim))


def load_experiment(path: str | os.PathLike, overrides: Iterable[str | tuple] = (),
                    strict: bool = False) -> Experiment:
    """Load a ROS 2 parameters file holding a ``controller`` and a ``sim_driver`` section.

    Parameters
    ----------
    path : path
        The YAML file.
    overrides : iterable
        ``"node.name=value"`` strings (see :func:`parse_override`) or ``(node, name, value)``
        tuples applied on top of the file (e.g. from ``soft-ilc --R`` / ``--set``).
    strict : bool
        Reject integers where doubles are declared.

    Returns
    -------
    Experiment
        Unpacks as ``ctrl, sim = load_experiment(path)``; also carries ``path`` and
        ``fingerprint`` (of the validated parameters of both nodes).
    """
    nodes = load_params_file(path)
    sections = {}
    for name in (CONTROLLER_NODE, SIM_DRIVER_NODE):
        flat = node_params(nodes, name)
        if not flat:
            raise ConfigError(f'{path}: no parameters for node {name!r}; an experiment file needs a '
                              f'"{name}: ros__parameters:" section (or a "/**" section)')
        sections[name] = flat
    for ov in overrides:
        node, name, value = parse_override(ov) if isinstance(ov, str) else ov
        if isinstance(value, (list, tuple)) and not len(value):
            sections[node].pop(name, None)      # NAME=[]: unset (back to the default; --R clears R_joints)
            continue
        sections[node][name] = _check_ros_value(f'{node}.{name}', value)
    # the controller and the robot must agree on the joints
    base = Path(path).resolve().parent
    ctrl = ControllerConfig.from_params(sections[CONTROLLER_NODE], base_dir=base, strict=strict)
    sim = SimDriverConfig.from_params(sections[SIM_DRIVER_NODE], strict=strict)
    missing = [j for j in ctrl.joints if j not in sim.joints]
    if missing:
        raise ConfigError(f'{CONTROLLER_NODE}.joints: every controlled joint must exist on the robot '
                          f'({SIM_DRIVER_NODE}.joints = {sim.joints}), got unknown {missing}')
    d_peak = float(np.max(ctrl.stiffness_samples()))
    if d_peak > sim.robot.d_max:
        raise ConfigError(f'{CONTROLLER_NODE}.stiffness: the stiffness input reaches d = {d_peak:.4g} rad, beyond '
                          f'the actuator range [0, {SIM_DRIVER_NODE}.robot.d_max = {sim.robot.d_max:.4g}] rad')
    fp = fingerprint({CONTROLLER_NODE: ctrl.params, SIM_DRIVER_NODE: sim.params})
    return Experiment(controller=ctrl, sim=sim, path=str(Path(path).resolve()), fingerprint=fp)
