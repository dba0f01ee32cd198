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
qbmove hardware driver as a ROS 2 lifecycle node (``ros2 run soft_ilc_ros qbmove_driver``).

Only message conversion and lifecycle plumbing live here; the hardware logic (loop thread, fault
handling, automatic recovery) is :class:`soft_ilc_ros.driver.qbmove_hw.QbmoveHardware`.

Lifecycle (standard ``lifecycle_msgs`` services, e.g.
``ros2 lifecycle set /qbmove_driver activate``):

* configure  -- open the port, PING every ``device_ids`` entry, read parameters/limits/max
  stiffness; creates ``joint_states`` (lifecycle publisher), ``command``, ``~/get_info`` and
  ``~/set_motors``;
* activate   -- motors on (verified with GET_ACTIVATE), start the loop thread; every device
  holds its motor-side equilibrium (theta1 + theta2) / 2 until its first command;
* deactivate -- stop the loop, motors off;
* cleanup / shutdown -- motors off, port closed; also on Ctrl-C, SIGTERM (``destroy_node``) and
  when a transition or the loop fails (``on_error``).
``autostart: true`` runs configure + activate at start-up.

Faults are handled inside ``active`` without a transition (see
:mod:`soft_ilc_ros.driver.qbmove_hw`): a lost reply costs one slot of the cycle and the device's
last sample is published again (stale); a device that stops answering is reported (diagnostics
ERROR), the others are held, and it is re-activated automatically when it answers again (also
when its motors are found off, e.g. after the firmware watchdog expired); a vanished port is
reopened with backoff.  Parameters are declared from
:data:`~soft_ilc_ros.driver.qbmove_hw.QBMOVE_DRIVER_SCHEMA` (descriptors with ranges): values
given at start-up are checked at once, values set later by the settings' validation; they apply
at the next configure.

Interface (ROS interface contract): ``joint_states`` (sensor_msgs/JointState) with
``D_shaft_joint`` (q, q', tau(q - r, d)), ``D_motor_1_joint`` / ``D_motor_2_joint`` (theta,
theta', current A); ``command`` (sensor_msgs/JointState: ``D_shaft_joint`` = r,
``D_stiffness_virtual_joint`` = d); ``~/get_info`` (std_srvs/Trigger, JSON); ``~/set_motors``
(std_srvs/SetBool, while active: false = motors off with the loop still reading and publishing,
commands refused; true = motors on holding the present positions); ``/diagnostics``
(diagnostic_msgs/DiagnosticArray, 1 Hz), status names ``'<node fully qualified name>: loop'``
and ``'<node fully qualified name>: <device>'`` (two drivers never collide).  The loop status
carries the worst cycle (``max_cycle_time``), the longest time between two cycle starts since
the start (``max_period``) and since the previous report (``window_max_period``), and the
publisher thread's ``publish_dropped`` / ``publish_errors`` / ``max_publish_time``; after a
configure or activate that failed (``autostart`` included) it is ERROR with the reason
(``last_error``) until a transition succeeds.

Publishing: the bus loop never calls ``publish()``; it leaves each sample in a one-slot mailbox
(:class:`~soft_ilc_ros.driver.publishing.LatestPublisher`) that a publisher thread drains (a
sample not yet taken is replaced by the newer one and counted).  rclpy's ``publish()`` holds the
GIL while the DataWriter sends, so the publisher thread (and the diagnostics timer) publish with
:func:`~soft_ilc_ros.nodes.ros_common.publish_releasing_gil`: a blocked send holds up only the
publishing thread, never the bus loop.  The participant starts without Fast DDS's
shared-memory transport, whose port health check can block a send 0.33 s when a peer joins
(:func:`~soft_ilc_ros.nodes.ros_common.configure_dds_transport`).

Real-time priority: ``realtime_priority`` N (read-only; default 0 = normal scheduling; 50, as
ros2_control's ``thread_priority``, in config/hardware/qbmove_hardware.yaml) puts the bus loop
thread at ``SCHED_FIFO`` N, the process's other threads at ``SCHED_FIFO`` 1, locks the memory and
freezes the collector's heap (:func:`soft_ilc_ros.realtime.make_realtime`); refused (no
CAP_SYS_NICE): one warning, normal scheduling.  The loop status reports it
(``realtime_policy``, ``realtime_priority``, ``realtime_error``, ``memory_locked``).  A serial
adapter's (or the emulator's pty's) data reaches the loop through the kernel's unbound kworkers,
which run at normal priority: on a loaded machine they, not the loop, bound the worst period
(bench/bench_peer_kill.py ``--kernel-threads-fifo``).
"""
from __future__ import annotations

import functools
import sys
import traceback

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from soft_ilc_ros.driver.joint_state_cdr import JointStateEncoder
from soft_ilc_ros.driver.publishing import LatestPublisher
from soft_ilc_ros.driver.qbmove_hw import (QBMOVE_DRIVER_SCHEMA, QbmoveDriverSettings,
                                           QbmoveHardware)
from soft_ilc_ros.errors import ConfigError, SoftIlcError, StateError
from soft_ilc_ros.nodes.fast_path import FastPath
from soft_ilc_ros.nodes.ros_common import (declare_parameters, plain_value,
                                           publish_releasing_gil, raise_priority, run_node,
                                           tighten_switch_interval)
from std_srvs.srv import SetBool, Trigger

NODE_NAME = 'qbmove_driver'
#: Nice decrement of the driver process (its bus loop is real time; see ros_common.raise_priority).
DRIVER_NICE = 10
SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE
ERROR = TransitionCallbackReturn.ERROR


class _SafeLogger:
    """
    The node's logger while its context is up, plain stderr lines after rclpy shut down.

    The loop thread and ``destroy_node`` (Ctrl-C / SIGTERM path) may log after the context went
    down; the rcl logger would then fail to publish to ``/rosout``.
    """

    def __init__(self, node):
        self._node = node
        self._name = node.get_name()

    def _emit(self, level: str, msg: str, **kw) -> None:
        if self._node.context.ok():
            try:
                getattr(self._node.get_logger(), level)(msg, **kw)
                return
            except Exception:  # noqa: BLE001 - the context went down meanwhile
                pass
        print(f'[{level.upper()}] [{self._name}]: {msg}', file=sys.stderr, flush=True)

    def info(self, msg: str, **kw) -> None:
        """Log ``msg`` at INFO."""
        self._emit('info', msg, **kw)

    def warning(self, msg: str, **kw) -> None:
        """Log ``msg`` at WARN."""
        self._emit('warning', msg, **kw)

    def error(self, msg: str, **kw) -> None:
        """Log ``msg`` at ERROR."""
        self._emit('error', msg, **kw)


def _logged(callback):
    """Log an exception of a transition callback (rclpy swallows it); return ERROR."""
    @functools.wraps(callback)
    def wrapper(self, state):
        try:
            return callback(self, state)
        except Exception as exc:  # noqa: BLE001 - reported, then handled by on_error
            self._start_error = f'{callback.__name__} raised {exc!r}'
            self._safe_log.error(f'{callback.__name__} raised {exc!r}:\n'
                                 f'{traceback.format_exc()}')
            return ERROR
    return wrapper


class QbmoveDriverNode(LifecycleNode):
    """Lifecycle node driving the qbmove devices of one serial port / CAN bus."""

    def __init__(self, node_name: str = NODE_NAME, **kwargs):
        super().__init__(node_name, **kwargs)
        try:
            self._values = declare_parameters(self, QBMOVE_DRIVER_SCHEMA)
        except BaseException:
            super().destroy_node()       # release the rcl node before the context goes away
            raise
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._safe_log = _SafeLogger(self)
        self.hw: QbmoveHardware | None = None
        self._js_pub = None
        self._cmd_sub = None
        self._cmd_fast: FastPath | None = None
        self._info_srv = None
        self._motors_srv = None
        #: why the last configure / activate failed ('' after a success): the diagnostics say it
        self._start_error = ''
        self._encoder: JointStateEncoder | None = None     # joint_states names laid out once
        self._outbox = LatestPublisher(self._publish_now, name='qbmove_publisher',
                                       on_error=self._on_publish_error)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._diag_timer = self.create_timer(1.0, self._on_diag_timer)
        if self._values['autostart']:
            if self.trigger_configure() == SUCCESS:
                self.trigger_activate()
            if self.hw is None or not self.hw.active:
                self._start_error = self._start_error or 'not active after configure + activate'

    # ------------------------------------------------------------------ parameters
    def parameter_values(self) -> dict:
        """Return the driver parameters as plain Python values (unset ones left out)."""
        return dict(self._values)

    def _on_set_parameters(self, params) -> SetParametersResult:
        values = self.parameter_values()
        for p in params:
            values[p.name] = plain_value(p.value)
        try:
            QbmoveDriverSettings.from_params(values)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._values = values
        return SetParametersResult(successful=True, reason='applies at the next configure')

    # ------------------------------------------------------------------ lifecycle
    @_logged
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            settings = QbmoveDriverSettings.from_params(self.parameter_values())
            hw = QbmoveHardware(settings, logger=self._safe_log)
            hw.configure()
        except SoftIlcError as exc:
            self._start_error = f'configure failed: {exc}'
            self._safe_log.error(self._start_error)
            return FAILURE
        self._start_error = ''
        self.hw = hw
        self._js_pub = self.create_lifecycle_publisher(JointState, 'joint_states', 10)
        if settings.executor == 'events':      # the command subscription on the fast path
            self._cmd_fast = FastPath(self, JointState, self.resolve_topic_name('command'),
                                      self._on_command, QoSProfile(depth=10),
                                      thread_name='qbmove_commands')
        else:
            self._cmd_sub = self.create_subscription(JointState, 'command', self._on_command,
                                                     10)
        self._info_srv = self.create_service(Trigger, '~/get_info', self._on_get_info)
        self._motors_srv = self.create_service(SetBool, '~/set_motors', self._on_set_motors)
        names = ', '.join(f'{n} (ID {i})'
                          for n, i in zip(settings.device_names, settings.device_ids))
        self._safe_log.info(f'configured {names} on {settings.port_name}')
        return super().on_configure(state)

    @_logged
    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        # the bus loop thread must get the GIL right after each reply, also while the executor runs
        tighten_switch_interval(1.0 / self.hw.settings.rate)
        try:
            self.hw.activate(self._publish_sample)
        except SoftIlcError as exc:
            self._start_error = f'activate failed (motors off): {exc}'
            self._safe_log.error(self._start_error)
            return FAILURE
        self._start_error = ''
        self._safe_log.info(f'motors on, loop at {self.hw.settings.rate:g} Hz')
        return super().on_activate(state)

    @_logged
    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        super().on_deactivate(state)
        crashed = self.hw.fatal is not None
        if self.hw.deactivate():
            self._safe_log.info('motors off')
        return ERROR if crashed else SUCCESS

    @_logged
    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return super().on_cleanup(state)

    @_logged
    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        return SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._safe_log.error(f'error while in {state.label}: motors off, port closed')
        self._release()
        return SUCCESS

    def _release(self) -> None:
        """Motors off, port closed, interfaces removed (idempotent)."""
        if self.hw is not None:
            self.hw.close()
            self.hw = None
        fast, self._cmd_fast = self._cmd_fast, None
        if fast is not None:
            fast.close()
        for attr, destroy in (('_js_pub', self.destroy_lifecycle_publisher),
                              ('_cmd_sub', self.destroy_subscription),
                              ('_info_srv', self.destroy_service),
                              ('_motors_srv', self.destroy_service)):
            entity = getattr(self, attr)
            if entity is not None:
                setattr(self, attr, None)
                try:
                    destroy(entity)
                except Exception:  # noqa: BLE001 - context may already be shut down
                    pass

    def destroy_node(self):
        """Ctrl-C / SIGTERM path too: motors off and port closed before the node goes."""
        hw, self.hw = self.hw, None
        if hw is not None:
            hw.close()
            self._safe_log.info('motors off, port closed')
        outbox = getattr(self, '_outbox', None)
        if outbox is not None:
            outbox.close()
        fast = getattr(self, '_cmd_fast', None)
        if fast is not None:
            self._cmd_fast = None
            fast.close()
        super().destroy_node()

    # ------------------------------------------------------------------ data path
    def _publish_sample(self, smp) -> None:            # loop thread: hand over, never publish
        self._outbox.offer(smp)

    def _publish_now(self, smp) -> None:               # publisher thread
        pub = self._js_pub
        if pub is None:
            return
        hw = self.hw
        age = max(0.0, hw.clock() - smp.stamp) if hw is not None else 0.0
        t_ns = self.get_clock().now().nanoseconds - int(age * 1e9)
        enc = self._encoder
        if enc is None or enc.names != list(smp.names):     # serialized without a message
            enc = self._encoder = JointStateEncoder(smp.names)
        try:
            publish_releasing_gil(pub, enc.encode_ns(t_ns, smp.position, smp.velocity,
                                                     smp.effort))
        except Exception:  # noqa: BLE001 - Ctrl-C / SIGTERM shut the context down under the loop
            if self.context.ok():
                raise

    def _on_publish_error(self, exc: BaseException) -> None:
        self._safe_log.error(f'publishing joint_states failed: {exc!r}',
                             throttle_duration_sec=1.0)

    def _on_command(self, msg: JointState) -> None:
        hw = self.hw
        if hw is None or not hw.active:
            self._safe_log.warning('command ignored: driver not active',
                                   throttle_duration_sec=2.0)
            return
        out = hw.command(list(msg.name), list(msg.position))
        if not out.ok:
            self._safe_log.warning(f'command rejected: {out.reason}', throttle_duration_sec=1.0)
        elif out.clamped:
            self._safe_log.warning(f'command clamped to the limits: {list(out.clamped)}',
                                   throttle_duration_sec=1.0)

    def _on_set_motors(self, request, response):
        hw = self.hw
        try:
            if hw is None:
                raise StateError('set_motors: the driver is not configured')
            response.message = hw.set_motors(bool(request.data))
            response.success = True
            self._safe_log.info(response.message)
        except SoftIlcError as exc:
            response.success, response.message = False, str(exc)
            self._safe_log.error(response.message)
        return response

    def _on_get_info(self, request, response):
        hw = self.hw
        response.success = hw is not None
        response.message = hw.info_json() if hw is not None else '{"error": "not configured"}'
        return response

    # ------------------------------------------------------------------ diagnostics / watchdog
    def diagnostics_message(self) -> DiagnosticArray:
        """Build the ``/diagnostics`` array, names prefixed with the fully qualified name."""
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        prefix = self.get_fully_qualified_name()
        hw = self.hw
        if hw is None:
            if self._start_error:
                arr.status.append(DiagnosticStatus(
                    level=DiagnosticStatus.ERROR, name=f'{prefix}: loop',
                    message=f'not configured: {self._start_error}',
                    values=[KeyValue(key='active', value='False'),
                            KeyValue(key='last_error', value=self._start_error)]))
            else:
                arr.status.append(DiagnosticStatus(level=DiagnosticStatus.OK,
                                                   name=f'{prefix}: loop',
                                                   message='not configured'))
            return arr
        pub = self._outbox.stats()
        for st in hw.diagnostics(prefix):
            values, level, message = dict(st.values), st.level, st.message
            if st.name == f'{prefix}: loop':
                values.update(publish_dropped=str(pub['dropped']),
                              publish_errors=str(pub['errors']),
                              max_publish_time=f'{pub["max_publish_time"]:.6f}')
                if self._start_error and not hw.active:     # configured, activate failed
                    level, message = 2, f'{message}; {self._start_error}'
                    values['last_error'] = self._start_error
            arr.status.append(DiagnosticStatus(
                level=bytes([level]), name=st.name, message=message,
                hardware_id=st.hardware_id,
                values=[KeyValue(key=k, value=v) for k, v in values.items()]))
        return arr

    def _on_diag_timer(self) -> None:
        publish_releasing_gil(self._diag_pub, self.diagnostics_message())
        hw = self.hw
        if hw is not None and hw.fatal is not None and not hw.active and hw.devices:
            self._safe_log.error(f'loop failed ({hw.fatal!r}): going through on_error')
            self.trigger_deactivate()


def main(args=None) -> int:
    """Console script ``qbmove_driver``."""
    # a real-time bus loop; before rclpy.init so every thread inherits it
    raise_priority(DRIVER_NICE, floor=-DRIVER_NICE)
    return run_node(QbmoveDriverNode, args=args)


if __name__ == '__main__':
    raise SystemExit(main())
