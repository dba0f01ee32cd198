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
Parameter schemas of the nodes and their validation (pure Python, no ROS, no numerics).

A schema is a tuple of :class:`ParamSpec`: name, ROS type, default, description, allowed range
or choices, read-only flag.  It is the single source of these facts: the ROS nodes declare their
parameters from it (``soft_ilc_ros.nodes.ros_common.declare_parameters`` builds the
``ParameterDescriptor`` from :func:`descriptor_fields`), the off-line tools validate the same
values with :func:`validate_params`, and :func:`check_value` checks one value the same way for
both.  :data:`CONTROLLER_SCHEMA`, :data:`ROBOT_SCHEMA` (the simulated robot, validated by
:class:`soft_ilc_ros.sim.config.RobotConfig` with :func:`check_element`) and
:data:`SIM_DRIVER_SCHEMA` (which contains the robot's as ``robot.*``) are defined here; the
qbmove driver's schema lives with the settings it validates
(:data:`soft_ilc_ros.driver.qbmove_hw.QBMOVE_DRIVER_SCHEMA`).

Only ROS-representable values are accepted: bool, integer, double, string and non-empty
homogeneous arrays of them.  An integer is accepted where a double is declared unless
``strict=True`` (what a statically typed ROS node does).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import difflib
import math
import numbers
import re
from typing import Any, Iterable, Mapping

from soft_ilc_ros.errors import ConfigError

__all__ = [
    'ParamSpec', 'CONTROLLER_SCHEMA', 'ROBOT_SCHEMA', 'SIM_DRIVER_SCHEMA', 'SCHEMAS',
    'CONTROLLER_NODE', 'SIM_DRIVER_NODE', 'ROS_TYPE_IDS', 'descriptor_fields', 'check_ros_value',
    'check_element', 'check_value', 'check_unknown', 'validate_params',
    'REALTIME_PRIORITY_MAX', 'realtime_priority_spec', 'driver_executor_spec',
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
#: Bounds of ``integer_range`` (int64) when a side is unbounded.
_INT64_MAX = 2 ** 63 - 1
_FLOATLIKE = re.compile(r'^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$')
_ROS_NAME = re.compile(r'[A-Za-z][A-Za-z0-9_]*')


@dataclass(frozen=True)
class ParamSpec:
    """
    One declared parameter.

    Attributes
    ----------
    name : str
        Dotted ROS parameter name (without the node name).
    type : str
        One of ``bool, integer, double, string`` or ``<scalar>_array``.
    default : Any
        Default value (``None``: required, or unset when ``optional``).
    description : str
        One line for ``ros2 param describe`` and for error messages.
    min, max : float or None
        Allowed range for numbers (for arrays: for each element); ``None``: unbounded.
    min_open, max_open : bool
        The bound itself is excluded (``> min`` instead of ``>= min``).
    step : float or None
        Allowed values are ``min + n step`` (and ``max``); ``None``: any value in the range.
    read_only : bool
        Cannot be changed while the node runs.
    choices : tuple or None
        Allowed values (strings or integers).
    per_joint : bool
        Array with one entry per joint (1 entry is broadcast to every joint).
    length : tuple of int or None
        Allowed array lengths (not per joint).
    optional : bool
        With ``default=None``: may stay unset (declared by type only); an unset parameter is left
        out of the validated set so that the consumer's own default applies.

    """

    name: str
    type: str  # noqa: A003 (the ROS word)
    default: Any
    description: str
    min: float | None = None  # noqa: A003
    max: float | None = None  # noqa: A003
    min_open: bool = False
    max_open: bool = False
    step: float | None = None
    read_only: bool = False
    choices: tuple | None = None
    per_joint: bool = False
    length: tuple | None = None
    optional: bool = False

    @property
    def required(self) -> bool:
        """No default and not optional: the parameter must be given."""
        return self.default is None and not self.optional

    @property
    def is_array(self) -> bool:
        """Whether the value is an array (``*_array`` type)."""
        return self.type.endswith('_array')

    @property
    def scalar_type(self) -> str:
        """Type of the value or of each array element."""
        return self.type[:-6] if self.is_array else self.type

    def range_text(self) -> str:
        """Human text of the allowed values, e.g. ``(0.0, 1.0]`` or ``one of qbmove|linear``."""
        if self.choices:
            return 'one of ' + '|'.join(str(c) for c in self.choices)
        if self.min is None and self.max is None:
            return ''
        lo = '-inf' if self.min is None else _fmt(self.min)
        hi = 'inf' if self.max is None else _fmt(self.max)
        text = ('(' if self.min_open or self.min is None else '[') + lo + ', ' + hi + \
            (')' if self.max_open or self.max is None else ']')
        if self.step:
            text += f' in steps of {_fmt(self.step)}'
        return text


def _fmt(x: float) -> str:
    return repr(float(x)) if isinstance(x, float) else str(x)


def _p(name, type_, default, description, **kw) -> ParamSpec:
    return ParamSpec(name, type_, default, description, **kw)


_PI2 = 2 * math.pi
#: Largest |r| of a qbmove motor (rad): the +-15000-tick position limit at resolution 1
#: (soft_ilc_ros.ilc.factory.ACTUATOR_RANGE).
_R_MAX = 15000 * 2 * math.pi / 32768
#: Suffix of the description of a parameter that may be set while the node runs.
_NEXT = ' (settable at run time: takes effect at the next trial)'

#: Highest SCHED_FIFO priority (Linux).
REALTIME_PRIORITY_MAX = 99


def driver_executor_spec() -> ParamSpec:
    """Return a driver's ``executor`` parameter: who serves its ``command`` subscription."""
    return ParamSpec('executor', 'string', 'single_threaded',
                     "Who serves the command subscription: 'single_threaded' = the node's "
                     "SingleThreadedExecutor, 'events' = an EventsExecutor thread on the "
                     'internal node <name>_loop (the fast path: a command reaches the driver '
                     'sooner; services, parameters and timers stay on the node)',
                     choices=('single_threaded', 'events'), read_only=True)


def realtime_priority_spec(default: int, thread: str) -> ParamSpec:
    """
    Return the ``realtime_priority`` parameter of a node whose ``thread`` keeps a period.

    One definition for the drivers and the controller (as ros2_control's ``thread_priority``):
    0 = normal scheduling, 1..99 = ``SCHED_FIFO`` priority of that thread only, with the
    process's memory locked; refused by the system (no CAP_SYS_NICE / rtprio limit): one
    warning, normal scheduling, and the reports say so
    (:func:`soft_ilc_ros.realtime.make_realtime`).
    """
    return ParamSpec('realtime_priority', 'integer', default,
                     f'SCHED_FIFO priority of the {thread} (1-99, memory locked too; '
                     '0 = normal scheduling); where not permitted: a warning and normal '
                     'scheduling', min=0, max=REALTIME_PRIORITY_MAX, read_only=True)


#: Parameters of the ILC controller node (section ``controller``).
CONTROLLER_SCHEMA: tuple[ParamSpec, ...] = (
    _p('joints', 'string_array', None,
       'Names of the devices (joints) this controller drives, e.g. [qbmove1, qbmove2]',
       read_only=True),
    # nominal joint model used by (11), (14)-(15)
    _p('model.inertia', 'double_array', [0.005],
       'I_i: inertia seen by each joint (kg m^2), (11)/(15)',
       min=0.0, max=100.0, min_open=True, per_joint=True, read_only=True),
    _p('model.damping', 'double_array', [0.02],
       'beta_i: viscous damping of each joint (N m s/rad), (11)/(15)',
       min=0.0, max=100.0, per_joint=True, read_only=True),
    _p('model.load_torque', 'double_array', [0.0],
       'Delta_i: torque holding each joint at the initial pose (N m), (11)',
       min=-100.0, max=100.0, per_joint=True, read_only=True),
    _p('model.spring', 'string', 'qbmove', 'Elastic transmission model tau_i, (25)',
       choices=('qbmove', 'linear'), read_only=True),
    _p('model.qbmove.a', 'double', 6.7328, 'qbmove spring constant a (1/rad), (25)',
       min=0.0, max=100.0, min_open=True, read_only=True),
    _p('model.qbmove.k', 'double', 0.0222, 'qbmove spring constant k (N m), (25)',
       min=0.0, max=10.0, min_open=True, read_only=True),
    _p('model.qbmove.m', 'double', 0.5, 'qbmove spring constant m (N m/rad), (25)',
       min=0.0, max=100.0, read_only=True),
    _p('model.linear.stiffness', 'double_array', [1.0],
       'Stiffness of a linear spring per joint (N m/rad)',
       min=0.0, max=1.0e4, min_open=True, per_joint=True, read_only=True),
    _p('model.max_deflection', 'double', 0.0,
       'Mechanical deflection range |q - r| of the spring (rad); 0 = the spring model default',
       min=0.0, max=3.2, read_only=True),
    # LQ design (17)-(24)
    _p('Q', 'double_array', [1.0, 0.01],
       'LQ state weight (17): diagonal [q_p, q_d] or the full 2x2 matrix row-major '
       '(symmetric positive definite)', length=(2, 4), read_only=True),
    _p('R', 'double', 1.0, 'LQ input weight (17) (used when delta = 0)',
       min=0.0, max=1.0e6, min_open=True, read_only=True),
    _p('R_joints', 'double_array', None,
       'Per-joint LQ input weights R_i (17), one per entry of joints; unset or [] = R for every '
       "joint (a larger R_i softens that joint's on-line feedback, e.g. light distal joints vs "
       'the loop delay)',
       min=0.0, max=1.0e6, min_open=True, per_joint=True, optional=True, read_only=True),
    _p('delta', 'double', 0.0,
       'Stiffness budget (9) in N m/rad: > 0 chooses R automatically so that '
       'max sigma|K_pon| <= delta; 0 = use R', min=0.0, max=1.0e3, read_only=True),
    _p('epsilon', 'double', 0.9, 'epsilon of the iterative gain (22)/(24)',
       min=0.0, max=1.0, max_open=True, read_only=True),
    _p('alpha', 'double', 1.0,
       'Forgetting factor of the learning law r_ff^{k+1} = alpha r^k + K_off e^k',
       min=0.0, max=1.0, min_open=True, read_only=True),
    _p('control_rate', 'double', 200.0, 'Control (sampling) rate of the trial grid (Hz)',
       min=1.0, max=5000.0, read_only=True),
    _p('synthesis', 'string', 'continuous',
       "Gain synthesis: 'continuous' = the paper's (18)-(19); 'sampled' = their discrete-time "
       'counterpart on the zero-order-hold model of the trial grid, designed for '
       'loop_delay_samples of command delay', choices=('continuous', 'sampled'), read_only=True),
    _p('loop_delay_samples', 'integer', 0,
       'Control periods between a measurement and the action of the command computed from it, '
       "designed for by synthesis 'sampled' (the ROS drivers: 1); 'continuous' needs 0",
       min=0, max=50, read_only=True),
    _p('servo_time_constant', 'double', 0.01,
       "First-order motor servo lag T (s) modelled by synthesis 'sampled' (the qbmove servo of "
       'the lab presets: 0.01); 0 = no lag (the delay-only sampled design); not used by '
       "'continuous'", min=0.0, max=1.0, read_only=True),
    # desired motion
    _p('trajectory.type', 'string', 'paper_exp1', 'Desired trajectory qhat(t)',
       choices=('paper_exp1', 'paper_exp2', 'paper_exp3', 'min_jerk', 'csv'), read_only=True),
    _p('trajectory.duration', 'double', 0.0,
       'Trial duration t_f (s); 0 = the default of the trajectory type',
       min=0.0, max=3600.0, read_only=True),
    _p('trajectory.start', 'double_array', [0.0], 'min_jerk: start position per joint (rad)',
       min=-_PI2, max=_PI2, per_joint=True, read_only=True),
    _p('trajectory.goal', 'double_array', [0.7854], 'min_jerk: goal position per joint (rad)',
       min=-_PI2, max=_PI2, per_joint=True, read_only=True),
    _p('trajectory.hold_before', 'double', 0.0, 'min_jerk: rest at start before moving (s)',
       min=0.0, max=600.0, read_only=True),
    _p('trajectory.hold_after', 'double', 0.0, 'min_jerk: rest at goal after moving (s)',
       min=0.0, max=600.0, read_only=True),
    _p('trajectory.path', 'string', '',
       'csv: file with columns t, q_1..q_J (relative to the YAML file)', read_only=True),
    _p('trajectory.smoothing', 'double', 0.0,
       'csv: smoothing of the spline through the samples (0 = the default of '
       'SampledTrajectory)', min=0.0, max=1.0e6, read_only=True),
    # stiffness input d(t)
    _p('stiffness.type', 'string', 'constant', 'Stiffness input profile d(t)',
       choices=('constant', 'piecewise_linear', 'csv', 'paper_exp2'), read_only=True),
    _p('stiffness.value', 'double_array', [0.0], 'constant: stiffness input d per joint (rad)',
       min=0.0, max=1.0, per_joint=True, read_only=True),
    _p('stiffness.times', 'double_array', [0.0], 'piecewise_linear: knot times (s), increasing',
       min=0.0, max=3600.0, read_only=True),
    _p('stiffness.values', 'double_array', [0.0],
       'piecewise_linear: d at the knots, row-major (len(times) x joints) (rad)',
       min=0.0, max=1.0, read_only=True),
    _p('stiffness.path', 'string', '',
       'csv: file with columns t, d_1..d_J (relative to the YAML file)', read_only=True),
    _p('stiffness.profiles', 'string_array', ['auto'],
       "paper_exp2: profile per joint among a|b|c (Fig. 6); [auto] = the paper's assignment",
       read_only=True),
    # measurement and robustness
    _p('velocity_filter_cutoff', 'double', 15.0, 'Cut-off of the causal velocity estimator (Hz)',
       min=0.0, max=2500.0, min_open=True, read_only=True),
    # robust.*: the options of soft_ilc_ros.ilc.learner.RobustOptions (same defaults; 0.0 for
    # an option that is None there, "off" or "use the other cut-off")
    _p('robust.mode', 'string', 'robust',
       "Learning law: 'robust' = (24) with the robust.* options below; 'paper' = the paper's "
       'plain law (24) only (no Q-filter, no keep-best, unit gain; the other robust.* are not '
       'used; it diverges on the sampled loop, see README)', choices=('robust', 'paper'),
       read_only=True),
    _p('robust.q_filter_cutoff', 'double', 2.0,
       'Zero-phase Q-filter of the learned increment (Hz); 0 = off', min=0.0, max=2500.0,
       read_only=True),
    _p('robust.keep_best', 'bool', True,
       'Roll back to the best trial (and shrink the learning gain) when E(k) exceeds '
       'rollback_tolerance x best', read_only=True),
    _p('robust.rollback_tolerance', 'double', 1.03, 'Ratio E(k)/E_best that triggers a roll-back',
       min=1.0, max=100.0, min_open=True, read_only=True),
    _p('robust.gain', 'double', 1.0, 'Initial learning-gain scale gamma',
       min=0.0, max=1.0, min_open=True, read_only=True),
    _p('robust.gain_shrink', 'double', 0.5, 'Factor applied to gamma at each roll-back',
       min=0.0, max=1.0, min_open=True, read_only=True),
    _p('robust.min_gain', 'double', 0.05, 'Lower bound of gamma (<= robust.gain)',
       min=0.0, max=1.0, min_open=True, read_only=True),
    _p('robust.dead_zone', 'double', 0.0,
       'Position-error dead-zone of the update (rad); 0 = off', min=0.0, max=1.0,
       read_only=True),
    _p('robust.leak', 'double', 0.0, 'Forgetting of the update towards r0',
       min=0.0, max=1.0, max_open=True, read_only=True),
    _p('robust.offline_velocity', 'string', 'zero_phase',
       "Velocity error of the off-line update: 'zero_phase' (derivative of the zero-phase "
       "filtered q) or 'online' (the causal on-line estimate)", choices=('zero_phase', 'online'),
       read_only=True),
    _p('robust.offline_velocity_cutoff', 'double', 0.0,
       "Low-pass cut-off before differentiating for 'zero_phase' (Hz); "
       '0 = velocity_filter_cutoff', min=0.0, max=2500.0, read_only=True),
    _p('robust.filtered_reference_velocity', 'bool', True,
       'Compare the estimated velocity with the reference velocity passed through the same '
       'causal filter', read_only=True),
    # trial logistics (ROS controller node)
    _p('homing_time', 'double', 2.0, 'Time to move to qhat(0) before a trial (s)' + _NEXT,
       min=0.0, max=600.0),
    _p('homing_waypoints', 'double_array', None,
       'Joint-space motor positions r (rad) homing passes through before r_ff(0), one value per '
       'joint per waypoint ([r1_j1, r1_j2, ..., r2_j1, ...]), each segment rest to rest, '
       'homing_time shared by joint-space length; unset or empty = the straight line',
       min=-_R_MAX, max=_R_MAX, optional=True, read_only=True),
    _p('settle_time', 'double', 1.0, 'Rest at qhat(0) before a trial (s)' + _NEXT,
       min=0.0, max=600.0),
    _p('auto_update', 'bool', True,
       'learn/run_trial: update the feedforward automatically after each trial' + _NEXT),
    _p('max_iterations', 'integer', 100, 'learn: stop after this many trials' + _NEXT,
       min=1, max=1000000),
    _p('error_threshold', 'double', 0.0,
       'learn: stop when E(k) (26) falls below this (rad); 0 = never' + _NEXT,
       min=0.0, max=10.0),
    _p('abort_error', 'double', 0.5,
       'Abort a trial (homing, settle or trial) when |qhat - q| exceeds this (rad)' + _NEXT,
       min=0.0, max=10.0, min_open=True),
    _p('abort_mode', 'string', 'strict',
       "Error abort of the trial phase: 'strict' = abort_error everywhere; 'contact_tolerant' "
       '= a trial whose joints an obstacle blocks is learned from, not aborted: it aborts only '
       'above contact_abort_error (homing and settle keep abort_error)',
       choices=('strict', 'contact_tolerant'), read_only=True),
    _p('contact_abort_error', 'double', 1.5,
       'abort_mode contact_tolerant: abort the trial phase when |qhat - q| exceeds this (rad)',
       min=0.0, max=10.0, min_open=True, read_only=True),
    _p('state_timeout', 'double', 0.2,
       'Abort a trial when no usable joint state arrives for this long (s)' + _NEXT,
       min=0.0, max=60.0, min_open=True),
    _p('storage_dir', 'string', '~/.ros/soft_ilc',
       'Where the learned state is persisted: an absolute path or one starting with ~ (a '
       'relative path is refused); the node stores under <storage_dir>/<namespace>/<node name>',
       read_only=True),
    _p('record', 'bool', True, 'Record every trial to a rosbag2 (MCAP)' + _NEXT),
    # synchronized trials of several controllers of one robot (soft_ilc_ros.ilc.sync)
    _p('sync_group', 'string', '',
       'Name of the group of controllers of one robot that start each trial at one common '
       'time (letters, digits, _); empty = no synchronization', read_only=True),
    _p('sync_members', 'string_array', None,
       'sync_group: fully qualified node names of every member, this node included, e.g. '
       '[/controller, /controller_j2]', optional=True, read_only=True),
    _p('sync_timeout', 'double', 10.0,
       'sync_group: how long a member, once ready (settled), waits for the others to be ready, '
       'or once done with its trial for the others to be done, before the group aborts (s)',
       min=0.0, max=3600.0, min_open=True, read_only=True),
    _p('step_mode', 'string', 'thread',
       "Where each control step runs: 'thread' = a trial thread woken by every joint state, "
       "'callback' = in the joint_states callback itself (no thread hand-off)",
       choices=('thread', 'callback'), read_only=True),
    _p('executor', 'string', 'single_threaded',
       "Who serves joint_states: 'single_threaded' = the node's SingleThreadedExecutor, "
       "'events' = an EventsExecutor thread on the internal node <name>_loop (the fast path; "
       'reference/feedforward/feedback and bag records are published by a side thread)',
       choices=('single_threaded', 'events'), read_only=True),
    realtime_priority_spec(0, 'thread that steps the trial (executor events: the fast-path '
                              'thread; step_mode thread: the trial thread)'),
    # baseline controller (Experiment 1, impact)
    _p('baseline', 'string', 'ilc',
       "Controller: 'ilc' or the paper's high-gain PII feedback (28) as a baseline",
       choices=('ilc', 'pii'), read_only=True),
    _p('pii.kp', 'double', 2.0, 'PII (28): proportional gain (rad/rad)', min=0.0, max=1000.0,
       read_only=True),
    _p('pii.ki', 'double', 2.0, 'PII (28): integral gain (1/s)', min=0.0, max=1000.0,
       read_only=True),
    _p('pii.kii', 'double', 0.3, 'PII (28): double-integral gain (1/s^2)', min=0.0, max=1000.0,
       read_only=True),
    # identification experiment (~/identify; soft_ilc_ros.ilc.identification_engine)
    _p('identification.step', 'double', 0.1,
       '~/identify: amplitude of the r steps around the motor position holding qhat(0) (rad)',
       min=0.0, max=0.5, min_open=True, read_only=True),
    _p('identification.step_time', 'double', 1.5,
       '~/identify: duration of each level of the step sequence +step, 0, -step, 0 (s)',
       min=0.2, max=60.0, read_only=True),
    _p('identification.ramp_time', 'double', 0.5,
       '~/identify: blend from the settled pose to the motor position holding qhat(0) (s)',
       min=0.0, max=60.0, min_open=True, read_only=True),
    _p('identification.rest_time', 'double', 1.0,
       '~/identify: rest at qhat(0) before the steps; the holding torque Delta is measured over '
       'its second half (s)', min=0.0, max=60.0, min_open=True, read_only=True),
)

_ROBOT_PRESETS = ('custom', 'ideal_1dof', 'exp1_1dof', 'exp1_impact', 'exp2_1dof', 'exp2_2dof',
                  'exp2_3dof', 'exp3_vertical', 'qbdelta', 'qbdelta_exp4')
#: Largest number of joints of the simulated chain (``soft_ilc_ros.sim.chain.MAX_JOINTS``).
_MAX_JOINTS = 3


def _r(name, type_, description, **kw) -> ParamSpec:
    """Make a robot parameter: unset (the preset's value applies) unless given, read-only."""
    return ParamSpec(name, type_, None, description, optional=True, read_only=True, **kw)


#: Parameters of the simulated robot (``robot.*`` of the sim_driver, without the prefix): the
#: fields of :class:`soft_ilc_ros.sim.config.RobotConfig` and
#: :class:`~soft_ilc_ros.sim.config.ObstacleConfig` plus the builder's ``preset``, ``spring*``
#: and ``obstacle.angle/radius``.  ``RobotConfig`` and ``robot_config_from_dict`` validate with
#: these specs; the ranges that depend on other fields (``d_max``, ``obstacle.link``,
#: ``obstacle.point``) are checked there in addition.
ROBOT_SCHEMA: tuple[ParamSpec, ...] = (
    _r('n_joints', 'integer', 'Number of joints (links), base first (the sim_driver node takes '
       'it from joints)', min=1, max=_MAX_JOINTS),
    ParamSpec('preset', 'string', 'custom',
              'RobotConfig preset the other robot.* parameters modify (custom = RobotConfig '
              'defaults; qbdelta, qbdelta_exp4 = the Delta of Exp. 4 without / with its '
              'obstacles, MuJoCo only)', read_only=True, choices=_ROBOT_PRESETS),
    _r('backend', 'string',
       "Physics of the simulated robot: 'planar' (the planar-chain simulator, serial chains; "
       "unset = planar) or 'mujoco' (MuJoCo: serial chains and the qbdelta presets)",
       choices=('planar', 'mujoco')),
    _r('link_mass', 'double_array', 'Link mass incl. what it carries (kg), per link',
       min=0.0, max=100.0, min_open=True, per_joint=True),
    _r('link_length', 'double_array', 'Link length joint to joint (m), per link',
       min=0.0, max=10.0, min_open=True, per_joint=True),
    _r('link_com', 'double_array', 'Centre of mass distance from the joint (m), per link',
       min=0.0, max=10.0, per_joint=True),
    _r('link_inertia', 'double_array', 'Link inertia about its centre of mass (kg m^2), per link',
       min=0.0, max=100.0, per_joint=True),
    _r('gravity', 'bool', 'Gravity on (vertical plane) or off (horizontal)'),
    _r('g', 'double', 'Gravitational acceleration (m/s^2)', min=0.0, max=100.0),
    _r('plane_tilt', 'double', 'Inclination of the plane of motion from horizontal (rad)',
       min=0.0, max=math.pi / 2),
    _r('gravity_direction', 'double', 'In-plane gravity direction from the q = 0 axis (rad)',
       min=-_PI2, max=_PI2),
    _r('damping', 'double_array', 'True viscous joint damping (N m s/rad), per joint',
       min=0.0, max=100.0, per_joint=True),
    _r('coulomb', 'double_array', 'Coulomb friction level (N m), per joint',
       min=0.0, max=100.0, per_joint=True),
    _r('coulomb_velocity', 'double', 'Velocity scale of the friction smoothing (rad/s)',
       min=0.0, max=100.0, min_open=True),
    _r('static_friction', 'double_array',
       'Breakaway (static) friction level per joint (N m), Stribeck law; 0 = none, else at '
       'least coulomb (the planar simulator only)', min=0.0, max=100.0, per_joint=True),
    _r('stribeck_velocity', 'double',
       'Velocity below which static_friction acts, exp(-(qd/v)^2) (rad/s)',
       min=0.0, max=100.0, min_open=True),
    _r('parallel_stiffness', 'double_array',
       'Parallel spring stiffness (N m/rad), per joint; 0 = none',
       min=0.0, max=1000.0, per_joint=True),
    _r('parallel_rest', 'double_array', 'Parallel spring rest angle (rad), per joint',
       min=-_PI2, max=_PI2, per_joint=True),
    _r('spring', 'string', "True transmission: 'qbmove' or 'linear'",
       choices=('qbmove', 'linear')),
    _r('spring.a', 'double_array', 'True qbmove constant a (1/rad), per joint',
       min=0.0, min_open=True, per_joint=True),
    _r('spring.k', 'double_array', 'True qbmove constant k (N m), per joint',
       min=0.0, min_open=True, per_joint=True),
    _r('spring.m', 'double_array', 'True qbmove constant m (N m/rad), per joint',
       min=0.0, per_joint=True),
    _r('spring.stiffness', 'double_array', 'True linear spring stiffness (N m/rad), per joint',
       min=0.0, min_open=True, per_joint=True),
    _r('spring.max_deflection', 'double_array', 'True deflection range (rad), per joint',
       min=0.0, min_open=True, per_joint=True),
    _r('servo_time_constant', 'double', 'First-order motor position lag (s); 0 = ideal servo',
       min=0.0, max=1.0),
    _r('servo_velocity_limit', 'double', 'Motor speed limit (rad/s); 0 = unlimited',
       min=0.0, max=1000.0),
    _r('motor_current_limit', 'double',
       'Current limit of each motor (A; qbmove firmware default 1.5): each motor exerts at most '
       'motor_current_limit * motor_torque_constant N m; 0 = unlimited', min=0.0, max=100.0),
    _r('position_limits', 'double_array', 'Motor position limits [lower, upper] (rad), lower < '
       'upper', min=-2 * _PI2, max=2 * _PI2, length=(2,)),
    _r('d_max', 'double', 'Largest admissible stiffness input d (rad), at most (upper - lower) / '
       '2 of position_limits', min=0.0, max=2 * _PI2, min_open=True),
    _r('quantization', 'double', 'Encoder resolution of shaft and motors (rad per count; the '
       "qbmove's 12-bit AS5045: 2 pi/4096 = 0.001534); 0 = none", min=0.0, max=0.1),
    _r('noise_std', 'double', 'Gaussian measurement noise (rad)', min=0.0, max=1.0),
    _r('seed', 'integer', 'Noise seed (>= 0; -1 = random)', min=-1),
    _r('sim_dt', 'double', 'Internal integration step (s)', min=0.0, max=0.005, min_open=True),
    _r('contact_substeps', 'integer', 'Integration sub-steps near the obstacle', min=1, max=100),
    _r('motor_torque_constant', 'double',
       'Torque per ampere for the motor-current estimate (N m/A)',
       min=0.0, max=100.0, min_open=True),
    _r('obstacle.enabled', 'bool', 'Obstacle (the bar of Exp. 1) present'),
    _r('obstacle.angle', 'double', 'Bar along the ray at this angle from the base (rad); the '
       'wall normal angle - pi/2 stays in the range of obstacle.normal_angle',
       min=-0.75 * _PI2, max=_PI2),
    _r('obstacle.radius', 'double',
       'Distance of the bar point from the base for obstacle.angle (m); unset = 0.1',
       min=0.0, max=10.0, min_open=True),
    _r('obstacle.x', 'double', 'A point of the wall, x (m)', min=-10.0, max=10.0),
    _r('obstacle.y', 'double', 'A point of the wall, y (m)', min=-10.0, max=10.0),
    _r('obstacle.normal_angle', 'double', 'Direction of the wall normal into free space (rad)',
       min=-_PI2, max=_PI2),
    _r('obstacle.stiffness', 'double', 'Contact stiffness (N/m)', min=0.0, max=1.0e7,
       min_open=True),
    _r('obstacle.damping', 'double', 'Contact damping (N s/m)', min=0.0, max=1.0e5),
    _r('obstacle.smoothness', 'double', 'Width of the smooth contact onset (m)',
       min=0.0, max=0.1, min_open=True),
    _r('obstacle.link', 'integer',
       'Link carrying the contact point (0-based; -1 = last), one of the robot links',
       min=-_MAX_JOINTS, max=_MAX_JOINTS - 1),
    _r('obstacle.point', 'double',
       'Contact point distance from that link joint (m), at most the link length; unset = the '
       'tip', min=0.0, max=10.0),
)

#: Parameters of the simulated robot driver node (section ``sim_driver``); ``robot.*`` are
#: :data:`ROBOT_SCHEMA` (but ``n_joints``, which is the length of ``joints``).
SIM_DRIVER_SCHEMA: tuple[ParamSpec, ...] = (
    _p('joints', 'string_array', None,
       'Device (joint) names of the simulated chain, base first', read_only=True),
    _p('rate', 'double', 200.0, 'joint_states publishing / command sampling rate (Hz)',
       min=1.0, max=5000.0, read_only=True),
    _p('command_timeout', 'double', 0.5,
       'Hold the current position after this long without commands (s)',
       min=0.0, max=60.0, min_open=True),
    _p('initial_position', 'double_array', [0.0], 'Link positions at start-up per joint (rad)',
       min=-_PI2, max=_PI2, per_joint=True, read_only=True),
    _p('velocity_source', 'string', 'estimate',
       "Published shaft velocity: 'estimate' (finite difference + smoothing, as the hardware) "
       "or 'true'", choices=('estimate', 'true')),
    _p('velocity_smoothing', 'double', 0.2,
       'Weight of the newest difference in the velocity smoothing',
       min=0.0, max=1.0, min_open=True),
    _p('loop_mode', 'string', 'thread',
       "Driver loop: 'thread' (absolute deadlines) or 'timer'",
       choices=('thread', 'timer'), read_only=True),
    _p('timing_report_period', 'double', 1.0, 'Period of the ~/timing report (s); 0 = off',
       min=0.0, max=3600.0),
    realtime_priority_spec(0, "driver's cycle thread (loop_mode thread)"),
    driver_executor_spec(),
) + tuple(dataclasses.replace(s, name='robot.' + s.name) for s in ROBOT_SCHEMA
          if s.name != 'n_joints')

#: Schemas of the two nodes an experiment file configures, by section name.
SCHEMAS: dict[str, tuple[ParamSpec, ...]] = {
    CONTROLLER_NODE: CONTROLLER_SCHEMA,
    SIM_DRIVER_NODE: SIM_DRIVER_SCHEMA,
}


# --------------------------------------------------------------------------------------------
# Descriptors
# --------------------------------------------------------------------------------------------
def descriptor_fields(spec: ParamSpec) -> dict:
    """
    Fields of an ``rcl_interfaces/ParameterDescriptor`` for ``spec`` (no rclpy import here).

    Returns
    -------
    dict
        ``name, type (ParameterType id), description, additional_constraints, read_only`` and,
        for scalar numbers with a range or integer choices, ``floating_point_range`` or
        ``integer_range`` as ``(from, to, step)``.  ROS ranges are closed: an open bound is
        given as the closed one and stated in ``additional_constraints`` (checked by
        :func:`check_value`); an unbounded side is +-inf (doubles) or the int64 limit.

    """
    out = {
        'name': spec.name,
        'type': ROS_TYPE_IDS[spec.type],
        'description': spec.description,
        'additional_constraints': constraint_text(spec),
        'read_only': spec.read_only,
    }
    if spec.is_array or spec.type not in ('double', 'integer'):
        return out
    if spec.type == 'integer' and spec.choices:
        values = sorted(int(c) for c in spec.choices)
        steps = {b - a for a, b in zip(values, values[1:])}
        out['integer_range'] = (values[0], values[-1], steps.pop() if len(steps) == 1 else 0)
    elif spec.min is not None or spec.max is not None:
        if spec.type == 'double':
            lo = -math.inf if spec.min is None else float(spec.min)
            hi = math.inf if spec.max is None else float(spec.max)
            out['floating_point_range'] = (lo, hi, float(spec.step or 0.0))
        else:
            lo = -_INT64_MAX - 1 if spec.min is None else int(spec.min)
            hi = _INT64_MAX if spec.max is None else int(spec.max)
            out['integer_range'] = (lo, hi, int(spec.step or 1))
    return out


def constraint_text(spec: ParamSpec) -> str:
    """Describe the allowed values of ``spec`` in one line (``additional_constraints``)."""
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
# Validation
# --------------------------------------------------------------------------------------------
def check_ros_value(name: str, value: Any) -> Any:
    """Reject values a ROS 2 parameters file cannot hold; return the value (tuples as lists)."""
    if value is None:
        raise ConfigError(f'{name}: no value given (null); ROS 2 parameters need a bool, '
                          'integer, double, string or an array of one of them')
    if scalar_kind(value) is not None:
        return value
    if isinstance(value, (list, tuple)):
        if not value:
            raise ConfigError(f'{name}: empty array; ROS 2 parameter files cannot type an empty '
                              'array, give at least one element')
        kinds = {scalar_kind(v) for v in value}
        if None in kinds:
            bad = next(v for v in value if scalar_kind(v) is None)
            raise ConfigError(f'{name}: array elements must be bool, integer, double or string, '
                              f'got {type(bad).__name__} {bad!r}')
        if len(kinds) > 1:
            hint = (' (write every number with a dot, e.g. 1.0)'
                    if kinds == {'integer', 'double'} else '')
            raise ConfigError(f'{name}: ROS 2 arrays must be homogeneous, got a mix of '
                              f'{" and ".join(sorted(kinds))} in {list(value)!r}{hint}')
        return list(value)
    raise ConfigError(f'{name}: value must be a bool, integer, double, string or an array of '
                      f'them, got {type(value).__name__}')


def scalar_kind(v) -> str | None:
    """ROS scalar type name of ``v`` (numpy scalars included), or None."""
    if isinstance(v, bool) or getattr(getattr(v, 'dtype', None), 'kind', '') == 'b':
        return 'bool'
    if isinstance(v, numbers.Integral):
        return 'integer'
    if isinstance(v, numbers.Real):
        return 'double'
    if isinstance(v, str):
        return 'string'
    return None


def _kind(v) -> str:
    k = scalar_kind(v)
    return k if k else ('array' if isinstance(v, list) else type(v).__name__)


def _coerce_scalar(full: str, spec: ParamSpec, v: Any, strict: bool) -> Any:
    t, kind = spec.scalar_type, scalar_kind(v)
    if t == 'double':
        if kind not in ('integer', 'double'):
            hint = ''
            if isinstance(v, str) and _FLOATLIKE.match(v.strip()):
                hint = (' (YAML read it as a string: write it with a dot and a signed exponent, '
                        'e.g. 1.0e-4)')
            raise ConfigError(f'{full}: expected a double, got {_kind(v)} {v!r}{hint}')
        if kind == 'integer' and strict:
            raise ConfigError(f'{full}: ROS 2 reads {v!r} as an integer but a double is declared; '
                              f'write {float(v)!r}')
        v = float(v)
        if not math.isfinite(v):
            raise ConfigError(f'{full}: must be finite, got {v!r}')
        return v
    if t == 'integer':
        if kind != 'integer':
            raise ConfigError(f'{full}: expected an integer, got {_kind(v)} {v!r}')
        return int(v)
    if t == 'bool':
        if kind != 'bool':
            raise ConfigError(f'{full}: expected a bool (true/false), got {_kind(v)} {v!r}')
        return bool(v)
    if kind != 'string':
        raise ConfigError(f'{full}: expected a string, got {_kind(v)} {v!r}')
    return v


def _check_range(full: str, spec: ParamSpec, v: Any) -> None:
    if spec.choices is not None and v not in spec.choices:
        close = difflib.get_close_matches(str(v), [str(c) for c in spec.choices], n=1)
        hint = f' (did you mean {close[0]!r}?)' if close and isinstance(v, str) else ''
        raise ConfigError(f'{full}: must be {spec.range_text()}, got {v!r}{hint}')
    if spec.scalar_type in ('double', 'integer'):
        lo_bad = spec.min is not None and (v <= spec.min if spec.min_open else v < spec.min)
        hi_bad = spec.max is not None and (v >= spec.max if spec.max_open else v > spec.max)
        off_step = bool(spec.step) and not lo_bad and not hi_bad and v != spec.max and \
            not math.isclose((v - (spec.min or 0)) / spec.step,
                             round((v - (spec.min or 0)) / spec.step), abs_tol=1e-9)
        if lo_bad or hi_bad or off_step:
            raise ConfigError(f'{full}: must be in {spec.range_text()}, got {v!r}')


def check_element(spec: ParamSpec, value: Any, full: str, strict: bool = False) -> Any:
    """
    Check one scalar, or one element of an array, against the type and range of ``spec``.

    Parameters
    ----------
    spec : ParamSpec
        The declaration (for arrays: its element type and range apply).
    value : Any
        The scalar given.
    full : str
        Name used in messages (``'robot.link_mass[1]'``).
    strict : bool
        Reject integers for doubles.

    Returns
    -------
    Any
        The value as validated (doubles as float).

    Raises
    ------
    ConfigError
        ``<full>: must be in (0.0, 1.0], got 1.5`` and the like.

    """
    value = _coerce_scalar(full, spec, value, strict)
    _check_range(full, spec, value)
    return value


def check_value(spec: ParamSpec, value: Any, where: str = '', strict: bool = False,
                joints: list | None = None) -> Any:
    """
    Check one value against ``spec``; return it as validated.

    Parameters
    ----------
    spec : ParamSpec
        The declaration.
    value : Any
        The value given (plain Python: lists for arrays).
    where : str
        Prefix of the parameter name in messages (``'controller.'``).
    strict : bool
        Reject integers for doubles and scalars for arrays (static ROS typing).
    joints : list of str, optional
        The joint names; per-joint arrays are then expanded/checked to one entry per joint.

    Returns
    -------
    Any
        Doubles as float, arrays as lists (per-joint arrays with one entry per joint).

    Raises
    ------
    ConfigError
        Naming ``where + spec.name``, what is expected and the value given.

    """
    full = where + spec.name
    value = check_ros_value(full, value)
    if not spec.is_array:
        if isinstance(value, list):
            raise ConfigError(f'{full}: expected a single {spec.type}, got an array {value!r}')
        return check_element(spec, value, full, strict)
    if not isinstance(value, list):
        if spec.per_joint and not strict:
            value = [value]          # one value for every joint
        elif spec.per_joint:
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
    if spec.per_joint and joints is not None:
        if len(value) == 1:
            value = value * len(joints)
        elif len(value) != len(joints):
            raise ConfigError(f'{full}: must have one entry per joint ({len(joints)}: '
                              f'{", ".join(joints)}) or a single entry for all, '
                              f'got {len(value)}: {value!r}')
    return value


def _check_joints(full: str, value: list) -> None:
    if len(set(value)) != len(value):
        dup = next(j for j in value if value.count(j) > 1)
        raise ConfigError(f'{full}: joint names must be unique, {dup!r} given twice')
    bad = [j for j in value if not _ROS_NAME.fullmatch(j)]
    if bad:
        raise ConfigError(f'{full}: joint names must be ROS names ([A-Za-z][A-Za-z0-9_]*), '
                          f'got {bad[0]!r}')


def check_unknown(node: str, names: Iterable[str], schema: Iterable[ParamSpec]) -> None:
    """
    Refuse a name ``schema`` does not declare, suggesting the closest known one.

    ROS's own parameters (``use_sim_time``, ``qos_overrides.*``) are accepted.

    Raises
    ------
    ConfigError
        ``controller.abort_eror: unknown parameter; did you mean controller.abort_error?``

    """
    specs = {s.name for s in schema}
    for name in names:
        if name in specs or name in ROS_BUILTIN or name.startswith(ROS_BUILTIN_PREFIXES):
            continue
        close = difflib.get_close_matches(name, sorted(specs), n=1, cutoff=0.6)
        if close:
            raise ConfigError(f'{node}.{name}: unknown parameter; did you mean {node}.{close[0]}?')
        group = name.split('.')[0]
        known = sorted(n for n in specs if n.split('.')[0] == group) or sorted(
            {n.split('.')[0] + ('.*' if '.' in n else '') for n in specs})
        raise ConfigError(f'{node}.{name}: unknown parameter (known: {", ".join(known)})')


def validate_params(node: str, flat: Mapping[str, Any], schema: Iterable[ParamSpec] | None = None,
                    strict: bool = False) -> dict[str, Any]:
    """
    Check every parameter of ``node`` against its schema; return the complete set with defaults.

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

    Returns
    -------
    dict
        ``{name: value}`` for every schema entry that has a value, doubles as float, per-joint
        arrays expanded to one entry per joint (when the schema has ``joints``).

    Raises
    ------
    ConfigError
        The first problem found, naming ``node.name``, the allowed range and the value given;
        a name the schema does not know is reported with the closest known one.

    """
    specs = {s.name: s for s in (SCHEMAS[node] if schema is None else schema)}
    out: dict[str, Any] = {}
    check_unknown(node, flat, specs.values())
    joints = None
    order = sorted(specs.values(), key=lambda s: s.name != 'joints')   # joints first
    for spec in order:
        if spec.name in flat:
            value = flat[spec.name]
        elif spec.required:
            raise ConfigError(f'{node}.{spec.name}: required parameter missing '
                              f'({spec.description})')
        elif spec.default is None:
            continue                       # optional and unset: the consumer's default applies
        else:
            value = spec.default
        value = check_value(spec, value, f'{node}.', strict=strict, joints=joints)
        if spec.name == 'joints':
            _check_joints(f'{node}.joints', value)
            joints = value
        out[spec.name] = value
    return out
