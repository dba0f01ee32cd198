"""ROS 2 node of the decentralized ILC controller (Angelini et al. 2018, Algorithm 1).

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
    ``~/reset``      back to r0 (recordings are kept).
    ``~/abort``      stop the running trial and hold the current position.
Topics
    ``command`` (out), ``joint_states`` (in), ``~/reference``, ``~/feedforward``,
    ``~/feedback`` (JointState), ``~/iteration`` (std_msgs/String, JSON summary).

Time alignment (what makes learning over ROS match the off-line runner)
    * The trial grid is clocked by the DRIVER's stamped joint states: the state stamped S is
      grid sample j = round((S - T0)/dt); each sample is processed as soon as it arrives, in a
      dedicated trial thread, so scheduling jitter of this process does not shift the grid.
    * The driver applies a command at its first cycle after the command arrives, i.e. >= one
      sample after the state it was computed from.  The law computes the command for the sample
      it will act on, a = j + lead (r_ff^k(a) + K_on(a) e, state predicted ``lead`` samples
      ahead): the delay-compensated ILC update.  Without it r_ff is applied late every trial
      and the update r^k + K_off e^k diverges (the bug measured before: E 0.154, 0.171, 0.319).
    * r^k stored for the update is the r ACTUALLY in effect on each grid interval, rebuilt from
      the publish times of the commands and the driver's cycle stamps (late commands included);
      q^k is the stamped positions interpolated onto T0 + t.
    * Settling (t_a) is closed loop at qhat(0) so every trial starts at rest at qhat(0).
    * The node spins in ONE thread (services are coroutines whose jobs run in threads):
      rclpy's MultiThreadedExecutor delayed joint states by ~15 ms (p50) and dropped samples.
      The process lowers its nice value when permitted (:func:`raise_priority`).
    The reply JSON has ``timing``: mean lead, transport latency, measured delay (p50/max) and
    the number of samples whose command acted at another sample than predicted.
A trial with a gap in the stamped states longer than ``MAX_GAP_SAMPLES`` control periods
(or ``state_timeout``), a stale state (``state_timeout``) or an error above ``abort_error`` is
aborted, the position is held, the bag is kept (named ``*_aborted``) and the trial is not
learned from.
"""
from __future__ import annotations

import array
import json
import math
import os
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import rclpy
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from builtin_interfaces.msg import Time
from rclpy.executors import SingleThreadedExecutor
from rclpy.task import Future
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from soft_ilc_ros import params as P
from soft_ilc_ros.driver.core import joint_names
from soft_ilc_ros.errors import SoftIlcError, StateError
from soft_ilc_ros.ilc.filters import MAX_PREDICTION, predict_state
from soft_ilc_ros.nodes.ros_common import (descriptor_from_param_spec, raise_priority, run_node,
                                          tighten_switch_interval)
from soft_ilc_ros.recording.bag import BagRecorder, bag_name

#: A trial whose stamped joint states have a gap longer than this many control periods is aborted.
MAX_GAP_SAMPLES = 50
#: Largest feed-forward lead (grid samples) used to compensate the command delay.
MAX_ADVANCE = 4
#: Wait for the very first joint state (DDS discovery of a driver just started), s.
FIRST_STATE_WAIT = 3.0
#: Nice decrement of the controller process (see :func:`raise_priority`).
REALTIME_NICE = 10
#: Reader queue of joint_states (samples): short, so a late executor works on fresh states.
STATE_QUEUE_DEPTH = 5
#: Services that change the learner / move the robot (mutually exclusive, never queued).
JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
STRING_TYPE = 'std_msgs/msg/String'


# ============================================================================ pure helpers
@dataclass
class Sample:
    """Latest joint state of the controller's own joints."""

    stamp: float           # header stamp (s, ROS time); receive time if the message is unstamped
    received: float        # time.monotonic() at reception
    q: np.ndarray          # (J,) shaft positions
    qd: np.ndarray         # (J,) shaft velocities (nan if not published)
    motor_r: np.ndarray    # (J,) (theta1 + theta2)/2, nan if the motors are not published
    motor_d: np.ndarray    # (J,) (theta1 - theta2)/2


class StampedBuffer:
    """Preallocated ring of stamped position samples recorded during one trial."""

    def __init__(self, n_joints: int, capacity: int = 1024):
        self.n_joints = int(n_joints)
        self._t = np.empty(capacity)
        self._q = np.empty((capacity, self.n_joints))
        self.size = 0
        self.active = False

    def start(self, capacity: int) -> None:
        """Empty the buffer (reusing memory when large enough) and start collecting."""
        if capacity > self._t.shape[0]:
            self._t = np.empty(capacity)
            self._q = np.empty((capacity, self.n_joints))
        self.size = 0
        self.active = True

    def append(self, stamp: float, q: np.ndarray) -> None:
        if not self.active:
            return
        if self.size == self._t.shape[0]:            # grow (rare: driver faster than planned)
            self._t = np.concatenate([self._t, np.empty_like(self._t)])
            self._q = np.concatenate([self._q, np.empty_like(self._q)])
        self._t[self.size] = stamp
        self._q[self.size] = q
        self.size += 1

    @property
    def last_stamp(self) -> float:
        return float(self._t[self.size - 1]) if self.size else -math.inf

    def resample(self, t_abs: np.ndarray):
        """Positions linearly interpolated at the stamps ``t_abs`` (N,).

        Returns
        -------
        q : ndarray (N, J)
        max_gap : float
            Largest spacing of the stamped samples over the span of ``t_abs`` (including the
            distance from the grid ends to the nearest sample), s.
        """
        if self.size < 2:
            return None, math.inf
        t = self._t[:self.size]
        order = np.argsort(t, kind='stable')
        t = t[order]
        q = self._q[:self.size][order]
        lo = max(int(np.searchsorted(t, t_abs[0], 'right')) - 1, 0)
        hi = min(int(np.searchsorted(t, t_abs[-1], 'left')) + 1, len(t))
        span = t[lo:hi]
        gaps = [float(np.max(np.diff(span))) if len(span) > 1 else math.inf,
                max(0.0, float(span[0] - t_abs[0])) if len(span) else math.inf,
                max(0.0, float(t_abs[-1] - span[-1])) if len(span) else math.inf]
        #: where the largest gap starts, relative to t_abs[0] (s)
        self.gap_at = (float(span[int(np.argmax(np.diff(span)))] - t_abs[0]) if len(span) > 1
                       and gaps[0] >= max(gaps) else (0.0 if gaps[1] >= gaps[2] else float(t_abs[-1] - t_abs[0])))
        q_grid = np.empty((len(t_abs), self.n_joints))
        for j in range(self.n_joints):
            q_grid[:, j] = np.interp(t_abs, t, q[:, j])
        return q_grid, max(gaps)


class CommandLog:
    """Published commands of one trial with their publish times, to rebuild the r actually applied.

    The driver applies, at each of its cycles (stamp ``S_m``: it measures, stamps, then takes the
    latest command received), the last command that reached it; that command acts on the robot
    until the next cycle.  :meth:`applied` replays this: command ``i`` (published at ``p_i``)
    reached the driver at ``p_i + latency``.
    """

    def __init__(self, n_joints: int, capacity: int = 1024):
        self.n_joints = int(n_joints)
        self._p = np.empty(capacity)
        self._a = np.empty(capacity, dtype=np.int64)
        self._r = np.empty((capacity, self.n_joints))
        self.size = 0

    def start(self, capacity: int, r_hold) -> None:
        """Empty the log; seed it with the command held before the first one (``r_hold`` (J,))."""
        if capacity + 1 > self._p.shape[0]:
            self._p = np.empty(capacity + 1)
            self._a = np.empty(capacity + 1, dtype=np.int64)
            self._r = np.empty((capacity + 1, self.n_joints))
        self.size = 0
        self.append(-math.inf, -(1 << 50), r_hold)

    def append(self, t_pub: float, source: int, r) -> None:
        """Log command ``r`` (J,) published at ROS time ``t_pub``, computed from grid sample ``source``."""
        if self.size == self._p.shape[0]:
            self._p = np.concatenate([self._p, np.empty_like(self._p)])
            self._a = np.concatenate([self._a, np.empty_like(self._a)])
            self._r = np.concatenate([self._r, np.empty_like(self._r)])
        self._p[self.size], self._a[self.size], self._r[self.size] = t_pub, source, r
        self.size += 1

    def applied(self, cycle_stamps, t_query, latency: float):
        """The command in effect at each time ``t_query`` (N,).

        Parameters
        ----------
        cycle_stamps : ndarray (M,)
            Stamps of the driver cycles (its joint-state stamps).
        t_query : ndarray (N,)
            Query times (ROS time, s).
        latency : float
            Command transport delay controller -> driver (s).

        Returns
        -------
        r : ndarray (N, J)
            Applied command.
        source : ndarray (N,) of int
            Grid sample each applied command was computed from (-2**50: the command held before
            the first logged one).
        """
        p = np.maximum.accumulate(self._p[:self.size]) + latency
        cyc = np.sort(np.asarray(cycle_stamps, float))
        at_cycle = np.searchsorted(p, cyc, 'right') - 1              # last command arrived by S_m
        m = np.searchsorted(cyc, np.asarray(t_query, float), 'right') - 1   # cycle in effect at t
        idx = np.where(m >= 0, at_cycle[np.clip(m, 0, None)] if len(cyc) else 0, 0)
        idx = np.clip(idx, 0, None)
        return self._r[idx].copy(), self._a[idx].copy()


def minimum_jerk_blend(s: float) -> float:
    """Minimum-jerk blend 10 s^3 - 15 s^4 + 6 s^5 of s in [0, 1] (zero velocity/acceleration at the ends)."""
    s = min(max(s, 0.0), 1.0)
    return s ** 3 * (10.0 - 15.0 * s + 6.0 * s * s)


class TrialAborted(SoftIlcError):
    """The running trial was aborted (abort service, stale states, gap, excessive error)."""


# ============================================================================ node
class ControllerNode(Node):
    """Per-joint ILC controller with its off-line updater (see module docstring)."""

    def __init__(self, node_name: str = P.CONTROLLER_NODE, **kwargs):
        super().__init__(node_name, **kwargs)
        flat = self._declare_parameters()
        self.cfg = P.ControllerConfig.from_params(flat)          # shared validation (params.py)
        self.devices = list(self.cfg.joints)
        J = len(self.devices)
        self.shaft_names = [joint_names(d).shaft for d in self.devices]
        self.command_names = [n for d in self.devices
                              for n in (joint_names(d).shaft, joint_names(d).stiffness)]
        self._motor_names = [(joint_names(d).motor_1, joint_names(d).motor_2) for d in self.devices]
        self.storage = Path(os.path.expanduser(self.cfg.storage_dir)) / self.get_name()
        self.learner = self._build_learner()
        self.reference = self.cfg.reference()
        self.d = np.asarray(self.cfg.stiffness_samples(), float).reshape(len(self.reference.t), J)
        self.dt = 1.0 / float(self.cfg.control_rate)
        self.gap_limit = min(MAX_GAP_SAMPLES * self.dt, float(self.cfg.state_timeout))
        tighten_switch_interval(self.dt)   # the trial thread wakes on each state the executor thread receives
        self.bag_dir = Path(self.learner.store.task_dir) / 'bags'
        self.recorder = BagRecorder(self.bag_dir) if self.cfg.record else None

        # state shared between the executor threads and the trial thread
        self._lock = threading.Lock()
        self._new_sample = threading.Condition(self._lock)   # notified on every joint state
        self._seq = 0                                        # number of joint states received
        self._latest: Sample | None = None
        self._stamps = deque(maxlen=64)                      # recent driver stamps (its period)
        self._latencies = deque(maxlen=400)                  # receive time - stamp (s)
        self._commands = CommandLog(J)
        self._name_cache: tuple | None = None
        self._buffer = StampedBuffer(J)
        self._busy = threading.Lock()              # held while a trial/learn/update/reset runs
        self._abort = threading.Event()
        self._activity = 'idle'
        self._last_summary: dict | None = None
        self._recording = False

        qos = QoSProfile(depth=10)
        self._cb_state = MutuallyExclusiveCallbackGroup()
        self._cb_srv = ReentrantCallbackGroup()
        self._cb_abort = MutuallyExclusiveCallbackGroup()
        self.pub_cmd = self.create_publisher(JointState, 'command', qos)
        self.pub_ref = self.create_publisher(JointState, '~/reference', qos)
        self.pub_ff = self.create_publisher(JointState, '~/feedforward', qos)
        self.pub_fb = self.create_publisher(JointState, '~/feedback', qos)
        self.pub_iter = self.create_publisher(String, '~/iteration', QoSProfile(depth=100))
        # best effort (matches any driver) with a deep reader queue: a briefly stalled executor
        # still gets every stamped state of the trial
        state_qos = QoSProfile(depth=STATE_QUEUE_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT,
                               history=HistoryPolicy.KEEP_LAST)
        self.create_subscription(JointState, 'joint_states', self._on_joint_states,
                                 state_qos, callback_group=self._cb_state)
        for name, cb in (('run_trial', self._srv_run_trial), ('update', self._srv_update),
                         ('learn', self._srv_learn), ('reset', self._srv_reset)):
            self.create_service(Trigger, '~/' + name, cb, callback_group=self._cb_srv)
        self.create_service(Trigger, '~/abort', self._srv_abort, callback_group=self._cb_abort)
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
    def _declare_parameters(self) -> dict:
        """Declare every controller parameter with its descriptor; return the flat values given."""
        from rclpy.parameter import Parameter

        types = {'bool': Parameter.Type.BOOL, 'integer': Parameter.Type.INTEGER,
                 'double': Parameter.Type.DOUBLE, 'string': Parameter.Type.STRING,
                 'bool_array': Parameter.Type.BOOL_ARRAY, 'integer_array': Parameter.Type.INTEGER_ARRAY,
                 'double_array': Parameter.Type.DOUBLE_ARRAY, 'string_array': Parameter.Type.STRING_ARRAY}
        flat = {}
        for spec in P.CONTROLLER_SCHEMA:
            desc = descriptor_from_param_spec(spec)
            default = spec.default if spec.default is not None else types[spec.type]
            try:
                p = self.declare_parameter(spec.name, default, desc)
            except Exception as exc:   # wrong type / out of descriptor range in the params file
                raise P.ConfigError(f'{self.get_name()}.{spec.name}: {exc} '
                                    f'(expected {spec.type} {desc.additional_constraints})') from exc
            if p.type_ != Parameter.Type.NOT_SET:
                v = p.value
                flat[spec.name] = list(v) if isinstance(v, (list, tuple, array.array)) else v
        return flat

    def _build_learner(self):
        from soft_ilc_ros.ilc.gains import synthesize
        from soft_ilc_ros.ilc.learner import ILCLearner
        from soft_ilc_ros.ilc.store import LearnerStore

        cfg = self.cfg
        ref = cfg.reference()
        d = cfg.stiffness_samples()
        gains = synthesize(cfg.models, ref, d, cfg.Q, R=cfg.R, delta=cfg.delta, epsilon=cfg.epsilon)
        info = {'trajectory': cfg.trajectory.to_dict(), 'stiffness': cfg.stiffness.to_dict()}
        return ILCLearner(cfg.joints, cfg.models, ref, d, gains, options=cfg.robust, alpha=cfg.alpha,
                          store=LearnerStore(self.storage), velocity_cutoff_hz=cfg.velocity_filter_cutoff,
                          task_info=info)

    # ---------------------------------------------------------------- joint states
    def _on_joint_states(self, msg: JointState) -> None:
        names = tuple(msg.name)
        if self._name_cache is None or self._name_cache[0] != names:
            lookup = {n: i for i, n in enumerate(names)}
            if not all(n in lookup for n in self.shaft_names):
                return                         # a message without (all of) our joints
            shaft = [lookup[n] for n in self.shaft_names]
            motors = [(lookup.get(a), lookup.get(b)) for a, b in self._motor_names]
            motors = motors if all(a is not None and b is not None for a, b in motors) else None
            self._name_cache = (names, shaft, motors)
        _, shaft, motors = self._name_cache
        pos = np.asarray(msg.position, float)
        if len(pos) != len(names):
            return
        vel = np.asarray(msg.velocity, float)
        q = pos[shaft]
        if not np.all(np.isfinite(q)):
            return
        qd = vel[shaft] if len(vel) == len(names) else np.full(len(shaft), np.nan)
        if motors is not None:
            th1 = pos[[a for a, _ in motors]]
            th2 = pos[[b for _, b in motors]]
            motor_r, motor_d = 0.5 * (th1 + th2), 0.5 * (th1 - th2)
        else:
            motor_r = motor_d = np.full(len(shaft), np.nan)
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        if stamp == 0.0:
            stamp = self._now()
        now = self._now()
        sample = Sample(stamp, time.monotonic(), q, qd, motor_r, motor_d)
        with self._lock:
            self._latest = sample
            self._buffer.append(stamp, q)
            self._stamps.append(stamp)
            self._latencies.append(now - stamp)
            self._seq += 1
            self._new_sample.notify_all()
        if self._recording:
            self.recorder.write(self.topic_names['joint_states'], int(stamp * 1e9), serialize_message(msg))

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def latest(self) -> Sample | None:
        with self._lock:
            return self._latest

    def _fresh_sample(self) -> Sample:
        """The latest state, waiting up to ``state_timeout`` for a fresh one."""
        timeout = float(self.cfg.state_timeout)
        # never had a state: allow for DDS discovery of a driver that just started
        wait = timeout if self.latest() is not None else max(timeout, FIRST_STATE_WAIT)
        deadline = time.monotonic() + wait
        while True:
            s = self.latest()
            if s is not None and time.monotonic() - s.received <= timeout:
                return s
            if time.monotonic() >= deadline:
                if s is None:
                    raise StateError(
                        f'no joint states for {self.shaft_names} on {self.topic_names["joint_states"]} '
                        f'within {wait:g} s (state_timeout = {timeout:g} s; the first state may take '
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
        msg = self._joint_state(self.command_names, pos)
        if record:
            self._publish(self.pub_cmd, 'command', msg)
        else:
            self.pub_cmd.publish(msg)

    def _hold_position(self) -> None:
        """Hold the current position: r = measured q, d = the last stiffness (safe stop)."""
        s = self.latest()
        if s is None:
            return
        d = s.motor_d if np.all(np.isfinite(s.motor_d)) else self.d[0]
        d = np.clip(d, 0.0, None)
        for _ in range(3):
            self.send_command(s.q, d, record=False)

    # ---------------------------------------------------------------- real-time loops
    def _wait_until(self, deadline: float) -> None:
        """Sleep until the monotonic ``deadline``; raise TrialAborted if ~/abort is called."""
        delay = deadline - time.monotonic()
        if delay > 0 and self._abort.wait(delay):
            raise TrialAborted('aborted by ~/abort')
        if self._abort.is_set():
            raise TrialAborted('aborted by ~/abort')

    def _check_fresh(self, s: Sample, now_mono: float) -> None:
        age = now_mono - s.received
        if age > self.cfg.state_timeout:
            raise TrialAborted(f'joint states stale: last one {age:.3f} s ago '
                               f'(state_timeout = {self.cfg.state_timeout:g} s)')

    def _home(self, k: int) -> None:
        """Minimum-jerk in r (and d) from where the motors are to (r_ff^k(0), d(0)) over homing_time.

        Open loop on the monotonic clock; the settling that follows (t_a) is closed loop, see
        :meth:`_run_trial_loop`.
        """
        s = self._fresh_sample()
        r_goal = self.learner.feedforward()[0]
        d_goal = self.d[0]
        r_start = s.motor_r if np.all(np.isfinite(s.motor_r)) else s.q
        d_start = np.clip(s.motor_d, 0.0, None) if np.all(np.isfinite(s.motor_d)) else d_goal
        n_home = int(round(self.cfg.homing_time / self.dt))
        self._activity = f'homing (trial {k})'
        t0 = time.monotonic()
        for i in range(n_home + 1):
            self._wait_until(t0 + i * self.dt)
            self._check_fresh(self.latest(), time.monotonic())
            b = minimum_jerk_blend(i / n_home) if n_home > 0 else 1.0
            self.send_command(r_start + b * (r_goal - r_start), d_start + b * (d_goal - d_start),
                              record=False)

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
        """Median joint-state latency (receive time - stamp, s): our estimate of the command latency."""
        with self._lock:
            lat = np.array(self._latencies)
        return float(np.clip(np.median(lat), 0.0, self.dt)) if len(lat) else 0.0

    def _next_sample(self, seq: int) -> tuple:
        """Wait for a joint state newer than number ``seq``; returns ``(seq, sample)``.

        Raises TrialAborted on ~/abort or when none comes within ``state_timeout``.
        """
        timeout = float(self.cfg.state_timeout)
        with self._new_sample:
            deadline = time.monotonic() + timeout
            while self._seq == seq:
                if self._abort.is_set():
                    raise TrialAborted('aborted by ~/abort')
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    age = time.monotonic() - self._latest.received if self._latest else math.inf
                    raise TrialAborted(f'joint states stale: last one {age:.3f} s ago '
                                       f'(state_timeout = {timeout:g} s)')
                self._new_sample.wait(min(remaining, 0.05))
            if self._abort.is_set():
                raise TrialAborted('aborted by ~/abort')
            return self._seq, self._latest

    @staticmethod
    def _stamp_msg(t: float):
        sec = math.floor(t)
        return Time(sec=int(sec), nanosec=min(int(round((t - sec) * 1e9)), 999_999_999))

    def _run_trial_loop(self, k: int, pace=None, settle: bool = True) -> tuple:
        """Closed-loop settling (t_a) and trial k, clocked by the driver's stamped joint states.

        The trial grid is timed on the DRIVER's stamps: the joint state stamped ``S`` is grid
        sample ``j = round((S - T0) / dt)`` (``T0`` = stamp of grid sample 0), and each grid sample
        is processed once, as soon as its measurement arrives (so jitter of this process does not
        shift the grid).  The driver applies a command at its first cycle after the command
        arrives (now + transport latency): ``lead`` >= 1 grid samples after ``S`` for a driver at
        the control rate, more when this state came late.  The law therefore computes the
        command for the sample it will act on, ``a = j + lead``: r = r_ff^k(a) + K_on(a) e(a),
        with e from the state predicted ``lead`` samples ahead (:func:`predict_state`) -- the
        standard delay-compensated ILC, without which r_ff is applied late and the update diverges.
        The settle phase runs the same law at a = 0 (hold qhat(0) with r_ff^k(0) plus feedback, so
        the trial starts at rest at qhat(0), as the off-line runner's reset does).

        After the trial, q is interpolated onto ``T0 + t`` and the r ACTUALLY applied on each grid
        interval [t_j, t_j+1) is rebuilt from the publish times of the commands and the driver's
        cycle stamps (:class:`CommandLog`), so r^k and e^k of the update are aligned as in the
        off-line runner even when a command arrives late.

        ``pace(idx, t_stamp)``, if given, is called before waiting for grid sample ``idx`` (the
        memory bench feeds a synthetic stamped joint state there; ``t_stamp`` is its ROS time).

        Returns
        -------
        q_grid, qd_grid, r_applied : ndarray (N, J) or None
        reason : str
            Empty, or why the trial was aborted.
        timing : dict
        """
        from soft_ilc_ros.ilc.filters import VelocityFilter

        L = self.learner
        ref = self.reference
        N, J, dt = len(ref.t), len(self.devices), self.dt
        n_settle = int(round(self.cfg.settle_time / dt)) if settle else 0
        latency = self.transport_latency()
        Td = self.driver_period()
        leads = np.zeros(N, dtype=np.int64)
        r_ff = L.feedforward()
        vf = VelocityFilter(J, dt, self.cfg.velocity_filter_cutoff)
        qd_grid = np.zeros((N, J))
        fb_plan = np.zeros((N, J))
        cap = int((n_settle + N) * max(dt / max(self.driver_period(), 1e-4), 1.0)) + 64
        with self._lock:
            self._buffer.start(cap)
            seq = self._seq
        self._commands.start(n_settle + N + 8, r_ff[0])
        self._activity = f'settling (trial {k})' if n_settle else f'trial {k}'
        t_start = self._now()
        T0 = None
        next_idx = -n_settle
        reason = ''
        pos = np.empty(2 * J)
        try:
            while next_idx < N:
                if pace is not None:
                    pace(max(next_idx, 0), t_start + (next_idx + n_settle) * dt)
                seq, s = self._next_sample(seq)
                if T0 is None:
                    T0 = s.stamp + n_settle * dt     # the first state is grid sample -n_settle
                    vf.reset(s.q)
                    vf_last = s.q
                j = int(round((s.stamp - T0) / dt))
                if j < next_idx:                      # driver faster than the grid
                    continue
                j = min(j, N - 1)
                # one filter step per grid sample; samples the driver skipped (slower driver,
                # stall) get positions interpolated between the last state and this one
                n_steps = j + 1 - next_idx
                for i in range(1, n_steps + 1):
                    q_prev = vf_last + (s.q - vf_last) * ((i - 1) / n_steps)
                    qd = vf.step(vf_last + (s.q - vf_last) * (i / n_steps))
                vf_last = s.q
                if j >= 0:
                    qd_grid[max(next_idx, 0):j + 1] = qd
                    e_abs = np.abs(ref.q[j] - s.q)
                    err = float(np.max(e_abs))
                    if err > self.cfg.abort_error:
                        raise TrialAborted(f'|qhat - q| = {err:.3f} rad ({self.devices[int(np.argmax(e_abs))]}) '
                                           f'at t = {ref.t[j]:.3f} s exceeds abort_error = '
                                           f'{self.cfg.abort_error:g} rad')
                if j >= 0 and next_idx <= 0:
                    self._activity = f'trial {k}'
                    self._recording = self.recorder is not None
                # the driver applies this command at its first cycle after it arrives
                t_arrive = time.time() + latency
                t_apply = s.stamp + Td * max(math.ceil((t_arrive - s.stamp) / Td), 1)
                lead = int(min(max(round((t_apply - s.stamp) / dt), 0), MAX_ADVANCE))
                a = min(max(j + lead, 0), N - 1)
                horizon = min(a - j if j >= 0 else lead, MAX_PREDICTION)
                if j >= 0:
                    leads[j] = lead
                q_pred, qd_pred = predict_state(vf, s.q, q_prev, qd, horizon)
                r, _, r_fb = L.online(a, q_pred, qd_pred)     # (24) at the sample it will act on
                d = self.d[a]
                if j + lead >= 0:
                    fb_plan[a] = r_fb
                pos[0::2], pos[1::2] = r, d
                cmd = self._joint_state(self.command_names, pos, stamp=self._stamp_msg(s.stamp))
                t_pub = self.get_clock().now()
                self._commands.append(t_pub.nanoseconds * 1e-9, j, r)
                if j >= 0:
                    # one command per grid sample (a late state covering several samples repeats it)
                    for idx in range(max(next_idx, 0), j + 1):
                        self._publish(self.pub_cmd, 'command', cmd, t_pub.nanoseconds)
                        st = self._stamp_msg(T0 + ref.t[idx])
                        self._publish(self.pub_ref, 'reference',
                                      self._joint_state(self.shaft_names, ref.q[idx], ref.qd[idx], st))
                        self._publish(self.pub_ff, 'feedforward',
                                      self._joint_state(self.shaft_names, r_ff[idx], stamp=st))
                        self._publish(self.pub_fb, 'feedback',
                                      self._joint_state(self.shaft_names, fb_plan[idx], stamp=st))
                else:
                    self.pub_cmd.publish(cmd)
                next_idx = j + 1
        except TrialAborted as exc:
            reason = str(exc)
        with self._lock:
            self._buffer.active = False
            stamps = self._buffer._t[:self._buffer.size].copy()
            q_grid, max_gap = self._buffer.resample(T0 + ref.t) if T0 is not None else (None, math.inf)
        timing = {'lead_samples_mean': round(float(np.mean(leads)), 3), 'latency_ms': round(latency * 1e3, 3),
                  'driver_period_ms': round(self.driver_period() * 1e3, 3)}
        r_applied = None
        if not reason:
            if q_grid is None or max_gap > self.gap_limit:
                where = getattr(self._buffer, 'gap_at', math.nan)
                reason = (f'joint states have a gap of {max_gap:.3f} s at t = {where:.3f} s of the trial '
                          f'(allowed: {MAX_GAP_SAMPLES} control periods or state_timeout, '
                          f'{self.gap_limit:.3f} s)')
            else:
                r_applied, source = self._commands.applied(stamps, T0 + ref.t + 0.5 * dt, latency)
                delay = np.arange(N) - source          # grid samples from measurement to action
                valid = delay[source > -(1 << 40)]
                timing['delay_samples_p50'] = float(np.median(valid)) if len(valid) else None
                timing['delay_samples_max'] = int(np.max(valid)) if len(valid) else None
                # commands that acted at another sample than predicted (late beyond the estimate)
                inside = source >= 0
                timing['mispredicted_samples'] = int(np.sum(delay[inside] != leads[source[inside]]))
        return q_grid, qd_grid, r_applied, reason, timing

    # ---------------------------------------------------------------- trial / update
    def _start_bag(self, k: int):
        if self.recorder is None:
            return None
        name = bag_name(k) + time.strftime('_%Y%m%d-%H%M%S') + f'_{int(time.time() * 1e6) % 1000000:06d}'
        topics = {self.topic_names[key]: (STRING_TYPE if key == 'iteration' else JOINT_STATE_TYPE)
                  for key in self.topic_names}
        path = self.recorder.start_bag(name, topics, custom={'iteration': str(k), 'node': self.get_name(),
                                                              'joints': ','.join(self.devices)})
        self._recording = True
        return path

    def _finish_bag(self, aborted: bool):
        if self.recorder is None:
            return None
        self._recording = False
        path = self.recorder.finish_bag()
        if aborted:                               # a finished, readable bag, marked aborted by its name
            target = path.with_name(path.name + '_aborted')
            os.rename(path, target)
            path = target
        return path

    def _publish_summary(self, summary: dict) -> None:
        msg = String()
        msg.data = json.dumps(summary)
        self._publish(self.pub_iter, 'iteration', msg)

    def execute_trial(self, pace=None, home: bool = True) -> dict:
        """Home, settle, run trial k, close it in the learner and record it; returns the summary.

        ``pace`` and ``home=False`` are for the memory bench only (see :meth:`_run_trial_loop`).
        """
        k = self.learner.iteration
        self._abort.clear()
        self._fresh_sample()                      # fails clearly without a driver
        try:
            if home:
                self._home(k)
        except TrialAborted as exc:
            self._hold_position()
            raise StateError(f'trial {k} not started: homing aborted ({exc}); holding position') from exc
        path = self._start_bag(k)
        self._recording = False                   # switched on at grid sample 0
        try:
            q_grid, qd_grid, r_applied, reason, timing = self._run_trial_loop(k, pace, settle=home)
        except BaseException:
            self._recording = False
            self._hold_position()
            raise
        aborted = bool(reason)
        result = None
        if aborted:
            self._hold_position()                 # an aborted trial is never learned from
        else:
            result = self.learner.finish_trial(q_grid, qd_grid, r_applied)
        summary = {'k': k, 'aborted': aborted, 'reason': reason, 'node': self.get_name(),
                   'joints': self.devices, 'delta': list(self.learner.delta),
                   'E': None, 'feedback_rms': None, 'max_abs_e': None, 'timing': timing}
        if result is not None:
            summary.update(E=result.E, feedback_rms=result.feedback_rms, max_abs_e=result.max_abs_e,
                           per_joint=result.per_joint)
        if path is not None:
            summary['bag'] = str(path) + ('_aborted' if aborted else '')
        self._recording = self.recorder is not None and path is not None
        self._publish_summary(summary)
        self._finish_bag(aborted)
        self._last_summary = summary
        if aborted:   # (rclpy forbids one call site logging at two severities)
            self.get_logger().warning(f'trial {k}: ABORTED ({reason})')
        else:
            self.get_logger().info(f'trial {k}: E = {summary["E"]:.5f} rad, '
                                   f'feedback rms = {summary["feedback_rms"]:.5f} rad')
        return summary

    def execute_update(self) -> dict:
        """Off-line update from the pending trial; persisted atomically by the learner's store."""
        info = self.learner.update()
        info = {key: (float(v) if isinstance(v, (float, np.floating)) else v) for key, v in info.items()}
        info['next_iteration'] = self.learner.iteration
        return info

    # ---------------------------------------------------------------- service plumbing
    async def _exclusive(self, response, what: str, job):
        """Run ``job`` in a dedicated thread unless another job is running; fill the Trigger reply.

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
        done.add_done_callback(lambda _f: None)    # completing it from the thread wakes the executor

        def run():
            try:
                work()
            finally:
                self._activity = 'idle'
                self._busy.release()
                done.set_result(True)

        self._activity = what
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

    def _trial_job(self):
        summary = self.execute_trial()
        if self.cfg.auto_update and not summary['aborted']:
            summary['update'] = self.execute_update()
        return summary

    def _learn_job(self):
        iterations = []
        stop = 'max_iterations'
        while self.learner.iteration <= self.cfg.max_iterations:
            summary = self.execute_trial()
            iterations.append({k: summary.get(k) for k in ('k', 'E', 'feedback_rms', 'max_abs_e', 'bag')})
            if summary['aborted']:
                return {'aborted': True, 'reason': summary['reason'], 'iterations': iterations,
                        'k': self.learner.iteration}
            self.execute_update()
            if summary['E'] < self.cfg.error_threshold:
                stop = 'error_threshold'
                break
        return {'stopped_by': stop, 'iterations': iterations, 'next_iteration': self.learner.iteration,
                'E': iterations[-1]['E'] if iterations else None}

    async def _srv_run_trial(self, request, response):
        return await self._exclusive(response, 'run_trial', self._trial_job)

    async def _srv_learn(self, request, response):
        return await self._exclusive(response, 'learn', self._learn_job)

    async def _srv_update(self, request, response):
        return await self._exclusive(response, 'update', self.execute_update)

    async def _srv_reset(self, request, response):
        def job():
            self.learner.reset()
            return {'next_iteration': self.learner.iteration, 'recordings_kept': str(self.bag_dir)}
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
        self._abort.set()
        if self.recorder is not None:
            self.recorder.close()
        return super().destroy_node()


def main(args=None) -> int:
    """Console script ``controller``: ``controller --ros-args --params-file FILE [-p name:=value]``."""
    raise_priority(REALTIME_NICE)   # before rclpy.init: the executor and DDS threads inherit it
    return run_node(ControllerNode, args=args,
                    executor_factory=SingleThreadedExecutor)


if __name__ == '__main__':
    raise SystemExit(main())
