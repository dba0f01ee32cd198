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
ROS 2 node of the decentralized ILC controller (Angelini et al. 2018, Algorithm 1).

One node drives a SUBSET of a robot's joints (``joints``: device names); every joint's law uses
only that joint's own data, so several instances (``controller``, ``controller_j2``, ...) can
share one driver.  The node only converts messages: the learning law lives in
:mod:`soft_ilc_ros.ilc.learner`, the gains in :mod:`soft_ilc_ros.ilc.gains`, the parameters and
their validation in :mod:`soft_ilc_ros.params`, the bags in :mod:`soft_ilc_ros.recording.bag`.

Services (``std_srvs/Trigger``; the reply message is JSON text)
    ``~/run_trial``  home to qhat(0) (minimum jerk in r over ``homing_time``), settle
                     (``settle_time``, the paper's t_a), run trial k at ``control_rate`` with
                     r = r_ff^k + K_on e; with ``auto_update`` also the off-line update.
    ``~/update``     r_ff^{k+1} = r^k + K_off e^k (robust options), persisted atomically.
    ``~/learn``      trial + update until E < ``error_threshold`` or ``max_iterations``.
    ``~/reset``      back to r0: the task directory is moved aside (renamed, never deleted).
    ``~/abort``      stop whatever runs (homing, settle, trial, the ``~/learn`` loop, a pending
                     auto-update) and hold: r = (theta1 + theta2)/2 of the measured motors.
    ``~/identify``   the identification experiment (home, settle, r steps per joint while the
                     others hold; :mod:`soft_ilc_ros.ilc.identification_engine`): replies I,
                     beta, Coulomb friction, Delta and the fit residual per joint and the bag;
                     writes the params overlay ``<storage>/identified.yaml``.
Topics
    ``command`` (out), ``joint_states`` (in), ``~/reference``, ``~/feedforward``,
    ``~/feedback`` (JointState), ``~/iteration`` (std_msgs/String, JSON summary; latched:
    transient local, depth 1, so a late subscriber gets the last iteration),
    ``~/iteration_metrics`` (std_msgs/Float64MultiArray, latched likewise, plottable by
    rqt_plot / PlotJuggler): ``data`` = :data:`ITERATION_METRICS` = [k, E, feedback_rms,
    max_abs_e, aborted] (rad; NaN for an aborted trial's numbers; aborted 1.0 or 0.0), the
    names also in ``layout.dim[0].label``.

Run-time parameters
    Declared from :data:`~soft_ilc_ros.params.schema.CONTROLLER_SCHEMA`; a parameter the schema
    does not list is refused at start (with the closest name).  The read-only ones define the
    task; the others (``homing_time``, ``settle_time``, ``abort_error``, ``state_timeout``,
    ``record``, ``auto_update``, ``max_iterations``, ``error_threshold``) may be set while the
    node runs: a value outside the schema is refused at set time, an accepted one takes effect
    at the next trial (the reply of that trial lists it under ``parameters_applied``).
Storage
    ``<storage_dir>/<namespace>/<node name>`` (``storage_dir`` absolute or ``~``-relative), so
    two namespaces never share a store; the process holds an exclusive lock on it (a second
    controller on the same store is refused at start).  A damaged store does not stop the
    node: trials and updates are refused with the file named until ``~/reset``.  A trial is
    refused before homing when the store or the bag directory cannot be written.

Sync group (``sync_group``, ``sync_members``, ``sync_timeout``; :mod:`soft_ilc_ros.ilc.sync`)
    The node carries the group's JSON messages on ``soft_ilc_sync/<group>`` (reliable,
    transient local, a heartbeat every 50 ms in a round) and asks its
    :class:`~soft_ilc_ros.ilc.sync.SyncGroup` when the trial starts (the engine settles until
    the common T0), whether to abort (a member failed, silent, missing or at another k) and
    whether to learn from a finished trial (every member done).
The trial loop (:class:`~soft_ilc_ros.ilc.trial.TrialEngine`, the same as the offline runner's)
    The node hands every joint state of its joints to the engine (``step_mode: thread``: in a
    dedicated trial thread, so scheduling jitter of the executor does not shift the grid;
    ``step_mode: callback``: in the joint_states callback itself, no thread hand-off, while the
    trial thread only watches for the end, ~/abort and stale states) and publishes what the
    engine returns.  The engine clocks the grid on the driver's stamps, computes each command
    for the sample it will act on (lead and state prediction), rebuilds the r actually applied
    and decides the aborts; its clock is this node's ROS clock, so ``use_sim_time`` works.
    The node spins in ONE thread (services are coroutines whose jobs run in threads):
    rclpy's MultiThreadedExecutor delayed joint states by ~15 ms (p50) and dropped samples;
    rclpy.experimental.EventsExecutor (rclpy 7.1) cannot run coroutine service callbacks.
    ``executor: events`` (:mod:`soft_ilc_ros.nodes.fast_path`) serves joint_states (and
    ``/clock``) with an EventsExecutor on the internal node ``<name>_loop`` in a thread of its
    own; the command is published there at once, reference/feedforward/feedback and the bag
    records by a side thread (all of a trial is out before its bag closes).
    The process lowers its nice value when permitted (:func:`raise_priority`).
    The reply JSON has ``timing``: mean lead, transport latency, measured delay (p50/max) and
    the number of samples whose command acted at another sample than predicted.
An aborted trial (gap, stale states, |e| above ``abort_error``, ``~/abort``) holds the
position, keeps its bag (named ``*_aborted``) and is not learned from.
"""
from __future__ import annotations

from collections import deque
import dataclasses
from dataclasses import dataclass
import json
import math
import os
from pathlib import Path
import threading
import time

from builtin_interfaces.msg import Time
from geometry_msgs.msg import WrenchStamped
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.task import Future
from sensor_msgs.msg import JointState
from soft_ilc_ros.atomic import atomic_write_text
from soft_ilc_ros.driver.core import hold_position, joint_names
from soft_ilc_ros.driver.joint_state_cdr import (is_plain_cdr, JointStateDecoder,
                                                 JointStateEncoder, JointStateView)
from soft_ilc_ros.errors import CdrError, ConfigError, SoftIlcError, StateError
from soft_ilc_ros.ilc.factory import make_engine, make_learner
from soft_ilc_ros.ilc.identification_engine import make_identification_engine, overlay_yaml
from soft_ilc_ros.ilc.store import LearnerStore
from soft_ilc_ros.ilc.sync import (decode as decode_sync, encode as encode_sync, HEARTBEAT,
                                   SyncGroup, topic_name as sync_topic)
from soft_ilc_ros.ilc.trial import Command, stale_reason, TrialAborted, TrialEngine
from soft_ilc_ros.nodes.fast_path import FastPath, publish_off_loop, SideWork
from soft_ilc_ros.nodes.ros_common import (declare_parameters, plain_value, raise_priority,
                                           run_node, tighten_switch_interval)
from soft_ilc_ros.params.configs import ControllerConfig
from soft_ilc_ros.params.schema import (check_unknown, check_value, CONTROLLER_NODE,
                                        CONTROLLER_SCHEMA)
from soft_ilc_ros.qbmove.units import DEFAULT_MAX_STIFFNESS_TICKS, ticks_to_rad
from soft_ilc_ros.realtime import realtime_section
from soft_ilc_ros.recording.bag import bag_name, BagRecorder
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String
from std_srvs.srv import Trigger

#: Wait for the very first joint state (DDS discovery of a driver just started), s.
FIRST_STATE_WAIT = 3.0
#: Nice decrement of the controller process (see :func:`raise_priority`).
REALTIME_NICE = 10
#: Reader queue of joint_states (samples): short, so a late executor works on fresh states.
STATE_QUEUE_DEPTH = 5
JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
STRING_TYPE = 'std_msgs/msg/String'
WRENCH_TYPE = 'geometry_msgs/msg/WrenchStamped'
#: Largest stiffness input d of a qbmove (3000 ticks at resolution 1, rad): the drivers refuse
#: commands beyond it, so a controller configured beyond it is refused at start.
QBMOVE_D_MAX = ticks_to_rad(DEFAULT_MAX_STIFFNESS_TICKS)
#: Bytes per recorded message of a bag, an over-estimate for the free-space check.
BAG_BYTES_PER_MESSAGE = 400
#: Layout of ``~/iteration_metrics`` ``data`` (also its ``layout.dim[0].label``, '|'-joined).
ITERATION_METRICS = ('k', 'E', 'feedback_rms', 'max_abs_e', 'aborted')
#: Parameters that may change while the node runs (applied at the next trial), by attribute.
RUNTIME_PARAMETERS = {s.name: s.name for s in CONTROLLER_SCHEMA if not s.read_only}


# ============================================================================ pure helpers
def storage_path(storage_dir: str, fully_qualified_name: str) -> Path:
    """
    Directory of a controller's learner store: ``<storage_dir>/<namespace>/<node name>``.

    ``storage_dir`` must be absolute or start with ``~`` (expanded); a relative path would
    depend on the working directory of whoever starts the node and is refused.

    Raises
    ------
    ConfigError
        An empty or relative ``storage_dir``.

    """
    text = str(storage_dir).strip()
    if not text:
        raise ConfigError(f'{CONTROLLER_NODE}.storage_dir: must be a directory path, got '
                          f'{storage_dir!r}')
    root = Path(os.path.expanduser(text))
    if not root.is_absolute():
        raise ConfigError(f'{CONTROLLER_NODE}.storage_dir: must be an absolute path or start '
                          f'with ~, got {storage_dir!r} (relative to the working directory '
                          f'{os.getcwd()!r} it would be {str(Path.cwd() / root)!r})')
    parts = [p for p in fully_qualified_name.strip('/').split('/') if p]
    return root.joinpath(*parts)


def iteration_metrics(summary: dict) -> Float64MultiArray:
    """Return the ``~/iteration_metrics`` message of a trial summary (see ITERATION_METRICS)."""
    def number(key):
        value = summary.get(key)
        return math.nan if value is None else float(value)

    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label='|'.join(ITERATION_METRICS),
                                          size=len(ITERATION_METRICS),
                                          stride=len(ITERATION_METRICS))]
    msg.data = [number('k'), number('E'), number('feedback_rms'), number('max_abs_e'),
                1.0 if summary.get('aborted') else 0.0]
    return msg


def hold_command(motor_r, motor_d, last_r, q) -> np.ndarray:
    """
    Return the r that holds a joint where it is: the motors' equilibrium (theta1 + theta2)/2.

    ``motor_r`` is :func:`soft_ilc_ros.driver.core.hold_position` of the measured motors (the
    drivers' definition of hold).  Commanding the measured SHAFT position instead would move the
    motors of a loaded joint (its spring is deflected).  Without motor positions: the last
    command sent, else q.
    """
    for cand in (motor_r, last_r):
        if cand is not None and np.all(np.isfinite(cand)):
            return np.asarray(cand, float).copy()
    return np.asarray(q, float).copy()


@dataclass
class Sample:
    """Latest joint state of the controller's own joints."""

    stamp: float           # header stamp (s, ROS time); receive time if the message is unstamped
    received: float        # time.monotonic() at reception (local timeouts only)
    q: np.ndarray          # (J,) shaft positions
    qd: np.ndarray         # (J,) shaft velocities (nan if not published)
    motor_r: np.ndarray    # (J,) (theta1 + theta2)/2, nan if the motors are not published
    motor_d: np.ndarray    # (J,) (theta1 - theta2)/2


# ============================================================================ node
class ControllerNode(Node):
    """Per-joint ILC controller with its off-line updater (see module docstring)."""

    def __init__(self, node_name: str = CONTROLLER_NODE, **kwargs):
        super().__init__(node_name, **kwargs)
        flat = self._declare_parameters()
        self.cfg = ControllerConfig.from_params(flat)
        self.devices = list(self.cfg.joints)
        self.shaft_names = [joint_names(d).shaft for d in self.devices]
        self.command_names = [n for d in self.devices
                              for n in (joint_names(d).shaft, joint_names(d).stiffness)]
        self._command_encoder = JointStateEncoder(self.command_names)
        self._state_decoder = JointStateDecoder()
        self._motor_names = [(joint_names(d).motor_1, joint_names(d).motor_2)
                             for d in self.devices]
        self._check_stiffness_range()
        self.storage = storage_path(self.cfg.storage_dir, self.get_fully_qualified_name())
        store = LearnerStore(self.storage)
        try:
            store.lock()                    # before anything is read or cleaned
            self.learner = make_learner(self.cfg, store=store, on_damage='refuse')
        except OSError as exc:              # e.g. a new task on a full or read-only disk
            store.close()
            raise ConfigError(f'{self.get_name()}.storage_dir: cannot use the learner store '
                              f'{self.storage} ({exc.strerror or exc})') from exc
        except BaseException:
            store.close()
            raise
        if self.learner.store_error:
            self.get_logger().error(self.learner.store_error)
        self.reference = self.cfg.reference()
        self.d = self.learner.d
        self.dt = self.learner.dt
        self.engine: TrialEngine = make_engine(self.learner, self.cfg, self._now)
        # the trial thread wakes on each state the executor thread receives
        tighten_switch_interval(self.dt)
        self.bag_dir = Path(self.learner.store.task_dir) / 'bags'
        self.recorder = BagRecorder(self.bag_dir) if self.cfg.record else None

        # state shared between the executor threads and the trial thread
        self._lock = threading.Lock()
        self._new_sample = threading.Condition(self._lock)   # notified on every joint state
        self._seq = 0                                        # number of joint states received
        self._latest: Sample | None = None
        self._stamps = deque(maxlen=64)                      # recent driver stamps (its period)
        self._latencies = deque(maxlen=400)                  # receive time - stamp (s)
        self._inbox = deque(maxlen=4096)                     # (stamp, q) not yet taken by a trial
        self._identifying = False                            # ~/identify running
        self._ident_inbox = deque(maxlen=4096)               # (stamp, q, motor_r, motor_d)
        self._ident_recorder: BagRecorder | None = None
        self._name_cache: tuple | None = None
        self._busy = threading.Lock()              # held while a trial/learn/update/reset runs
        self._abort = threading.Event()
        self._activity = 'idle'
        self._last_summary: dict | None = None
        self._recording = False
        self._last_r: np.ndarray | None = None              # last r commanded
        # step_mode 'callback': the joint_states callback steps the engine of trial _driving
        self._step_mode = self.cfg.params.get('step_mode', 'thread')
        self._step_lock = threading.Lock()
        self._driving: int | None = None
        self._step_error: BaseException | None = None
        self._param_lock = threading.Lock()
        self._pending_params: dict = {}                      # accepted, applied at next trial
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        qos = QoSProfile(depth=10)
        self._cb_state = MutuallyExclusiveCallbackGroup()
        self._cb_srv = ReentrantCallbackGroup()
        self._cb_abort = MutuallyExclusiveCallbackGroup()
        self.pub_cmd = self.create_publisher(JointState, 'command', qos)
        self.pub_ref = self.create_publisher(JointState, '~/reference', qos)
        self.pub_ff = self.create_publisher(JointState, '~/feedforward', qos)
        self.pub_fb = self.create_publisher(JointState, '~/feedback', qos)
        # latched: a late subscriber (ros2 topic echo after a call) gets the last iteration
        self.pub_iter = self.create_publisher(
            String, '~/iteration',
            QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.pub_metrics = self.create_publisher(
            Float64MultiArray, '~/iteration_metrics',
            QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.sync: SyncGroup | None = None
        if self.cfg.sync_group:
            self._make_sync_group()
        # best effort (matches any driver) with a deep reader queue: a briefly stalled executor
        # still gets every stamped state of the trial
        state_qos = QoSProfile(depth=STATE_QUEUE_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT,
                               history=HistoryPolicy.KEEP_LAST)
        # executor 'events': the fast path (fast_path.py) serves joint_states on <name>_loop
        self._fast: FastPath | None = None
        self._side: SideWork | None = None
        if self.cfg.params.get('executor', 'single_threaded') == 'events':
            self._side = SideWork(name='ilc-side-publisher', on_error=self._on_side_error)
            self._fast = FastPath(self, JointState, self.resolve_topic_name('joint_states'),
                                  self._on_joint_states, state_qos, raw=True)
        else:
            self.create_subscription(JointState, 'joint_states', self._on_joint_states,
                                     state_qos, callback_group=self._cb_state, raw=True)
        # the simulated obstacles' contact wrench (sim_driver), recorded into the bags
        self._wrench_topic = self.resolve_topic_name('contact_wrench')
        self.create_subscription(WrenchStamped, 'contact_wrench', self._on_contact_wrench,
                                 state_qos, callback_group=self._cb_state)
        for name, cb in (('run_trial', self._srv_run_trial), ('update', self._srv_update),
                         ('learn', self._srv_learn), ('reset', self._srv_reset)):
            self.create_service(Trigger, '~/' + name, cb, callback_group=self._cb_srv)
        self.create_service(Trigger, '~/abort', self._srv_abort, callback_group=self._cb_abort)
        self.create_service(Trigger, '~/identify', self._srv_identify, callback_group=self._cb_srv)
        self.pub_ident = self.create_publisher(
            String, '~/identification',
            QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self._ident_topic = self.resolve_topic_name('~/identification')
        self.topic_names = {
            'joint_states': self.resolve_topic_name('joint_states'),
            'command': self.resolve_topic_name('command'),
            'reference': self.resolve_topic_name('~/reference'),
            'feedforward': self.resolve_topic_name('~/feedforward'),
            'feedback': self.resolve_topic_name('~/feedback'),
            'iteration': self.resolve_topic_name('~/iteration'),
        }
        self.get_logger().info(
            f'ILC controller for {self.devices}: {len(self.reference.t)} samples at '
            f'{self.cfg.control_rate:g} Hz, delta = {[round(x, 4) for x in self.learner.delta]}, '
            f'next iteration k = {self.learner.iteration}, storage {self.learner.store.task_dir}')

    # ---------------------------------------------------------------- set-up
    def _make_sync_group(self) -> None:
        """Join the sync group: its latched, reliable topic and the heartbeat timer."""
        self.sync = SyncGroup(self.cfg.sync_group, self.get_fully_qualified_name(),
                              self.cfg.sync_members, self.cfg.sync_timeout)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        topic = sync_topic(self.cfg.sync_group)
        self.pub_sync = self.create_publisher(String, topic, qos)
        self.create_subscription(String, topic, self._on_sync, qos)
        self.create_timer(HEARTBEAT, self._sync_heartbeat)
        self.get_logger().info(f'sync group {self.sync.group!r} on '
                               f'{self.resolve_topic_name(topic)}: members {self.sync.members}')

    def _declare_parameters(self) -> dict:
        """Declare every controller parameter with its descriptor; return the validated values."""
        given = getattr(self, '_parameter_overrides', {})     # rclpy has no public getter
        check_unknown(self.get_name(), sorted(given), CONTROLLER_SCHEMA)
        return declare_parameters(self, CONTROLLER_SCHEMA)

    def _check_stiffness_range(self) -> None:
        """Refuse a stiffness input beyond the qbmove's d_max (the driver would refuse it)."""
        if self.cfg.params.get('model.spring') != 'qbmove':
            return
        d = self.cfg.stiffness_samples(self.cfg.reference())
        if float(np.max(d)) > QBMOVE_D_MAX + 1e-9:
            n, j = np.unravel_index(int(np.argmax(d)), d.shape)
            raise ConfigError(f'{self.get_name()}.stiffness: d reaches {float(d[n, j]):.4g} rad '
                              f'({self.devices[j]}), beyond the qbmove d_max = '
                              f'{QBMOVE_D_MAX:.4f} rad; the driver would refuse every command')

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Check a run-time change against the schema; accepted ones apply at the next trial."""
        specs = {s.name: s for s in CONTROLLER_SCHEMA}
        accepted = {}
        for p in params:
            spec = specs.get(p.name)
            if spec is None:
                continue                               # ROS's own (use_sim_time, ...)
            if spec.read_only:
                return SetParametersResult(successful=False,
                                           reason=f'{p.name}: read-only (it defines the task)')
            try:
                accepted[p.name] = check_value(spec, plain_value(p.value),
                                               f'{self.get_name()}.', strict=True)
            except ConfigError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        with self._param_lock:
            self._pending_params.update(accepted)
        for p in params:
            if p.name == 'use_sim_time':        # _now() reads the system clock without it
                self._sim_time = bool(p.value)
        return SetParametersResult(successful=True,
                                   reason='accepted: takes effect at the next trial')

    def _apply_pending_parameters(self) -> dict:
        """Apply the run-time parameter changes accepted since the last trial (a safe point)."""
        with self._param_lock:
            pending, self._pending_params = self._pending_params, {}
        if not pending:
            return {}
        self.cfg = dataclasses.replace(
            self.cfg, **{RUNTIME_PARAMETERS[name]: v for name, v in pending.items()})
        if 'record' in pending:
            if self.cfg.record and self.recorder is None:
                self.recorder = BagRecorder(self.bag_dir)
            elif not self.cfg.record and self.recorder is not None:
                self.recorder.close()
                self.recorder = None
        self.engine = make_engine(self.learner, self.cfg, self._now)
        self.get_logger().info(f'parameters applied: {pending}')
        return pending

    # ---------------------------------------------------------------- joint states
    def _decode_state(self, data: bytes) -> JointStateView | None:
        """Read a serialized joint state (raw subscription); None (and a warning) if unreadable."""
        try:
            return self._state_decoder.decode(data)
        except CdrError as exc:
            try:
                if is_plain_cdr(data):         # read in full by the decoder: the bytes are bad
                    raise
                msg = deserialize_message(data, JointState)   # another encapsulation: rclpy's
            except Exception:  # noqa: BLE001 - whatever rclpy raises: the sample is dropped
                self.get_logger().warning(f'joint state dropped: {exc}',
                                          throttle_duration_sec=1.0)
                return None
        return JointStateView(msg.header.stamp.sec, msg.header.stamp.nanosec,
                              msg.header.frame_id, list(msg.name),
                              *(np.asarray(x, float) for x in (msg.position, msg.velocity,
                                                               msg.effort)))

    def _on_joint_states(self, data: bytes) -> None:
        # raw subscription: the bytes are decoded here (JointStateDecoder) and recorded as they
        # came; rclpy builds no message object on this path
        msg = self._decode_state(data)
        if msg is None:
            return
        names = msg.name
        cache = self._name_cache
        if cache is None or (cache[0] is not names and cache[0] != names):
            lookup = {n: i for i, n in enumerate(names)}
            if not all(n in lookup for n in self.shaft_names):
                return                         # a message without (all of) our joints
            shaft = np.array([lookup[n] for n in self.shaft_names], dtype=np.intp)
            motors = [(lookup.get(a), lookup.get(b)) for a, b in self._motor_names]
            if all(a is not None and b is not None for a, b in motors):
                motors = (np.array([a for a, _ in motors], dtype=np.intp),
                          np.array([b for _, b in motors], dtype=np.intp))
            else:
                motors = None
            cache = self._name_cache = (names, shaft, motors)
        _, shaft, motors = cache
        pos = msg.position
        if len(pos) != len(names):
            return
        q = pos[shaft]
        if not np.isfinite(q).all():
            return
        vel = msg.velocity
        qd = vel[shaft] if len(vel) == len(names) else np.full(len(shaft), np.nan)
        if motors is not None:
            th1, th2 = pos[motors[0]], pos[motors[1]]
            motor_r, motor_d = hold_position(th1, th2), 0.5 * (th1 - th2)
        else:
            motor_r = motor_d = np.full(len(shaft), np.nan)
        stamp = msg.stamp
        if stamp == 0.0:
            stamp = self._now()
        now = self._now()
        sample = Sample(stamp, time.monotonic(), q, qd, motor_r, motor_d)
        with self._lock:
            self._latest = sample
            if self._driving is None:
                self._inbox.append((stamp, q))
            if self._identifying:
                self._ident_inbox.append((stamp, q, motor_r, motor_d))
            self._stamps.append(stamp)
            self._latencies.append(now - stamp)
            self._seq += 1
            driving = self._driving is not None
            if not driving:               # step_mode callback: the trial thread is woken only
                self._new_sample.notify_all()   # when the trial ends (no GIL hand-off per state)
        if driving:
            self._step_in_callback(stamp, q)
        if self._recording and self._side is not None:      # fast path: after the command
            self._side.submit(self._record_job(self.recorder, 'joint_states', data,
                                               int(stamp * 1e9)))
        elif self._recording:
            self.recorder.write(self.topic_names['joint_states'], int(stamp * 1e9), data)
        elif self._identifying and self._ident_recorder is not None:
            self._ident_recorder.write(self.topic_names['joint_states'], int(stamp * 1e9), data)

    def _step_in_callback(self, stamp: float, q) -> None:
        """Step the engine on one state and publish its command (``step_mode: callback``)."""
        with self._step_lock:
            k = self._driving
            if k is None or self.engine.done:
                return
            try:
                cmd = self.engine.step(stamp, q)
                if cmd is not None:
                    self._send(k, cmd)
                if self.sync is not None:
                    self._sync_step(self.engine)
            except BaseException as exc:       # TrialAborted and errors: the trial thread raises
                self._step_error = exc
                self._driving = None
            finished = self._driving is None or self.engine.done
        if finished:
            with self._lock:
                self._new_sample.notify_all()

    def _now(self) -> float:
        """ROS time (s): the system clock (as rcl reads it) unless ``use_sim_time``."""
        if not self._sim_time:                 # RCL_ROS_TIME without override = system time
            return time.time()
        return self.get_clock().now().nanoseconds * 1e-9

    def latest(self) -> Sample | None:
        with self._lock:
            return self._latest

    def _fresh_sample(self) -> Sample:
        """Return the latest state, waiting up to ``state_timeout`` for a fresh one."""
        timeout = float(self.cfg.state_timeout)
        # never had a state: allow for DDS discovery of a driver that just started
        wait = timeout if self.latest() is not None else max(timeout, FIRST_STATE_WAIT)
        deadline = time.monotonic() + wait
        while True:
            if self._abort.is_set():
                raise TrialAborted('aborted by ~/abort')
            s = self.latest()
            if s is not None and time.monotonic() - s.received <= timeout:
                return s
            if time.monotonic() >= deadline:
                if s is None:
                    raise StateError(
                        f'no joint states for {self.shaft_names} on '
                        f'{self.topic_names["joint_states"]} within {wait:g} s '
                        f'(state_timeout = {timeout:g} s; the first state may take '
                        f'{FIRST_STATE_WAIT:g} s): is the driver running?')
                raise StateError(
                    f'joint states for {self.shaft_names} are stale: last one '
                    f'{time.monotonic() - s.received:.3f} s ago (state_timeout = {timeout:g} s)')
            time.sleep(0.005)

    # ---------------------------------------------------------------- messages
    def _joint_state(self, names, position, velocity=None, stamp=None) -> JointState:
        msg = JointState()
        msg.header.stamp = stamp if stamp is not None else self.get_clock().now().to_msg()
        msg.name = list(names)
        msg.position = [float(x) for x in position]
        if velocity is not None:
            msg.velocity = [float(x) for x in velocity]
        return msg

    def _publish(self, pub, topic_key: str, msg, t_ns: int | None = None) -> None:
        pub.publish(msg)
        if self._recording:
            if t_ns is None:
                t_ns = self.get_clock().now().nanoseconds
            self.recorder.write(self.topic_names[topic_key], t_ns, serialize_message(msg))

    def send_command(self, r, d, record: bool = True) -> None:
        """Publish r (shaft) and d (stiffness) for this controller's devices only."""
        pos = np.empty(2 * len(self.devices))
        pos[0::2], pos[1::2] = r, d
        self._last_r = np.array(r, float)
        msg = self._joint_state(self.command_names, pos)
        if record:
            self._publish(self.pub_cmd, 'command', msg)
        else:
            self.pub_cmd.publish(msg)

    def _hold_position(self) -> None:
        """Hold where the robot is: r = (theta1 + theta2)/2 of the motors, d as measured."""
        s = self.latest()
        if s is None:
            return
        r = hold_command(s.motor_r, None, self._last_r, s.q)
        d = s.motor_d if np.all(np.isfinite(s.motor_d)) else self.d[0]
        d = np.clip(d, 0.0, None)
        for _ in range(3):
            self.send_command(r, d, record=False)

    # ---------------------------------------------------------------- sync group
    def _on_sync(self, msg: String) -> None:
        self.sync.receive(decode_sync(msg.data), self._now())

    def _sync_publish(self) -> None:
        msg = String()
        msg.data = encode_sync(self.sync.message(self._now()))
        self.pub_sync.publish(msg)

    def _sync_heartbeat(self) -> None:
        if self.sync.active:
            self._sync_publish()

    def _sync_step(self, engine: TrialEngine) -> None:
        """After a step: announce ready, start at the group's T0, or abort for the group."""
        g = self.sync
        if engine.done or g.state not in ('joined', 'ready', 'started'):
            return
        if g.state == 'joined' and engine.waiting and engine.earliest_start is not None:
            g.ready(engine.earliest_start, self._now())
            self._sync_publish()
        decision = g.decide(self._now())
        if decision.action == 'abort':
            engine.abort(f'sync group {g.group!r}: {decision.reason}')
        elif decision.action == 'start' and engine.waiting:
            engine.start_at(decision.start)
            if not engine.done:
                g.started(decision.start)
                self._sync_publish()

    def _sync_commit(self, E: float) -> tuple[str, dict]:
        """After a completed trial: wait until every member is done; ``(abort reason, E)``."""
        g = self.sync
        g.finished(E, self._now())
        self._sync_publish()
        while True:
            decision = g.commit(self._now())
            if decision.action == 'commit':
                g.close()
                return '', decision.E
            if decision.action == 'abort':
                return f'sync group {g.group!r}: {decision.reason}', {}
            if self._abort.is_set():
                return 'aborted by ~/abort (waiting for the sync group)', {}
            time.sleep(0.01)

    def _sync_end(self, reason: str) -> None:
        """End this member's round as aborted (``reason``) and tell the group."""
        g = self.sync
        if g is None or not g.active:
            return
        g.aborted(reason)
        self._sync_publish()
        g.close()

    # ---------------------------------------------------------------- trial loop
    def driver_period(self) -> float:
        """Median spacing of the recent joint-state stamps (s); ``dt`` when unknown."""
        with self._lock:
            st = np.array(self._stamps)
        if len(st) < 3:
            return self.dt
        diffs = np.diff(np.sort(st))
        diffs = diffs[diffs > 0]
        return float(np.median(diffs)) if len(diffs) else self.dt

    def transport_latency(self) -> float:
        """Median joint-state latency (receive time - stamp, s), the command latency estimate."""
        with self._lock:
            lat = np.array(self._latencies)
        return float(np.clip(np.median(lat), 0.0, self.dt)) if len(lat) else 0.0

    def _next_states(self, inbox: deque | None = None) -> list:
        """
        Wait for joint states not yet taken; returns them ``[(stamp, q), ...]`` in order.

        ``inbox``: another queue of the joint_states callback (``~/identify``'s).  Raises
        TrialAborted on ~/abort or when none comes within ``state_timeout`` (a local timeout on
        the monotonic clock).
        """
        timeout = float(self.cfg.state_timeout)
        inbox = self._inbox if inbox is None else inbox
        with self._new_sample:
            deadline = time.monotonic() + timeout
            while not inbox:
                if self._abort.is_set():
                    raise TrialAborted('aborted by ~/abort')
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    age = time.monotonic() - self._latest.received if self._latest else math.inf
                    raise TrialAborted(stale_reason(age, timeout))
                self._new_sample.wait(min(remaining, 0.05))
            if self._abort.is_set():
                raise TrialAborted('aborted by ~/abort')
            states = list(inbox)
            inbox.clear()
        return states

    @staticmethod
    def _stamp_msg(t: float):
        sec = math.floor(t)
        return Time(sec=int(sec), nanosec=min(int(round((t - sec) * 1e9)), 999_999_999))

    def _drive(self, k: int) -> None:
        """Feed the joint states to the engine and publish its commands until the trial ends."""
        try:
            self._drive_steps(k)
        finally:
            if self._side is not None:           # everything of the trial is out (and recorded)
                self._side.flush()

    def _drive_steps(self, k: int) -> None:
        if self._step_mode == 'callback':
            self._drive_in_callback(k)
            return
        engine = self.engine
        # realtime_priority: SCHED_FIFO for the stepping only (the update runs at normal)
        with realtime_section(int(self.cfg.params.get('realtime_priority', 0))) as rt:
            if rt.requested and not rt.ok:
                self.get_logger().warning(rt.text(), throttle_duration_sec=3600.0)
            while not engine.done:
                states = self._next_states()
                for stamp, q in states[:-1]:      # superseded before they could be processed
                    engine.record(stamp, q)
                cmd = engine.step(*states[-1])
                if cmd is not None:
                    self._send(k, cmd)
                if self.sync is not None:
                    self._sync_step(engine)

    def _drive_in_callback(self, k: int) -> None:
        """
        Let the joint_states callback step the engine; wait until the trial ends.

        Raises what a step raised (TrialAborted included), TrialAborted on ~/abort or when no
        joint state comes within ``state_timeout`` (a local timeout on the monotonic clock).
        """
        timeout = float(self.cfg.state_timeout)
        with self._step_lock:
            self._step_error = None
            self._driving = k
        try:
            with self._new_sample:
                while True:
                    if self._step_error is not None:
                        raise self._step_error
                    if self.engine.done:
                        return                  # the finally waits for that step's publishing
                    if self._abort.is_set():
                        raise TrialAborted('aborted by ~/abort')
                    age = time.monotonic() - self._latest.received
                    if age > timeout:
                        raise TrialAborted(stale_reason(age, timeout))
                    self._new_sample.wait(min(timeout - age, 0.05))
        finally:
            with self._step_lock:
                self._driving = None

    def _record_job(self, recorder, topic_key: str, msg, t_ns: int):
        """Return a side-work job writing ``msg`` into the bag of ``recorder``."""
        topic = self.topic_names[topic_key]
        if isinstance(msg, bytes):                 # already serialized (as received / sent)
            return lambda: recorder.write(topic, t_ns, msg)
        return lambda: recorder.write(topic, t_ns, serialize_message(msg))

    def _on_side_error(self, exc: BaseException) -> None:
        self.get_logger().error(f'side publishing failed: {exc!r}', throttle_duration_sec=1.0)

    def _send_fast(self, k: int, cmd: Command) -> None:
        """
        Publish a command of the engine at once; queue the rest for the side thread (fast path).

        The values the side thread publishes (reference, feedforward, feedback of each grid
        sample) are copied here, so they are those a :meth:`_send` would have published.
        """
        # serialized without a message object (JointStateEncoder): the same bytes on the wire
        pos = np.empty(2 * len(cmd.r))
        pos[0::2], pos[1::2] = cmd.r, cmd.d
        stamp = self._stamp_msg(cmd.stamp)
        msg = self._command_encoder.encode(stamp.sec, stamp.nanosec, pos)
        self._last_r = np.array(cmd.r, float)
        if not cmd.samples:
            self.pub_cmd.publish(msg)
            self._activity = f'{"homing" if cmd.phase == "homing" else "settling"} (trial {k})'
            return
        for _ in cmd.samples:                   # one command per grid sample, as _send
            self.pub_cmd.publish(msg)
        if not self._recording and cmd.samples.start == 0:
            self._activity = f'trial {k}'
            self._recording = self.recorder is not None
        engine, samples = self.engine, cmd.samples
        T0 = engine.T0
        ff = engine.r_ff[samples.start:samples.stop].copy()
        fb = engine.feedback[samples.start:samples.stop].copy()
        recorder = self.recorder if self._recording else None
        self._side.submit(lambda: self._publish_side(msg, samples, T0, ff, fb, recorder))

    def _publish_side(self, cmd_msg, samples: range, T0: float, ff, fb, recorder) -> None:
        """Side thread: reference, feedforward, feedback of ``samples``; the bag records."""
        t_ns = self.get_clock().now().nanoseconds
        ref = self.reference
        out = []
        for i, idx in enumerate(samples):
            st = self._stamp_msg(T0 + ref.t[idx])
            out += [('command', self.pub_cmd, cmd_msg),
                    ('reference', self.pub_ref,
                     self._joint_state(self.shaft_names, ref.q[idx], ref.qd[idx], st)),
                    ('feedforward', self.pub_ff, self._joint_state(self.shaft_names, ff[i],
                                                                   stamp=st)),
                    ('feedback', self.pub_fb, self._joint_state(self.shaft_names, fb[i],
                                                                stamp=st))]
        for key, pub, msg in out:
            if pub is not self.pub_cmd:          # the command went out on the fast path
                publish_off_loop(pub, msg)
            if recorder is not None:             # the command: already its serialized bytes
                recorder.write(self.topic_names[key], t_ns,
                               msg if isinstance(msg, bytes) else serialize_message(msg))

    def _send(self, k: int, cmd: Command) -> None:
        """Publish a command of the engine; in the trial also reference, feedforward, feedback."""
        if self._side is not None:
            self._send_fast(k, cmd)
            return
        pos = np.empty(2 * len(self.devices))
        pos[0::2], pos[1::2] = cmd.r, cmd.d
        self._last_r = np.array(cmd.r, float)
        msg = self._joint_state(self.command_names, pos, stamp=self._stamp_msg(cmd.stamp))
        if not cmd.samples:
            self._activity = f'{"homing" if cmd.phase == "homing" else "settling"} (trial {k})'
            self.pub_cmd.publish(msg)
            return
        if not self._recording and cmd.samples.start == 0:
            self._activity = f'trial {k}'
            self._recording = self.recorder is not None
        t_ns = self.get_clock().now().nanoseconds
        ref, engine = self.reference, self.engine
        # one command per grid sample (a late state covering several samples repeats it)
        for idx in cmd.samples:
            self._publish(self.pub_cmd, 'command', msg, t_ns)
            st = self._stamp_msg(engine.T0 + ref.t[idx])
            self._publish(self.pub_ref, 'reference',
                          self._joint_state(self.shaft_names, ref.q[idx], ref.qd[idx], st))
            self._publish(self.pub_ff, 'feedforward',
                          self._joint_state(self.shaft_names, engine.r_ff[idx], stamp=st))
            self._publish(self.pub_fb, 'feedback',
                          self._joint_state(self.shaft_names, engine.feedback[idx], stamp=st))

    def _on_contact_wrench(self, msg: WrenchStamped) -> None:
        if self._recording:
            t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            self.recorder.write(self._wrench_topic, int((t or self._now()) * 1e9),
                                serialize_message(msg))

    # ---------------------------------------------------------------- trial / update
    def _start_bag(self, k: int):
        if self.recorder is None:
            return None
        name = (bag_name(k) + time.strftime('_%Y%m%d-%H%M%S')
                + f'_{int(time.time() * 1e6) % 1000000:06d}')
        topics = {self.topic_names[key]: (STRING_TYPE if key == 'iteration' else JOINT_STATE_TYPE)
                  for key in self.topic_names}
        topics[self._wrench_topic] = WRENCH_TYPE
        custom = {'iteration': str(k), 'node': self.get_name(), 'joints': ','.join(self.devices)}
        path = self.recorder.start_bag(name, topics, custom=custom)
        self._recording = True
        return path

    def _finish_bag(self, aborted: bool):
        if self.recorder is None:
            return None
        self._recording = False
        path = self.recorder.finish_bag()
        if aborted:            # a finished, readable bag, marked aborted by its name
            target = path.with_name(path.name + '_aborted')
            os.rename(path, target)
            path = target
        return path

    def _publish_summary(self, summary: dict) -> None:
        msg = String()
        msg.data = json.dumps(summary)
        self._publish(self.pub_iter, 'iteration', msg)
        self.pub_metrics.publish(iteration_metrics(summary))

    def _preflight(self) -> None:
        """Refuse a trial before homing when it could not be recorded or learned from."""
        if self.learner.store_error:
            raise StateError(self.learner.store_error)
        problem = self.learner.check_feedforward(self.learner.feedforward(),
                                                 f'r_ff^{self.learner.iteration}')
        if problem:
            raise StateError(f'trial {self.learner.iteration} refused before homing: {problem}')
        N, J = self.learner.n_samples, self.learner.n_joints
        need = 16 * N * J * 8 + 4096                          # iteration file + index
        dirs = [self.learner.store.task_dir]
        if self.recorder is not None:
            n_msgs = (self.engine.n_pre + N) * 6              # command, states, ref, ff, fb
            need += n_msgs * (BAG_BYTES_PER_MESSAGE + 32 * J)
            dirs.append(self.bag_dir)
        self.learner.store.check_writable(need, *dirs)

    def execute_trial(self) -> dict:
        """Home, settle and run trial k in the engine, close and record it; return the summary."""
        applied = self._apply_pending_parameters()
        k = self.learner.iteration
        if self.sync is not None:                 # the group starts trial k together
            self.sync.join(k, self._now())
            self._sync_publish()
        if self._abort.is_set():
            raise TrialAborted('aborted by ~/abort')
        self._preflight()                         # before homing: the robot does not move
        s = self._fresh_sample()                  # fails clearly without a driver
        r_start = s.motor_r if np.all(np.isfinite(s.motor_r)) else s.q
        d_start = (np.clip(s.motor_d, 0.0, None) if np.all(np.isfinite(s.motor_d))
                   else self.d[0])
        path = self._start_bag(k)
        self._recording = False                   # switched on at grid sample 0
        with self._lock:
            self._inbox.clear()                   # the trial starts with the next state
        self.engine.begin(r_start=r_start, d_start=d_start, latency=self.transport_latency(),
                          driver_period=self.driver_period(),
                          wait_for_start=self.sync is not None)
        try:
            self._drive(k)
        except TrialAborted as exc:
            self.engine.abort(str(exc))
        except BaseException:
            self._recording = False
            self.engine.abort('controller error')
            self.engine.finish()
            self._hold_position()
            raise
        outcome = self.engine.finish()
        group_E = {}
        if self.sync is not None:                 # learn only from a trial the group completed
            why = outcome.reason
            if not why:
                why, group_E = self._sync_commit(outcome.result.E)
                if why:
                    self.learner.discard_trial()
                    outcome = dataclasses.replace(outcome, reason=why)
            self._sync_end(why)
        aborted = outcome.aborted
        if aborted:
            self._hold_position()                 # an aborted trial is never learned from
        result = outcome.result
        summary = {'k': k, 'aborted': aborted, 'reason': outcome.reason, 'node': self.get_name(),
                   'joints': self.devices, 'delta': list(self.learner.delta),
                   'E': None, 'feedback_rms': None, 'max_abs_e': None, 'timing': outcome.timing}
        if not aborted:
            summary.update(E=result.E, feedback_rms=result.feedback_rms,
                           max_abs_e=result.max_abs_e, per_joint=result.per_joint)
        if path is not None:
            summary['bag'] = str(path) + ('_aborted' if aborted else '')
        if applied:
            summary['parameters_applied'] = applied
        if self.sync is not None:
            summary['sync'] = {'group': self.sync.group, 'members': self.sync.members,
                               'start': self.sync.start, 'E': group_E}
        self._recording = self.recorder is not None and path is not None
        self._publish_summary(summary)
        self._finish_bag(aborted)
        self._last_summary = summary
        if aborted:   # (rclpy forbids one call site logging at two severities)
            self.get_logger().warning(f'trial {k}: ABORTED ({outcome.reason})')
        else:
            self.get_logger().info(f'trial {k}: E = {summary["E"]:.5f} rad, '
                                   f'feedback rms = {summary["feedback_rms"]:.5f} rad')
        return summary

    def execute_identify(self) -> dict:
        """
        Run the identification experiment, fit, record its bag, write the params overlay.

        The engine (:func:`~soft_ilc_ros.ilc.identification_engine.make_identification_engine`)
        homes and settles like a trial (on a scratch learner: the learning is untouched), then
        steps each joint's r while the others hold.  The bag (``joint_states``, ``command``,
        ``~/identification``) goes to ``<storage>/identification/``; the overlay
        ``<storage>/identified.yaml`` is written atomically only after a successful fit.
        """
        self._apply_pending_parameters()
        if self._abort.is_set():
            raise TrialAborted('aborted by ~/abort')
        s = self._fresh_sample()
        if not (np.all(np.isfinite(s.motor_r)) and np.all(np.isfinite(s.motor_d))):
            raise StateError(f'~/identify needs the motor positions of {self.devices} in '
                             f'{self.topic_names["joint_states"]} (joints *_motor_1_joint, '
                             '*_motor_2_joint)')
        engine = make_identification_engine(self.cfg, self._now)
        bag_dir = self.storage / 'identification'
        self.learner.store.check_writable(1 << 20, self.storage)
        if self._ident_recorder is None:
            self._ident_recorder = BagRecorder(bag_dir)
        rec = self._ident_recorder
        name = ('identification' + time.strftime('_%Y%m%d-%H%M%S')
                + f'_{int(time.time() * 1e6) % 1000000:06d}')
        topics = {self.topic_names['joint_states']: JOINT_STATE_TYPE,
                  self.topic_names['command']: JOINT_STATE_TYPE, self._ident_topic: STRING_TYPE}
        path = rec.start_bag(name, topics, custom={'kind': 'identification',
                                                   'node': self.get_name(),
                                                   'joints': ','.join(self.devices)})
        with self._lock:
            self._ident_inbox.clear()
            self._identifying = True
        t_start = time.monotonic()
        engine.begin(r_start=s.motor_r, d_start=np.clip(s.motor_d, 0.0, None),
                     latency=self.transport_latency(), driver_period=self.driver_period())
        self._activity = 'identify'
        try:
            while not engine.done:
                try:
                    states = self._next_states(self._ident_inbox)
                except TrialAborted as exc:
                    engine.abort(str(exc))
                    break
                for st in states[:-1]:
                    engine.record_state(*st)
                cmd = engine.step(*states[-1])
                if cmd is not None:
                    pos = np.empty(2 * len(self.devices))
                    pos[0::2], pos[1::2] = cmd.r, cmd.d
                    self._last_r = np.array(cmd.r, float)
                    msg = self._joint_state(self.command_names, pos,
                                            stamp=self._stamp_msg(cmd.stamp))
                    self.pub_cmd.publish(msg)
                    rec.write(self.topic_names['command'], self.get_clock().now().nanoseconds,
                              serialize_message(msg))
            outcome = engine.finish()
        finally:
            with self._lock:
                self._identifying = False
        if outcome.aborted:
            self._hold_position()
        reply = outcome.to_dict()
        reply.update(node=self.get_name(), duration=round(time.monotonic() - t_start, 3))
        msg = String()
        msg.data = json.dumps(reply)
        self.pub_ident.publish(msg)
        rec.write(self._ident_topic, self.get_clock().now().nanoseconds, serialize_message(msg))
        path = rec.finish_bag()
        if outcome.aborted:
            target = path.with_name(path.name + '_aborted')
            os.rename(path, target)
            path = target
        reply['bag'] = str(path)
        if not outcome.aborted:
            overlay = self.storage / 'identified.yaml'
            atomic_write_text(overlay, overlay_yaml(
                self.get_name(), outcome.joints,
                source=f'~/identify of {self.get_fully_qualified_name()}, '
                       f'{time.strftime("%Y-%m-%d %H:%M:%S")}, bag {path}'))
            reply['overlay'] = str(overlay)
            self.get_logger().info(
                f'identified {self.devices}: I = '
                f'{[round(j.inertia, 6) for j in outcome.joints]}, beta = '
                f'{[round(j.damping, 5) for j in outcome.joints]}, Delta = '
                f'{[round(j.load_torque, 4) for j in outcome.joints]}; overlay {overlay}')
        else:
            self.get_logger().warning(f'identification ABORTED ({outcome.reason})')
        return reply

    def execute_update(self) -> dict:
        """Off-line update from the pending trial; persisted atomically by the learner's store."""
        info = self.learner.update()
        info = {key: (float(v) if isinstance(v, (float, np.floating)) else v)
                for key, v in info.items()}
        info['next_iteration'] = self.learner.iteration
        return info

    # ---------------------------------------------------------------- service plumbing
    async def _exclusive(self, response, what: str, job):
        """
        Run ``job`` in a dedicated thread unless another job is running; fill the Trigger reply.

        A coroutine: the executor thread is free while the job runs (the node spins in ONE
        thread, so the joint states are handled with the least latency), and resumes it when
        the job thread completes the future.
        """
        if not self._busy.acquire(blocking=False):
            response.success = False
            response.message = json.dumps({'error': f'busy: {self._activity} is running; '
                                                    f'{what} refused (call ~/abort to stop it)'})
            return response
        box = {}

        def work():
            try:
                box['result'] = job()
            except SoftIlcError as exc:
                box['error'] = str(exc)
            except Exception as exc:   # report, never crash the node
                self.get_logger().error(f'{what} failed: {exc!r}')
                box['error'] = f'{what} failed: {type(exc).__name__}: {exc}'

        done = Future(executor=self.executor)
        # completing it from the thread wakes the executor
        done.add_done_callback(lambda _f: None)

        def run():
            try:
                work()
            finally:
                self._activity = 'idle'
                self._busy.release()
                done.set_result(True)

        self._activity = what
        self._abort.clear()                       # an abort from now on stops this job
        threading.Thread(target=run, name=f'ilc-{what}', daemon=True).start()
        await done
        if 'error' in box:
            response.success = False
            response.message = json.dumps({'error': box['error'], 'k': self.learner.iteration})
        else:
            result = box['result']
            response.success = not result.get('aborted', False)
            response.message = json.dumps(result)
        return response

    def _aborted_between(self, what: str) -> str:
        """Abort reason when ~/abort came after a trial ended (it is then not updated)."""
        self._hold_position()
        return (f'aborted by ~/abort after {what}; not updated (~/update learns from it, '
                '~/run_trial discards it)')

    def _run_trial_or_abort(self) -> dict:
        try:
            return self.execute_trial()
        except BaseException as exc:              # refused or failed: the group aborts too
            self._sync_end(f'{self.get_fully_qualified_name()}: {exc}')
            if not isinstance(exc, TrialAborted):
                raise
            return {'k': self.learner.iteration, 'aborted': True, 'reason': str(exc),
                    'node': self.get_name(), 'joints': self.devices, 'E': None}

    def _trial_job(self):
        summary = self._run_trial_or_abort()
        if self.cfg.auto_update and not summary['aborted']:
            if self._abort.is_set():
                summary.update(aborted=True,
                               reason=self._aborted_between(f'trial {summary["k"]}'))
            else:
                summary['update'] = self.execute_update()
        return summary

    def _learn_job(self):
        iterations = []
        stop = 'max_iterations'
        while self.learner.iteration <= self.cfg.max_iterations:
            summary = self._run_trial_or_abort()
            iterations.append({k: summary.get(k)
                               for k in ('k', 'E', 'feedback_rms', 'max_abs_e', 'bag')})
            if not summary['aborted'] and self._abort.is_set():
                summary.update(aborted=True,
                               reason=self._aborted_between(f'trial {summary["k"]}'))
            if summary['aborted']:
                return {'aborted': True, 'reason': summary['reason'], 'iterations': iterations,
                        'k': self.learner.iteration}
            self.execute_update()
            self._apply_pending_parameters()     # max_iterations / error_threshold of now
            # a sync group stops together: on the largest E(k) of its members
            E_stop = max([summary['E']] + list(summary.get('sync', {}).get('E', {}).values()))
            if E_stop < self.cfg.error_threshold:
                stop = 'error_threshold'
                break
        return {'stopped_by': stop, 'iterations': iterations,
                'next_iteration': self.learner.iteration,
                'E': iterations[-1]['E'] if iterations else None}

    async def _srv_run_trial(self, request, response):
        return await self._exclusive(response, 'run_trial', self._trial_job)

    async def _srv_learn(self, request, response):
        return await self._exclusive(response, 'learn', self._learn_job)

    async def _srv_identify(self, request, response):
        return await self._exclusive(response, 'identify', self.execute_identify)

    async def _srv_update(self, request, response):
        return await self._exclusive(response, 'update', self.execute_update)

    async def _srv_reset(self, request, response):
        def job():
            aside = self.learner.reset()
            return {'next_iteration': self.learner.iteration,
                    'previous_learning_kept': str(aside) if aside else None,
                    'recordings_kept': str(aside / 'bags') if aside else str(self.bag_dir)}
        return await self._exclusive(response, 'reset', job)

    def _srv_abort(self, request, response):
        if not self._busy.locked():
            response.success = False
            response.message = json.dumps({'error': 'nothing to abort: no trial is running'})
            return response
        self._abort.set()
        response.success = True
        response.message = json.dumps({'aborted': self._activity})
        return response

    def destroy_node(self):
        """Stop any job, close the recorder and release the store's lock."""
        self._abort.set()
        for part in (getattr(self, '_fast', None), getattr(self, '_side', None)):
            if part is not None:
                part.close()
        if self.recorder is not None:
            self.recorder.close()
        if self._ident_recorder is not None:
            self._ident_recorder.close()
        store = getattr(getattr(self, 'learner', None), 'store', None)
        if store is not None:
            store.close()
        return super().destroy_node()


def main(args=None) -> int:
    """Run the console script ``controller --ros-args --params-file FILE [-p name:=value]``."""
    raise_priority(REALTIME_NICE)   # before rclpy.init: the executor and DDS threads inherit it
    return run_node(ControllerNode, args=args,
                    executor_factory=SingleThreadedExecutor)


if __name__ == '__main__':
    raise SystemExit(main())
