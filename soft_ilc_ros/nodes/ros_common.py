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
Small helpers shared by the ROS nodes: JointState conversion, parameter declaration, main idiom.

Only message conversion and rclpy plumbing live here; every decision is made in the pure layers.
"""
from __future__ import annotations

import ctypes
from dataclasses import dataclass
import math
import os
import signal
import sys
from typing import Any, Callable, Iterable, Sequence

from builtin_interfaces.msg import Time as TimeMsg
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
import rclpy
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from soft_ilc_ros.errors import ConfigError
from soft_ilc_ros.params.ros_yaml import load_params_file
from soft_ilc_ros.params.schema import (check_unknown, check_value, descriptor_fields, ParamSpec,
                                        validate_params)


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
                      velocity: Sequence[float] | None = None,
                      effort: Sequence[float] | None = None,
                      frame_id: str = '') -> JointState:
    """Build a JointState stamped ``t_ns``; velocity/effort may be omitted (empty arrays)."""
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
    """Convert a JointState to :class:`ParsedJointState` (fields of other lengths: NaN)."""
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

_ROS_TYPES = {
    'bool': Parameter.Type.BOOL, 'integer': Parameter.Type.INTEGER,
    'double': Parameter.Type.DOUBLE, 'string': Parameter.Type.STRING,
    'bool_array': Parameter.Type.BOOL_ARRAY,
    'integer_array': Parameter.Type.INTEGER_ARRAY, 'double_array': Parameter.Type.DOUBLE_ARRAY,
    'string_array': Parameter.Type.STRING_ARRAY,
}


def parameter_descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """Build the ParameterDescriptor of a ParamSpec: description, constraints, range, read_only."""
    f = descriptor_fields(spec)
    desc = ParameterDescriptor(name=f['name'], type=f['type'], description=f['description'],
                               additional_constraints=f['additional_constraints'],
                               read_only=f['read_only'])
    if 'floating_point_range' in f:
        lo, hi, step = f['floating_point_range']
        desc.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=step)]
    if 'integer_range' in f:
        lo, hi, step = f['integer_range']
        desc.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=step)]
    return desc


def declare_parameters(node, schema: Iterable[ParamSpec],
                       extra_prefixes: Sequence[str] = ()) -> dict:
    """
    Declare every parameter of ``schema`` on ``node`` with its descriptor; return the values.

    A name given to the node (``--params-file``, ``-p``, ``parameter_overrides``) that the schema
    does not list is refused with the closest known name
    (:func:`~soft_ilc_ros.params.schema.check_unknown`: ``sim_driver.comand_timeout: unknown
    parameter; did you mean sim_driver.command_timeout?``).  Each given value is checked with
    :func:`soft_ilc_ros.params.schema.check_value` before it is declared, so a bad value fails
    with one line naming the parameter, the allowed values and the value given.
    Parameters without a default that are not given stay unset and are left out of the result.
    Names given under one of ``extra_prefixes`` that the schema does not list are declared
    read-only with their value, so that the validation reports them as unknown.

    Parameters
    ----------
    node : rclpy.node.Node
        The node (``get_name()`` prefixes the messages).
    schema : iterable of ParamSpec
        The node's parameters.
    extra_prefixes : sequence of str
        Prefixes of given names to declare although the schema does not list them.

    Returns
    -------
    dict
        :func:`~soft_ilc_ros.params.schema.validate_params` of the declared values: ``{name:
        value}`` in plain Python, defaults filled in, per-joint arrays expanded.

    Raises
    ------
    ConfigError
        ``<node>.<name>: must be in (0.0, 1.0], got 1.5`` and the like.

    """
    schema = tuple(schema)
    where = node.get_name() + '.'
    given = {name: plain_value(p.value) for name, p in _given_parameters(node).items()}
    check_unknown(node.get_name(), sorted(given), schema)
    values = {}
    names = set()
    for spec in schema:
        names.add(spec.name)
        if spec.name in given:
            check_value(spec, given[spec.name], where, strict=True)
        desc = parameter_descriptor(spec)
        if spec.default is None or (spec.is_array and not spec.default):
            default = _ROS_TYPES[spec.type]          # typed, unset unless given
        else:
            default = list(spec.default) if spec.is_array else spec.default
        try:
            param = node.declare_parameter(spec.name, default, desc)
        except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
            expected = ' '.join(x for x in (spec.type, desc.additional_constraints) if x)
            raise ConfigError(f'{where}{spec.name}: expected {expected}; {exc}') from exc
        if param.type_ != Parameter.Type.NOT_SET:
            values[spec.name] = plain_value(param.value)
    for name, value in sorted(given.items()):
        if name in names or not name.startswith(tuple(extra_prefixes)):
            continue
        p = node.declare_parameter(name, value, ParameterDescriptor(
            description='not a parameter of this node (reported by the validation)',
            read_only=True))
        values[name] = plain_value(p.value)
    return validate_params(node.get_name(), values, schema, strict=True)


def _given_parameters(node) -> dict:
    """Return the values given to ``node`` at start-up (params file, ``-p``, overrides)."""
    return dict(getattr(node, '_parameter_overrides', {}))   # rclpy has no public getter


def plain_value(value):
    """Convert an rclpy parameter value to plain Python (arrays to lists)."""
    if hasattr(value, 'tolist'):
        return value.tolist()
    if isinstance(value, tuple) or type(value).__name__ == 'array':
        return list(value)
    return value


# --- publishing without the GIL ---------------------------------------------------------------

class _SerializedMessage(ctypes.Structure):
    """``rcl_serialized_message_t`` (rcutils_uint8_array_t); the allocator is not used here."""

    _fields_ = [('buffer', ctypes.c_void_p), ('buffer_length', ctypes.c_size_t),
                ('buffer_capacity', ctypes.c_size_t),
                ('allocator', ctypes.c_void_p * 5)]      # rcutils_allocator_t: 5 pointers


_RCL: list = []          # [publish function, error reset] once loaded, [None] if unavailable


def _rcl_publish_serialized():
    if not _RCL:
        try:
            rcl = ctypes.CDLL('librcl.so')       # already loaded by rclpy: the same library
            fn = rcl.rcl_publish_serialized_message
            fn.argtypes = [ctypes.c_void_p, ctypes.POINTER(_SerializedMessage), ctypes.c_void_p]
            fn.restype = ctypes.c_int
            reset = ctypes.CDLL('librcutils.so').rcutils_reset_error
            reset.restype = None
            _RCL.extend([fn, reset])
        except (OSError, AttributeError):
            _RCL.append(None)
    return _RCL[0], (_RCL[1] if len(_RCL) > 1 else None)


def publish_releasing_gil(publisher, msg) -> bool:
    """
    Publish ``msg`` with ``publisher`` without holding the GIL while the middleware sends it.

    ``msg`` is a message of the publisher's type or its serialized bytes (e.g. from
    :class:`soft_ilc_ros.driver.joint_state_cdr.JointStateEncoder`).

    rclpy's ``Publisher.publish`` keeps the GIL for the whole ``rcl_publish`` call; when the
    DataWriter blocks there (measured with rmw_fastrtps: ~0.3 s while a new reader is matched
    shortly after another one was SIGKILLed, see bench/bench_peer_kill.py), every Python thread
    of the process stops, a driver's control loop included.  Here the message is serialized
    (with the GIL; that does not block) and handed to ``rcl_publish_serialized_message`` through
    ctypes, which releases the GIL for the call: only the calling thread waits.  The publisher's
    handle is held for the call (it cannot be destroyed meanwhile).  A lifecycle publisher that
    is not activated publishes nothing.  Without librcl (another ROS layout) this falls back to
    ``publisher.publish``.

    Returns
    -------
    bool
        True if the message was handed to rcl (False: lifecycle publisher not activated).

    Raises
    ------
    RuntimeError
        rcl refused the message (its return code in the text).

    """
    if not getattr(publisher, 'is_activated', True):
        return False
    fn, reset = _rcl_publish_serialized()
    if fn is None:
        publisher.publish(msg)
        return True
    data = msg if isinstance(msg, bytes) else serialize_message(msg)
    buf = ctypes.create_string_buffer(data, len(data))
    raw = _SerializedMessage(ctypes.cast(buf, ctypes.c_void_p), len(data), len(data))
    with publisher.handle:
        ret = fn(publisher.handle.pointer, ctypes.byref(raw), None)
    if ret != 0:
        reset()
        raise RuntimeError(f'rcl_publish_serialized_message on {publisher.topic_name} failed '
                           f'(rcl return code {ret})')
    return True


# --- DDS transport ----------------------------------------------------------------------------

#: Set to 1 to keep Fast DDS's shared-memory transport (see :func:`configure_dds_transport`).
KEEP_SHM_ENV = 'SOFT_ILC_DDS_SHM'
#: The package's profiles (config/dds): 127.0.0.1 only / LOCALHOST's discovery; no shared memory.
LOCALHOST_ONLY_PROFILE = 'localhost_only.xml'
LOCALHOST_DISCOVERY_PROFILE = 'localhost_discovery.xml'
_PROFILE_ENVS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')


def dds_profile_path(name: str) -> str | None:
    """Return config/dds/``name`` as installed (share/soft_ilc_ros) or in the source tree."""
    rel = os.path.join('config', 'dds', name)
    candidates = []
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(os.path.join(get_package_share_directory('soft_ilc_ros'), rel))
    except Exception:  # noqa: BLE001 - not installed through ament: the source tree below
        pass
    candidates.append(os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(
        os.path.abspath(__file__)))), rel))
    return next((c for c in candidates if os.path.isfile(c)), None)


def _same_file(a: str, b: str | None) -> bool:
    try:
        return b is not None and os.path.samefile(a, b)
    except OSError:
        return False


def configure_dds_transport(environ=None, profiles: dict | None = None) -> str:
    """
    Turn Fast DDS's shared-memory transport off for this process, before ``rclpy.init``.

    Root cause of the 0.33 s joint_states stalls (issue #10, acceptance 8): Fast DDS 2.14
    opens a peer's shared-memory port, on the first send to a participant that joined, with a
    "healthy check" that sleeps ``healthy_check_timeout_ms / 3`` = 333 ms when the port's
    listener has not yet answered the last watchdog check (``SharedMemGlobal.hpp``,
    ``Port::healthy_check``) -- in the thread that writes: a driver's publisher thread, the
    event thread that sends the heartbeats.  Every ``ros2`` command, service client or peer
    restarted after a crash could thus hold joint_states back 0.33 s.  Over UDP (loopback) a
    send never waits for the receiving process.  The network exposure stays what the user chose:

    * another RMW than rmw_fastrtps, ``SOFT_ILC_DDS_SHM=1``, ``FASTDDS_BUILTIN_TRANSPORTS``
      already set, ``ROS_LOCALHOST_ONLY=1``, or ``ROS_AUTOMATIC_DISCOVERY_RANGE=OFF``:
      nothing changes;
    * range SUBNET / SYSTEM_DEFAULT / unset without a profile: ``FASTDDS_BUILTIN_TRANSPORTS=
      UDPv4`` (Fast DDS's default minus shared memory: same interfaces, same discovery);
    * range LOCALHOST: rmw_fastrtps adds its own shared-memory transport to any profile, so the
      range becomes SUBNET (where it leaves the transports to the profile and still adds
      ``ROS_STATIC_PEERS``) with a profile of this package that says what LOCALHOST said:
      without a profile ``localhost_discovery.xml`` (LOCALHOST's discovery over UDP, sockets on
      every interface, as rmw_fastrtps sets it), with ``localhost_only.xml`` that same file
      (UDP on 127.0.0.1 only);
    * any other profile (the user's own): nothing changes.

    ``profiles`` maps those two file names to paths (default: :func:`dds_profile_path`).

    Returns
    -------
    str
        What was done, one line (empty: nothing changed).

    """
    env = os.environ if environ is None else environ
    rmw = env.get('RMW_IMPLEMENTATION', '') or 'rmw_fastrtps_cpp'
    if (not rmw.startswith('rmw_fastrtps') or env.get(KEEP_SHM_ENV, '') == '1'
            or env.get('FASTDDS_BUILTIN_TRANSPORTS') or env.get('ROS_LOCALHOST_ONLY') == '1'):
        return ''
    scope = (env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '') or 'SYSTEM_DEFAULT').upper()
    given = next((env[k] for k in _PROFILE_ENVS if env.get(k)), '')
    keep = f'{KEEP_SHM_ENV}=1 keeps shared memory'
    if scope in ('SUBNET', 'SYSTEM_DEFAULT'):
        if given:
            return ''
        env['FASTDDS_BUILTIN_TRANSPORTS'] = 'UDPv4'
        return f'DDS: shared-memory transport off (FASTDDS_BUILTIN_TRANSPORTS=UDPv4; {keep})'
    if scope != 'LOCALHOST':
        return ''
    if profiles is None:
        profiles = {n: dds_profile_path(n)
                    for n in (LOCALHOST_ONLY_PROFILE, LOCALHOST_DISCOVERY_PROFILE)}
    if not given:
        use = profiles.get(LOCALHOST_DISCOVERY_PROFILE)
    else:
        use = next((p for p in profiles.values() if _same_file(given, p)), None)
    if use is None:
        return ''
    env['FASTRTPS_DEFAULT_PROFILES_FILE'] = use
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET'
    return (f'DDS: shared-memory transport off (profile {use} with '
            f'ROS_AUTOMATIC_DISCOVERY_RANGE SUBNET for LOCALHOST; {keep})')


# --- real-time helpers ------------------------------------------------------------------------

def raise_priority(increment: int = 10, floor: int | None = None) -> bool:
    """
    Lower this process's nice value by ``increment`` (inherited by the threads created later).

    A control loop on a machine shared with batch jobs waits for the CPU for several ms; a
    better nice value removes most of that jitter.  Needs CAP_SYS_NICE (root); without it, or
    with ``SOFT_ILC_NO_PRIORITY=1``, nothing changes.  With ``floor`` the nice value never goes
    below it (a launcher such as ``soft-ilc demo`` may have raised it already).  Returns whether
    the priority was raised.
    """
    if os.environ.get('SOFT_ILC_NO_PRIORITY'):
        return False
    if floor is not None:
        increment = min(increment, os.nice(0) - floor)
    if increment <= 0:
        return False
    try:
        os.nice(-int(increment))
    except OSError:
        return False
    return True


#: Shortest GIL switch interval :func:`tighten_switch_interval` sets (s).
MIN_SWITCH_INTERVAL = 1e-4


def tighten_switch_interval(period: float, fraction: float = 0.05) -> float:
    """
    Lower the interpreter's GIL switch interval to ``fraction * period`` (never raise it).

    A loop thread that wakes from a blocking read (a bus reply, a joint state) must get the GIL
    within a small part of its period even while the executor thread runs Python code; CPython's
    default switch interval is 5 ms, a whole period at 200 Hz.  Returns the interval in effect.
    """
    interval = min(sys.getswitchinterval(), max(fraction * float(period), MIN_SWITCH_INTERVAL))
    sys.setswitchinterval(interval)
    return interval


# --- main idiom -------------------------------------------------------------------------------

def check_params_files(argv) -> None:
    """
    Read every ``--params-file FILE`` of ``argv`` as ROS would, failing with one line.

    rcl reports a missing file or a YAML syntax error with a traceback; this names the file,
    the line and the problem instead.

    Raises
    ------
    ConfigError
        The first unreadable file.

    """
    argv = list(argv or [])
    for i, arg in enumerate(argv):
        if arg == '--params-file':
            if i + 1 >= len(argv):
                raise ConfigError('--params-file: a file name must follow')
            load_params_file(argv[i + 1])


def run_node(node_factory: Callable[[], Any], args: list[str] | None = None,
             executor_factory=None) -> int:
    """
    Jazzy main idiom: init, build the node, spin until Ctrl-C / SIGTERM, destroy, shut down.

    rclpy installs SIGINT and SIGTERM handlers on ``init``; either shuts the context down and
    ``spin`` raises ExternalShutdownException, which is a clean exit here.  ``node_factory`` runs
    after ``rclpy.init`` so it may create publishers etc.; a configuration error raised by it, or
    a ``--params-file`` that is missing or not valid YAML (:func:`check_params_files`), is logged
    in one line and returns exit code 2.  Before ``rclpy.init`` the Fast DDS transport is chosen
    (:func:`configure_dds_transport`: no shared memory unless the user chose otherwise).
    """
    try:
        check_params_files(sys.argv if args is None else args)
    except ConfigError as exc:
        rclpy.logging.get_logger('soft_ilc_ros').fatal(f'configuration error: {exc}')
        return 2
    transport = configure_dds_transport()      # before the participant exists
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = node_factory()
        if transport:                           # after the configuration: an error stays 1 line
            node.get_logger().info(transport)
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
        except KeyboardInterrupt:          # a signal already on its way: finish the cleanup
            continue
