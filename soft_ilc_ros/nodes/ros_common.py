"""Small helpers shared by the ROS nodes: JointState conversion, parameter declaration, main idiom.

Only message conversion and rclpy plumbing live here; every decision is made in the pure layers.
"""
from __future__ import annotations

import math
import os
import signal
import sys
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Sequence

import rclpy
from builtin_interfaces.msg import Time as TimeMsg
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.executors import ExternalShutdownException
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState


# --- stamps -----------------------------------------------------------------------------------

def ns_to_stamp(t_ns: int) -> TimeMsg:
    """Nanoseconds -> builtin_interfaces/Time."""
    t_ns = int(t_ns)
    return TimeMsg(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


def stamp_to_ns(stamp) -> int:
    """builtin_interfaces/Time (or anything with sec/nanosec) -> nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


# --- JointState -------------------------------------------------------------------------------

def build_joint_state(t_ns: int, names: Sequence[str], position: Sequence[float],
                      velocity: Sequence[float] | None = None, effort: Sequence[float] | None = None,
                      frame_id: str = '') -> JointState:
    """A JointState stamped ``t_ns``; velocity/effort may be omitted (empty arrays)."""
    msg = JointState()
    msg.header.stamp = ns_to_stamp(t_ns)
    msg.header.frame_id = frame_id
    msg.name = list(names)
    msg.position = [float(x) for x in position]
    if velocity is not None:
        msg.velocity = [float(x) for x in velocity]
    if effort is not None:
        msg.effort = [float(x) for x in effort]
    return msg


@dataclass(frozen=True)
class ParsedJointState:
    """Plain-Python view of a JointState (missing fields -> NaN)."""

    t_ns: int
    names: list
    position: list
    velocity: list
    effort: list

    def as_dict(self, field: str = 'position') -> dict:
        """``{name: value}`` of one field."""
        return dict(zip(self.names, getattr(self, field)))


def parse_joint_state(msg: JointState) -> ParsedJointState:
    """JointState -> :class:`ParsedJointState`; velocity/effort of other lengths become NaN lists."""
    names = list(msg.name)
    n = len(names)

    def _field(values) -> list:
        values = [float(v) for v in values]
        return values if len(values) == n else [math.nan] * n

    position = [float(v) for v in msg.position]
    if len(position) != n:
        position = position[:n] + [math.nan] * (n - len(position))
    return ParsedJointState(stamp_to_ns(msg.header.stamp), names, position,
                            _field(msg.velocity), _field(msg.effort))


# --- parameters -------------------------------------------------------------------------------

@dataclass(frozen=True)
class ParamSpec:
    """One ROS parameter: name, default, description, optional numeric range, read-only flag.

    Schemas from :mod:`soft_ilc_ros.params` may be passed as well if their entries have the same
    attributes (or are dicts with these keys).
    """

    name: str
    default: Any
    description: str = ''
    min: float | None = None
    max: float | None = None
    read_only: bool = False


def _spec_get(spec, key, default=None):
    if isinstance(spec, dict):
        return spec.get(key, default)
    return getattr(spec, key, default)


def descriptor_for(spec) -> ParameterDescriptor:
    """ParameterDescriptor with description, Integer/FloatingPointRange and read_only."""
    default = _spec_get(spec, 'default')
    desc = ParameterDescriptor(description=str(_spec_get(spec, 'description', '') or ''),
                               read_only=bool(_spec_get(spec, 'read_only', False)))
    lo, hi = _spec_get(spec, 'min'), _spec_get(spec, 'max')
    if lo is not None or hi is not None:
        if isinstance(default, bool):
            pass
        elif isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(lo if lo is not None else -2**62),
                                               to_value=int(hi if hi is not None else 2**62), step=0)]
        elif isinstance(default, float):
            desc.floating_point_range = [FloatingPointRange(
                from_value=float(lo if lo is not None else -math.inf),
                to_value=float(hi if hi is not None else math.inf), step=0.0)]
    if isinstance(default, (list, tuple)) and not default:
        # an empty list has no type: declare it as a string or double array according to the hint
        desc.dynamic_typing = True
    return desc


def declare_from_schema(node, specs: Iterable) -> dict:
    """Declare every parameter of ``specs`` on ``node``; returns ``{name: value}`` as set (e.g. by a params file).

    Values coming from the params file keep their YAML type; list defaults become ROS arrays.
    """
    values = {}
    for spec in specs:
        name = _spec_get(spec, 'name')
        default = _spec_get(spec, 'default')
        if isinstance(default, tuple):
            default = list(default)
        desc = descriptor_for(spec)
        if isinstance(default, list) and not default:
            ptype = _spec_get(spec, 'type') or ParameterType.PARAMETER_DOUBLE_ARRAY
            if isinstance(ptype, str):
                ptype = {'str': ParameterType.PARAMETER_STRING_ARRAY,
                         'float': ParameterType.PARAMETER_DOUBLE_ARRAY,
                         'int': ParameterType.PARAMETER_INTEGER_ARRAY}.get(ptype, ParameterType.PARAMETER_DOUBLE_ARRAY)
            param = node.declare_parameter(name, ptype, desc)
        else:
            param = node.declare_parameter(name, default, desc)
        values[name] = param.value
    return values


def flat_parameters(node, prefix: str = '') -> dict:
    """All parameters of ``node`` (optionally only those under ``prefix.``) as a flat dict."""
    out = {}
    for name, param in node._parameters.items():   # rclpy keeps no public 'all parameters' getter
        if name == 'use_sim_time' or (prefix and not name.startswith(prefix + '.')):
            continue
        value = param.value
        if hasattr(value, 'tolist'):
            value = value.tolist()
        elif isinstance(value, (tuple,)) or type(value).__name__ == 'array':
            value = list(value)
        out[name] = value
    return out


# --- parameters from the soft_ilc_ros.params schema ----------------------------------------

_ROS_TYPES = {
    'bool': Parameter.Type.BOOL, 'integer': Parameter.Type.INTEGER, 'double': Parameter.Type.DOUBLE,
    'string': Parameter.Type.STRING, 'bool_array': Parameter.Type.BOOL_ARRAY,
    'integer_array': Parameter.Type.INTEGER_ARRAY, 'double_array': Parameter.Type.DOUBLE_ARRAY,
    'string_array': Parameter.Type.STRING_ARRAY,
}


def descriptor_from_param_spec(spec) -> ParameterDescriptor:
    """ParameterDescriptor of a :class:`soft_ilc_ros.params.ParamSpec` (via ``params.descriptor_fields``)."""
    from soft_ilc_ros.params import descriptor_fields

    f = descriptor_fields(spec)
    desc = ParameterDescriptor(name=f['name'], type=f['type'], description=f['description'],
                               additional_constraints=f['additional_constraints'], read_only=f['read_only'])
    if 'floating_point_range' in f:
        lo, hi, step = f['floating_point_range']
        desc.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=step)]
    if 'integer_range' in f:
        lo, hi, step = f['integer_range']
        desc.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=step)]
    return desc


def declare_schema(node, schema, extra_prefixes=()) -> dict:
    """Declare ``schema`` (params.ParamSpec) with descriptors, plus overrides under ``extra_prefixes``.

    Returns the flat ``{name: value}`` of everything declared (what ``from_params`` validates).
    Parameters of the params file under one of ``extra_prefixes`` (e.g. ``robot.``) that the
    schema does not list are declared read-only with their file value, so the typed-config builder
    sees (and checks) them.  Required parameters (default None) missing from the file stay unset
    and are left out of the result, so the builder reports them.
    """
    values = {}
    names = set()
    for spec in schema:
        names.add(spec.name)
        desc = descriptor_from_param_spec(spec)
        if spec.default is None:
            param = node.declare_parameter(spec.name, _ROS_TYPES[spec.type], desc)
        else:
            param = node.declare_parameter(spec.name, spec.default, desc)
        if param.type_ != Parameter.Type.NOT_SET:
            values[spec.name] = plain_value(param.value)
    overrides = getattr(node, '_parameter_overrides', {})   # rclpy keeps the --params-file values here
    for name, param in sorted(overrides.items()):
        if name in names or not name.startswith(tuple(extra_prefixes)):
            continue
        p = node.declare_parameter(name, param.value, ParameterDescriptor(
            description='given in the parameters file (checked by the typed config)', read_only=True))
        values[name] = plain_value(p.value)
    return values


def plain_value(value):
    """rclpy parameter value -> plain Python (arrays -> lists)."""
    if hasattr(value, 'tolist'):
        return value.tolist()
    if type(value).__name__ == 'array':
        return list(value)
    return value


# --- real-time helpers ------------------------------------------------------------------------

def raise_priority(increment: int = 10) -> bool:
    """Lower this process's nice value by ``increment`` (inherited by the threads created later).

    A control loop on a machine shared with batch jobs waits for the CPU for several ms; a
    better nice value removes most of that jitter.  Needs CAP_SYS_NICE (root); without it, or
    with ``SOFT_ILC_NO_PRIORITY=1``, nothing changes.  Returns whether the priority was raised.
    """
    if increment <= 0 or os.environ.get('SOFT_ILC_NO_PRIORITY'):
        return False
    try:
        os.nice(-int(increment))
    except OSError:
        return False
    return True


def tighten_switch_interval(period: float, fraction: float = 0.05) -> float:
    """Lower the interpreter's GIL switch interval to ``fraction * period`` (never raise it).

    A loop thread that wakes from a blocking read (a bus reply, a joint state) must get the GIL
    within a small part of its period even while the executor thread runs Python code; CPython's
    default switch interval is 5 ms, a whole period at 200 Hz.  Returns the interval in effect.
    """
    interval = min(sys.getswitchinterval(), max(fraction * float(period), 1e-4))
    sys.setswitchinterval(interval)
    return interval


# --- main idiom -------------------------------------------------------------------------------

def run_node(node_factory: Callable[[], Any], args: list[str] | None = None, executor_factory=None) -> int:
    """Jazzy main idiom: init, build the node, spin until Ctrl-C / SIGTERM, destroy, shut down.

    rclpy installs SIGINT and SIGTERM handlers on ``init``; either shuts the context down and
    ``spin`` raises ExternalShutdownException, which is a clean exit here.  ``node_factory`` runs
    after ``rclpy.init`` so it may create publishers etc.; a configuration error raised by it is
    logged and returns exit code 2.
    """
    from soft_ilc_ros.errors import ConfigError

    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = node_factory()
        if executor_factory is None:
            rclpy.spin(node)
        else:
            executor = executor_factory()
            executor.add_node(node)
            executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ConfigError as exc:
        rclpy.logging.get_logger('soft_ilc_ros').fatal(f'configuration error: {exc}')
        code = 2
    finally:
        _shutdown(node)
    return code


def _shutdown(node) -> None:
    """Destroy the node and shut rclpy down; a second Ctrl-C / SIGTERM cannot interrupt this."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            signal.signal(sig, signal.SIG_IGN)
        except (ValueError, OSError):      # not the main thread
            pass
    for _ in range(2):
        try:
            if node is not None:
                node.destroy_node()
                node = None
            rclpy.try_shutdown()
            return
        except KeyboardInterrupt:          # a signal that was already on its way: finish the cleanup
            continue
