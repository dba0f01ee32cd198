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
Simulated qbmove chain behind exactly the driver interface of the real hardware.

Topics (relative names; a namespace places a whole robot):

* publishes ``joint_states`` (sensor_msgs/JointState) at ``rate``, stamped with the time of the
  measurement: per device ``D_shaft_joint`` (q, q', effort = elastic torque tau [N m]),
  ``D_motor_1_joint`` / ``D_motor_2_joint`` (theta1/2, effort = motor current [A]).  Positions
  carry the robot's quantization/noise (RobotConfig); velocities are estimated from them like a
  real driver would (finite difference, exponential smoothing with weight ``velocity_smoothing``
  of the newest difference) or, with ``velocity_source: true``, the model's true shaft velocity;
* publishes ``contact_wrench`` (geometry_msgs/WrenchStamped, force.x = contact force [N]) when the
  robot has an obstacle;
* subscribes ``command`` (sensor_msgs/JointState: ``D_shaft_joint`` = r,
  ``D_stiffness_virtual_joint`` = d);
* serves ``~/set_motors`` (std_srvs/SetBool, as qbmove_driver): false switches the motors off --
  modelled as unpowered motors that the springs do not backdrive (gearbox friction: their
  references freeze at the measured positions, currents read 0), joint_states go on, commands are
  refused; true switches them on holding the present positions until the next command;
* publishes ``~/timing`` (std_msgs/String, JSON) every ``timing_report_period`` s: achieved rate,
  period jitter and the longest period (``period_max_ms``) and cycle (``cycle_max_ms``) of the
  report window, command latency (now - command stamp) percentiles, and the publisher thread's
  figures since the start (``publish_dropped``, ``publish_errors``, ``publish_max_ms``).

The command gate, hold and timeout logic is :class:`soft_ilc_ros.driver.core.DriverCore`; the
hold (before the first command and on a command timeout) keeps the motor-side equilibrium
:func:`~soft_ilc_ros.driver.core.hold_position` of the measured motors.

Real time: the robot is advanced by the measured elapsed (monotonic) time at each cycle.  With
``loop_mode: thread`` (default) the cycle runs in a dedicated thread on absolute deadlines
(``next += period``; sleep until ``next``), which never accumulates drift; ``loop_mode: timer``
uses an rclpy timer in the executor instead (see bench/bench_dds_timing.py for the comparison: the
thread loop holds 500 Hz within 1 %, the timer loop does not on a loaded 2-core machine).  Missed
deadlines are caught up while at most ``MAX_LATE_PERIODS`` late, otherwise dropped (``overruns``).

Publishing: the loop never calls ``publish()``.  Each cycle leaves its sample in a one-slot
mailbox (:class:`~soft_ilc_ros.driver.publishing.LatestPublisher`); a publisher thread builds and
publishes the messages, and a sample it had no time for is replaced by the newer one (counted in
``publish_dropped``).  ``joint_states`` stays RELIABLE (robot_state_publisher, rviz and
``ros2 topic echo`` match it).  rclpy's ``publish()`` holds the GIL while the DataWriter sends, so
a send that blocks would still stall every Python thread of the process; the publisher thread
therefore publishes with :func:`~soft_ilc_ros.nodes.ros_common.publish_releasing_gil` (rcl
called without the GIL): a blocked send holds up only the publisher thread.  ``~/timing`` is
published the same way.  ``main`` lowers the process's nice value by ``DRIVER_NICE`` where
allowed (as qbmove_driver), and the participant starts without Fast DDS's shared-memory
transport, whose port health check can block a send 0.33 s when a peer joins
(:func:`~soft_ilc_ros.nodes.ros_common.configure_dds_transport`).

Real-time priority: ``realtime_priority`` N > 0 (read-only, default 0; ``loop_mode: thread``)
puts the loop thread at ``SCHED_FIFO`` N, the process's other threads at ``SCHED_FIFO`` 1 (GIL
holders and middleware: the GIL has no priority inheritance), locks the memory and freezes the
collector's heap (:func:`soft_ilc_ros.realtime.make_realtime`).  Refused (no CAP_SYS_NICE): one
warning, normal scheduling.  ``~/timing`` reports what was obtained (``realtime_policy``,
``realtime_priority``, ``realtime_error``...).  The default is 0 because this is a simulation
that may share its machine: a robot model slower than the period would hold a CPU at real-time
priority.
"""
from __future__ import annotations

from collections import deque
import json
import math
import threading
import time

from geometry_msgs.msg import WrenchStamped
import numpy as np
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from soft_ilc_ros.driver.core import CommandOutcome, DriverCore, hold_position, state_joint_names
from soft_ilc_ros.driver.joint_state_cdr import (is_plain_cdr, JointStateDecoder,
                                                 JointStateEncoder, JointStateView)
from soft_ilc_ros.driver.publishing import LatestPublisher
from soft_ilc_ros.errors import CdrError, ConfigError
from soft_ilc_ros.nodes.fast_path import FastPath
from soft_ilc_ros.nodes.ros_common import (
    declare_parameters, ns_to_stamp, plain_value, publish_releasing_gil,
    raise_priority, run_node, tighten_switch_interval,
)
from soft_ilc_ros.params.configs import SimDriverConfig
from soft_ilc_ros.params.schema import SIM_DRIVER_NODE, SIM_DRIVER_SCHEMA, validate_params
from soft_ilc_ros.realtime import make_realtime, RealtimeResult
from std_msgs.msg import String
from std_srvs.srv import SetBool

NODE_NAME = 'sim_driver'
#: Largest simulated interval per cycle; a longer stall (debugger, suspended process) is not
#: integrated in one go but skipped, with a warning.
MAX_CATCH_UP = 0.25
#: The thread loop catches up on missed deadlines (cycles run back to back) while it is at most
#: this many periods late; later than that, the missed cycles are dropped (counted as overruns).
MAX_LATE_PERIODS = 5
#: Longest wait of the loop for the publisher thread to publish its sample, as a fraction of
#: the period (LatestPublisher.offer): the sample goes out before the loop applies the commands.
PUBLISH_HANDOFF = 0.25
#: Nice decrement of the driver process (as qbmove_driver; see ros_common.raise_priority).
DRIVER_NICE = 10


class _Stats:
    """Timing figures of one report window (the loop thread writes, the report reads, locked)."""

    def __init__(self, n: int = 200_000):
        self.periods = deque(maxlen=n)
        self.latencies = deque(maxlen=n)
        self.overruns = 0
        self.cycles = 0
        self.t_last = None
        self.cycle_max = 0.0

    def record(self, now: float, cycle_time: float) -> None:
        """Count one cycle that started at ``now`` and took ``cycle_time`` s."""
        self.cycles += 1
        if self.t_last is not None:
            self.periods.append(now - self.t_last)
        self.t_last = now
        self.cycle_max = max(self.cycle_max, cycle_time)

    def report(self, nominal: float) -> dict:
        out = {'cycles': self.cycles, 'overruns': self.overruns,
               'cycle_max_ms': self.cycle_max * 1e3}
        if len(self.periods) >= 2:
            p = np.asarray(self.periods)
            jitter = np.abs(p - nominal)
            out.update(rate_hz=float(1.0 / p.mean()),
                       period_p50_ms=float(np.percentile(p, 50) * 1e3),
                       period_max_ms=float(p.max() * 1e3),
                       jitter_p50_ms=float(np.percentile(jitter, 50) * 1e3),
                       jitter_p99_ms=float(np.percentile(jitter, 99) * 1e3))
        if self.latencies:
            lat = np.asarray(self.latencies)
            out.update(command_latency_p50_ms=float(np.percentile(lat, 50) * 1e3),
                       command_latency_p99_ms=float(np.percentile(lat, 99) * 1e3),
                       command_latency_n=int(lat.size))
        return out


class SimDriverNode(Node):
    """ROS wrapper of :class:`soft_ilc_ros.sim.robot.SimulatedRobot` + :class:`DriverCore`."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        from soft_ilc_ros.sim.backends import make_simulated_robot

        try:
            # robot.backend: the planar chain or MuJoCo (the qbdelta)
            self._configure(SIM_DRIVER_SCHEMA, SimDriverConfig, make_simulated_robot)
        except BaseException:
            super().destroy_node()       # release the rcl node before the context goes away
            raise
        self._node_key = SIM_DRIVER_NODE
        cfg, rc, n = self.config, self.config.robot, len(self.devices)
        self._lock = threading.Lock()
        self._names = state_joint_names(self.devices)
        # joint_states serialized without a message object (the names are laid out once)
        self._encoder = JointStateEncoder(self._names)
        self._period = 1.0 / cfg.rate
        self._velocity_true = cfg.velocity_source == 'true'
        self._alpha = float(cfg.velocity_smoothing)
        self._has_obstacle = _obstacle_enabled(rc)
        self._prev = None            # (time, [q; theta1; theta2]) of the previous measurement
        self._vel = np.zeros((3, n))

        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)
        self._pub_js = self.create_publisher(JointState, 'joint_states', qos)
        self._pub_wrench = (self.create_publisher(WrenchStamped, 'contact_wrench', qos)
                            if self._has_obstacle else None)
        self._pub_timing = self.create_publisher(String, '~/timing', 10)
        # executor 'events': the command subscription on the fast path (fast_path.py)
        self._command_decoder = JointStateDecoder()
        self._fast = None
        if cfg.params.get('executor', 'single_threaded') == 'events':
            self._fast = FastPath(self, JointState, self.resolve_topic_name('command'),
                                  self._on_command, qos, thread_name='sim_driver_commands',
                                  raw=True)
        else:
            self._sub = self.create_subscription(JointState, 'command', self._on_command, qos,
                                                 raw=True)
        # motors off on request (the qbmove_driver's ~/set_motors): frozen where they are
        self._limp = False
        self._limp_latched = False
        self._motors_srv = self.create_service(SetBool, '~/set_motors', self._on_set_motors)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._report_timer = None
        self._set_report_period(cfg.timing_report_period)

        self._stop = threading.Event()
        self._thread = None
        self._timer = None
        self._wall_last = time.monotonic()
        self.cycles = 0                  # control cycles since the start
        self._outbox = LatestPublisher(self._publish_state, name='sim_driver_publisher',
                                       on_error=self._on_publish_error)
        #: what realtime_priority obtained for the loop thread (set by the thread at its start)
        self.realtime: RealtimeResult | None = None
        self._realtime_ready = threading.Event()
        # publish a first state at once (latches the hold position)
        self._tick(time.monotonic())
        if cfg.loop_mode == 'thread':
            # the loop thread must get the GIL soon after its deadline even while the executor
            # thread runs Python code (default switch interval: 5 ms = 2.5 periods at 500 Hz)
            tighten_switch_interval(self._period, 0.1)
            self._thread = threading.Thread(target=self._loop, name='sim_driver_loop', daemon=True)
            self._thread.start()
            self._realtime_ready.wait(2.0)
        else:
            self._timer = self.create_timer(self._period, lambda: self._tick(time.monotonic()))
        self.get_logger().info(
            f'simulating {n} joint(s) {self.devices} at {cfg.rate:g} Hz ({cfg.loop_mode} loop), '
            f'command_timeout {cfg.command_timeout:g} s, d_max {rc.d_max}, obstacle '
            f'{"on" if self._has_obstacle else "off"}')

    def _configure(self, schema, config_cls, robot_cls) -> None:
        flat = declare_parameters(self, schema, extra_prefixes=('robot.',))
        self.config = cfg = config_cls.from_params(flat)
        self._flat = flat
        rc = cfg.robot
        self.devices = list(cfg.joints)
        n = len(self.devices)
        self.robot = robot_cls(cfg)
        q0 = np.asarray(cfg.initial_position if cfg.initial_position else [0.0] * n, dtype=float)
        self.robot.reset(q0)
        self.core = DriverCore(self.devices, d_max=rc.d_max, position_limits=rc.position_limits,
                               command_timeout=cfg.command_timeout)

    # --- parameters ---------------------------------------------------------------------------
    def _on_set_parameters(self, params) -> SetParametersResult:
        merged = dict(self._flat)
        for p in params:
            merged[p.name] = plain_value(p.value)
        try:
            v = validate_params(self._node_key,
                                {k: x for k, x in merged.items()
                                 if not k.startswith('robot.') or k == 'robot.preset'})
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._flat = merged
        with self._lock:
            self.core.command_timeout = float(v['command_timeout'])
            self._velocity_true = v['velocity_source'] == 'true'
            self._alpha = float(v['velocity_smoothing'])
        if any(p.name == 'timing_report_period' for p in params):
            self._set_report_period(v['timing_report_period'])
        return SetParametersResult(successful=True)

    def _set_report_period(self, period: float) -> None:
        """(Re)start the ~/timing reports and the statistics (each report covers one period)."""
        with self._lock:
            self._stats = _Stats()
        if self._report_timer is not None:
            self.destroy_timer(self._report_timer)
            self._report_timer = None
        if period > 0:
            self._report_timer = self.create_timer(period, self._publish_timing)

    # --- motors on / off (executor thread) ----------------------------------------------------
    def _on_set_motors(self, request, response):
        on = bool(request.data)
        with self._lock:
            was_on = not self._limp
            if on and not was_on:
                self.core.hold_present()         # the next cycle latches the present position
                self._limp = False
            elif not on and was_on:
                self._limp, self._limp_latched = True, False
        n = len(self.devices)
        if on == was_on:
            response.message = f'motors already {"on" if on else "off"}'
        elif on:
            response.message = (f'motors on on {n} device(s), holding the present motor '
                                'positions until the next command')
        else:
            response.message = (f'motors off on {n} device(s): limp, joint_states go on, '
                                'commands refused until set_motors true')
        response.success = True
        self.get_logger().info(response.message)
        return response

    # --- command path (executor thread) -------------------------------------------------------
    def _on_command(self, data: bytes) -> None:
        # raw subscription: decoded here (JointStateDecoder), no message object built
        now = time.monotonic()
        try:
            msg = self._command_decoder.decode(data)
        except CdrError as exc:
            try:
                if is_plain_cdr(data):          # read in full by the decoder: the bytes are bad
                    raise
                ros_msg = deserialize_message(data, JointState)     # another encapsulation
            except Exception:  # noqa: BLE001 - whatever rclpy raises: nothing applied
                with self._lock:
                    self.core.rejected_count += 1
                self.get_logger().warning(f'command rejected (nothing applied): {exc}',
                                          throttle_duration_sec=1.0)
                return
            msg = JointStateView(ros_msg.header.stamp.sec, ros_msg.header.stamp.nanosec, '',
                                 list(ros_msg.name), list(ros_msg.position), (), ())
        stamp_ns = msg.sec * 1_000_000_000 + msg.nanosec
        with self._lock:
            if self._limp:
                outcome = CommandOutcome(False, 'motors off (~/set_motors false): command not '
                                         'applied; call ~/set_motors true first')
            else:
                outcome = self.core.on_command(msg.name, msg.position, now)
            if stamp_ns > 0:
                latency = (self.get_clock().now().nanoseconds - stamp_ns) * 1e-9
                self._stats.latencies.append(latency)
        if not outcome.ok:
            self.get_logger().warning(f'command rejected (nothing applied): {outcome.reason}',
                                      throttle_duration_sec=1.0)
        elif outcome.clamped:
            self.get_logger().warning('command clamped to the position limits for '
                                      f'{list(outcome.clamped)}',
                                      throttle_duration_sec=1.0)

    # --- control cycle ------------------------------------------------------------------------
    def _loop(self) -> None:
        self.realtime = make_realtime(int(self.config.params.get('realtime_priority', 0)))
        self._realtime_ready.set()
        if self.realtime.requested:
            log = self.get_logger().info if self.realtime.ok else self.get_logger().warning
            log(self.realtime.text())
        period = self._period
        deadline = time.monotonic()
        while not self._stop.is_set():
            deadline += period
            delay = deadline - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -MAX_LATE_PERIODS * period:
                # far behind (stall, CPU starvation): drop the missed cycles, no long burst
                with self._lock:
                    self._stats.overruns += 1
                deadline = time.monotonic()
            if self._stop.is_set() or not rclpy.ok(context=self.context):
                break
            try:
                self._tick(time.monotonic())
            except Exception as exc:   # keep the robot alive, but say what happened
                self.get_logger().error(f'sim cycle failed: {exc!r}', throttle_duration_sec=1.0)

    def _tick(self, now: float) -> None:
        dt = now - self._wall_last
        self._wall_last = now
        if dt > MAX_CATCH_UP:
            self.get_logger().warning(f'sim loop stalled for {dt:.3f} s; simulating only '
                                      f'{MAX_CATCH_UP} s of it',
                                      throttle_duration_sec=5.0)
            dt = MAX_CATCH_UP
        if dt > 0:
            self.robot.advance(dt)
        m = self.robot.measure()
        stamp_ns = self.get_clock().now().nanoseconds
        q = np.asarray(m.q, dtype=float)
        th1 = np.asarray(m.theta1, dtype=float)
        th2 = np.asarray(m.theta2, dtype=float)
        with self._lock:
            limp = self._limp
            alpha = self._alpha
            velocity_true = self._velocity_true
        # velocities: finite difference of the measured positions, exponentially smoothed (as a
        # real driver)
        pos = np.vstack([q, th1, th2])
        if self._prev is not None and m.time > self._prev[0]:
            fd = (pos - self._prev[1]) / (m.time - self._prev[0])
            self._vel += alpha * (fd - self._vel)
        self._prev = (m.time, pos)
        vel = self._vel.copy()
        if velocity_true:
            vel[0] = np.asarray(m.qd_true, dtype=float)
        current = np.asarray(m.motor_current, dtype=float).reshape(len(self.devices), -1)
        if current.shape[1] == 1:
            current = np.hstack([current, current])
        if limp:
            current = np.zeros_like(current)          # unpowered
        tau = np.asarray(m.tau, dtype=float)
        # [q_i, theta1_i, theta2_i] per device (state_joint_names)
        position = np.column_stack([q, th1, th2]).ravel().tolist()
        velocity = vel.T.ravel().tolist()
        effort = np.column_stack([tau, current]).ravel().tolist()
        force = None
        if self._pub_wrench is not None:
            # MuJoCo: the full obstacle wrench (N, N m, world frame); planar chain: |F| in x
            wrench = getattr(self.robot, 'contact_wrench', None)
            force = (np.asarray(wrench(), dtype=float) if wrench is not None
                     else float(np.sum(np.asarray(m.contact_force, dtype=float))))
        # publish before taking the commands, as the qbmove driver does (read, publish, write);
        # never publish here: the publisher thread does (a DataWriter may block, see module doc)
        self._outbox.offer((stamp_ns, position, velocity, effort, force),
                           handoff=PUBLISH_HANDOFF * self._period)
        with self._lock:
            limp, latch = self._limp, self._limp and not self._limp_latched
            self._limp_latched = self._limp
            # hold = keep the motors where they are
            targets = None if limp else self.core.step(now, hold_position(th1, th2))
        if latch:
            # motors off: unpowered, modelled as not backdriven (gearbox friction holds them,
            # as the emulator's plant): the references freeze at the measured motor positions
            d_max = np.asarray(self.core.gate.d_max, dtype=float)
            self.robot.set_command(hold_position(th1, th2),
                                   np.clip((th1 - th2) / 2.0, 0.0, d_max))
        elif targets is not None:
            self.robot.set_command(targets.r, targets.d)
            for ev in targets.events:
                self.get_logger().warning(ev)
        with self._lock:
            self._stats.record(now, time.monotonic() - now)
            self.cycles += 1

    def _publish_state(self, item) -> None:     # publisher thread
        stamp_ns, position, velocity, effort, force = item
        try:
            publish_releasing_gil(self._pub_js, self._encoder.encode_ns(stamp_ns, position,
                                                                        velocity, effort))
            if force is not None:
                w = WrenchStamped()
                w.header.stamp = ns_to_stamp(stamp_ns)
                w.header.frame_id = 'obstacle'
                if np.ndim(force):
                    f = np.where(np.isfinite(force), force, 0.0)
                    w.header.frame_id = 'world'
                    w.wrench.force.x, w.wrench.force.y, w.wrench.force.z = (float(x)
                                                                            for x in f[:3])
                    w.wrench.torque.x, w.wrench.torque.y, w.wrench.torque.z = (float(x)
                                                                               for x in f[3:])
                else:
                    w.wrench.force.x = force if math.isfinite(force) else 0.0
                publish_releasing_gil(self._pub_wrench, w)
        except Exception:  # noqa: BLE001 - Ctrl-C / SIGTERM shut the context down meanwhile
            if self.context.ok():
                raise

    def _on_publish_error(self, exc: BaseException) -> None:
        self.get_logger().error(f'publishing joint_states failed: {exc!r}',
                                throttle_duration_sec=1.0)

    def _publish_timing(self) -> None:
        with self._lock:
            report = self._stats.report(self._period)
            report['rejected_commands'] = self.core.rejected_count
            report['target_rate_hz'] = 1.0 / self._period
            report['loop_mode'] = self.config.loop_mode
            if self.realtime is not None:
                report.update(self.realtime.as_dict())
            pub = self._outbox.stats()
            report.update(publish_dropped=pub['dropped'], publish_errors=pub['errors'],
                          publish_max_ms=pub['max_publish_time'] * 1e3)
            last = self._stats.t_last
            self._stats = _Stats()
            self._stats.t_last = last
        publish_releasing_gil(self._pub_timing, String(data=json.dumps(report)))

    def destroy_node(self):
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        outbox = getattr(self, '_outbox', None)
        if outbox is not None:
            outbox.close()
        if getattr(self, '_fast', None) is not None:
            self._fast.close()
        return super().destroy_node()


def _obstacle_enabled(rc) -> bool:
    if getattr(rc, 'obstacles', ()):             # the MuJoCo qbdelta's scene
        return True
    obstacle = getattr(rc, 'obstacle', None)
    if obstacle is None:
        return False
    return bool(getattr(obstacle, 'enabled', True))


def main(args=None) -> int:
    """Console script ``sim_driver``."""
    # a real-time loop, like the hardware driver's; before rclpy.init so every thread inherits it
    raise_priority(DRIVER_NICE, floor=-DRIVER_NICE)
    return run_node(SimDriverNode, args=args)


if __name__ == '__main__':
    raise SystemExit(main())
