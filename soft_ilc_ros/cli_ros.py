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
ROS subcommands of ``soft-ilc``: talk to a running controller node, run the demo, draw reports.

::

    soft-ilc trial|learn|update|reset|abort [--ns NS] [--node controller]... [--timeout S]
    soft-ilc demo [--iterations N] [--out DIR] [--config config/paper_exp1.yaml]
    soft-ilc report DIR

``trial`` ... ``abort`` call the controller's ``std_srvs/Trigger`` services exactly as
``ros2 service call /controller/run_trial std_srvs/srv/Trigger`` would and print the JSON reply
(exit status 0 on success, 1 when the node refused or the trial aborted, 2 when the service is
not there).  ``--node`` may be repeated: the services of all the nodes (e.g. the controllers of
one sync group) are called at once and every reply is printed, headed by its node; the status
is then the worst one.  Ctrl-C during ``trial``, ``learn`` or ``update`` calls the nodes'
``~/abort`` (the robot holds) before exiting with status 130.  ``demo`` starts ``sim_driver`` and
``controller`` as processes (like a launch file), learns paper Experiment 1 and writes bags and
PNG plots.  ``report`` reads the bags of a run.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import random
import subprocess
import sys
import threading
import time

from soft_ilc_ros.errors import ConfigError, SoftIlcError, StateError
from soft_ilc_ros.processes import node_command, raise_priority_preexec, stop_process
from soft_ilc_ros.progress import ProgressBar

SERVICES = {'trial': 'run_trial', 'learn': 'learn', 'update': 'update', 'reset': 'reset',
            'abort': 'abort', 'identify': 'identify'}
EXIT_OK, EXIT_REFUSED, EXIT_UNAVAILABLE, EXIT_INTERRUPTED = 0, 1, 2, 130
#: Seconds to wait for the reply of the ``~/abort`` sent on Ctrl-C.
ABORT_TIMEOUT = 5.0
DEFAULT_CONFIG = 'paper_exp1.yaml'


class ServiceUnavailable(SoftIlcError):
    """The controller's service did not appear in time."""


# ============================================================================ service calls
def service_name(ns: str, node: str, service: str) -> str:
    """Fully qualified name ``/ns/node/service`` of a controller service."""
    parts = [p for p in (ns or '').strip('/').split('/') if p] + [node.strip('/'), service]
    return '/' + '/'.join(parts)


class TriggerClient:
    """
    A private rclpy context + node to call ``std_srvs/Trigger`` services (no signal handlers).

    Use as a context manager; :meth:`call` returns ``(success, message)``.
    """

    def __init__(self, name: str = 'soft_ilc_cli'):
        import rclpy
        from rclpy.signals import SignalHandlerOptions

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f'{name}_{os.getpid()}_{random.randrange(1 << 16)}',
                                      context=self.context)
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._clients = {}

    def wait(self, service: str, timeout: float) -> None:
        """Wait until ``service`` is offered; :class:`ServiceUnavailable` after ``timeout`` s."""
        from std_srvs.srv import Trigger
        client = self._clients.get(service)
        if client is None:
            client = self._clients[service] = self.node.create_client(Trigger, service)
        if not client.wait_for_service(timeout_sec=timeout):
            raise ServiceUnavailable(f'service {service} (std_srvs/srv/Trigger) not available '
                                     f'within {timeout:g} s: is the controller running '
                                     f'(ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID", "0")})?')
        return client

    def call(self, service: str, timeout: float | None = None,
             wait: float = 10.0) -> tuple[bool, str]:
        """Call ``service``; ``timeout`` (s) bounds the wait for the reply (None = forever)."""
        return self.call_many([service], timeout, wait)[0]

    def call_many(self, services, timeout: float | None = None, wait: float = 10.0,
                  partial: bool = False) -> list[tuple[bool, str]]:
        """
        Call every service of ``services`` at once; return their ``(success, message)``.

        The requests are sent together (after every service was found), so nodes that wait
        for each other (a sync group) are triggered within milliseconds.  A reply missing after
        ``timeout`` raises :class:`ServiceUnavailable`, or with ``partial`` is returned as
        ``(False, '{"error": "no reply within ..."}')``.
        """
        from std_srvs.srv import Trigger
        clients = [self.wait(s, wait) for s in services]
        futures = [c.call_async(Trigger.Request()) for c in clients]
        deadline = None if timeout is None else time.monotonic() + timeout
        # short waits: a blocking wait in rcl would hold Ctrl-C back until the reply
        for future in futures:
            while not future.done() and (deadline is None or time.monotonic() < deadline):
                step = 0.1 if deadline is None else max(min(0.1, deadline - time.monotonic()), 0)
                self.executor.spin_until_future_complete(future, timeout_sec=step)
        late = [s for s, f in zip(services, futures) if not f.done()]
        for f in futures:
            if not f.done():
                f.cancel()
        if late and not partial:
            raise ServiceUnavailable(f'{", ".join(late)}: no reply within {timeout:g} s')
        error = json.dumps({'error': f'no reply within {timeout} s'})
        return [(bool(f.result().success), str(f.result().message)) if f.done() and
                f.result() is not None else (False, error) for f in futures]

    def close(self) -> None:
        try:
            self.executor.shutdown()
            self.node.destroy_node()
        finally:
            self._rclpy.try_shutdown(context=self.context)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _ensure_ros_env() -> None:
    """Loopback discovery and (if unset) a random domain id, for this process and its children."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if not os.environ.get('ROS_DOMAIN_ID'):
        os.environ['ROS_DOMAIN_ID'] = str(random.randint(1, 100))


def _print_reply(success: bool, message: str) -> None:
    try:
        text = json.dumps(json.loads(message), indent=2)
    except ValueError:
        text = message
    print(f'success: {str(success).lower()}')
    print(text)


def _abort_after_interrupt(client, ns: str, node: str) -> None:
    """Call ``~/abort`` of the node whose job was interrupted by Ctrl-C; report the reply."""
    abort = service_name(ns, node, SERVICES['abort'])
    for attempt in range(2):
        try:
            if attempt:                               # the interrupted executor may be unusable
                client = TriggerClient('soft_ilc_cli_abort')
            try:
                success, message = client.call(abort, timeout=ABORT_TIMEOUT, wait=ABORT_TIMEOUT)
            finally:
                if attempt:
                    client.close()
        except KeyboardInterrupt:
            print('interrupted again: ~/abort not confirmed', file=sys.stderr)
            return
        except Exception as exc:                      # report, try once more
            error = exc
            continue
        print(f'interrupted: called {abort}: {message}', file=sys.stderr)
        return
    print(f'interrupted: could not call {abort} ({error}); call it yourself: '
          f'ros2 service call {abort} std_srvs/srv/Trigger', file=sys.stderr)


def _cmd_service(args) -> int:
    nodes = list(dict.fromkeys(args.node or ['controller']))     # repeated: once each
    services = [service_name(args.ns, n, SERVICES[args.command]) for n in nodes]
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    try:
        with TriggerClient() as client:
            if args.command not in ('abort', 'reset'):   # ready for Ctrl-C: discovered now
                for n in nodes:
                    client.wait(service_name(args.ns, n, SERVICES['abort']), args.wait)
            try:
                replies = client.call_many(services, timeout=args.timeout, wait=args.wait,
                                           partial=len(services) > 1)
            except KeyboardInterrupt:
                if args.command in ('abort', 'reset'):
                    raise
                for n in nodes:
                    _abort_after_interrupt(client, args.ns, n)
                return EXIT_INTERRUPTED
    except ServiceUnavailable as exc:
        print(f'error: {exc}', file=sys.stderr)
        return EXIT_UNAVAILABLE
    except KeyboardInterrupt:
        print('interrupted', file=sys.stderr)
        return EXIT_INTERRUPTED
    for service, (success, message) in zip(services, replies):
        if len(services) > 1:
            print(f'node: {service.rsplit("/", 1)[0]}')
        _print_reply(success, message)
    return EXIT_OK if all(ok for ok, _ in replies) else EXIT_REFUSED


def cmd_identify(args) -> int:
    """``soft-ilc identify --node NAME``: call ``~/identify`` (Ctrl-C calls ``~/abort``)."""
    args.command = 'identify'
    return _cmd_service(args)


# ============================================================================ report
def _cmd_report(args) -> int:
    from soft_ilc_ros.recording.report import write_report
    try:
        paths = write_report(args.dir, args.out)
    except SoftIlcError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    for p in paths:
        print(p)
    return EXIT_OK


# ============================================================================ demo
def find_config(name: str) -> Path:
    """Find a config file by path, or by name in the installed share dir or the source tree."""
    p = Path(name).expanduser()
    if p.is_file():
        return p.resolve()
    candidates = [Path(__file__).resolve().parents[1] / 'config' / p.name]
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.insert(0, Path(get_package_share_directory('soft_ilc_ros')) / 'config' / p.name)
    except Exception:   # not installed with colcon: the source tree is enough
        pass
    for c in candidates:
        if c.is_file():
            return c
    raise ConfigError(f'--config: {name} not found (looked in '
                      f'{", ".join(map(str, [p] + candidates))})')


def _cmd_demo(args) -> int:
    _ensure_ros_env()
    try:
        config = find_config(args.config)
    except ConfigError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    out = Path(args.out).expanduser().resolve()
    out.mkdir(parents=True, exist_ok=True)
    (out / 'logs').mkdir(exist_ok=True)
    storage = out / 'storage'
    common = ['--ros-args', '--params-file', str(config)]
    ctrl_over = ['-p', f'storage_dir:={storage}', '-p', 'record:=true', '-p', 'auto_update:=true',
                 '-p', f'max_iterations:={max(args.iterations, 1)}']
    procs = {}
    print(f'soft-ilc demo: {config.name}, {args.iterations} iterations, ROS_DOMAIN_ID='
          f'{os.environ["ROS_DOMAIN_ID"]}, output {out}')
    bar = ProgressBar(args.iterations)
    ticker_stop = threading.Event()
    code = EXIT_OK
    try:
        for name, module, extra in (('sim_driver', 'soft_ilc_ros.nodes.sim_driver_node', []),
                                    ('controller', 'soft_ilc_ros.nodes.controller_node',
                                     ctrl_over)):
            log = open(out / 'logs' / f'{name}.log', 'w')
            # the controller raises its own
            pre = raise_priority_preexec() if name != 'controller' else None
            procs[name] = (subprocess.Popen(node_command(name, module) + common + extra,
                                            stdout=log, stderr=subprocess.STDOUT,
                                            start_new_session=True, preexec_fn=pre), log)
        with TriggerClient('soft_ilc_demo') as client:
            service = service_name('', 'controller', 'run_trial')
            deadline = time.monotonic() + args.startup_timeout
            while True:
                for name, (p, _) in procs.items():
                    if p.poll() is not None:
                        raise ServiceUnavailable(f'{name} exited with status {p.returncode} at '
                                                 f'start-up; see {out / "logs" / (name + ".log")}')
                try:
                    client.wait(service, 1.0)
                    break
                except ServiceUnavailable:
                    if time.monotonic() > deadline:
                        raise

            def tick():
                while not ticker_stop.wait(0.5):
                    bar.show()
            threading.Thread(target=tick, daemon=True).start()
            for i in range(args.iterations):
                bar.text = f'trial {i + 1} running'
                success, message = client.call(service, timeout=args.trial_timeout)
                reply = json.loads(message)
                if not success:
                    bar.clear()
                    print(f'trial refused/aborted: {reply.get("error") or reply.get("reason")}',
                          file=sys.stderr)
                    code = EXIT_REFUSED
                    break
                bar.update(i + 1, f'E({reply["k"]}) = {reply["E"]:.5f} rad')
                if not bar.enabled:
                    print(f'iteration {reply["k"]}: E = {reply["E"]:.5f} rad, feedback rms = '
                          f'{reply["feedback_rms"]:.5f} rad, bag {reply.get("bag")}')
    except KeyboardInterrupt:
        print('\ninterrupted: stopping the nodes', file=sys.stderr)
        code = 130
    except (SoftIlcError, ValueError) as exc:
        bar.clear()
        print(f'error: {exc}', file=sys.stderr)
        code = 2
    finally:
        ticker_stop.set()
        bar.close()
        for name, (p, log) in reversed(list(procs.items())):
            stop_process(p)
            log.close()
    if code in (EXIT_OK, EXIT_REFUSED):
        from soft_ilc_ros.recording.report import write_report
        try:
            for p in write_report(storage, out / 'plots'):
                print(f'wrote {p}')
        except SoftIlcError as exc:
            print(f'error: report: {exc}', file=sys.stderr)
            code = code or 2
        print(f'bags under {storage}; node logs under {out / "logs"}')
    return code


# ============================================================================ teach
def record_demonstration(ns: str = '', devices=None, duration: float | None = None,
                         mode: str = 'hold', d_min: float = 0.0, rate: float = 50.0,
                         wait: float = 10.0, on_sample=None, stop=None, driver: str | None = None,
                         soften: float = 0.5):
    """
    Record a demonstration over ROS: hold the joints soft, record ``joint_states``.

    Subscribes ``joint_states`` and publishes on ``command`` (relative names, in ``ns``; the
    README's interface contract) at ``rate`` Hz: ``D_stiffness_virtual_joint`` = ``d_min`` and
    ``D_shaft_joint`` = r, with r the motors' measured mean at the start (``hold``: the joint
    keeps its place under load, a person moves it against the spring at minimum stiffness) or the
    measured shaft position of the last state (``follow``: the motors follow the hand).  ``off``:
    the hold at ``d_min`` for ``soften`` s, then the driver's motors are switched off through its
    ``~/set_motors`` (std_srvs/SetBool; ``driver`` names the node, default: the only one offering
    it in ``ns``) and nothing is commanded; they are switched on again at the end, holding where
    they are, also after Ctrl-C or an error.  Records the shaft positions with their header stamps
    until ``duration`` s have passed, ``stop()`` returns true, or Ctrl-C (the recording is kept).
    The driver keeps the last command.

    Returns
    -------
    t, q, devices
        Stamps (s, from the first sample), positions (K, J) and the device names.

    """
    import math

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState

    from soft_ilc_ros.driver.core import (command_joint_names, hold_position, MOTOR_1_SUFFIX,
                                          MOTOR_2_SUFFIX, SHAFT_SUFFIX)
    from soft_ilc_ros.ilc.demonstration import DemonstrationRecorder
    from soft_ilc_ros.nodes.ros_common import build_joint_state, parse_joint_state

    if mode not in ('hold', 'follow', 'off'):
        raise ConfigError(f"--mode: must be 'hold', 'follow' or 'off', got {mode!r}")
    if not (d_min >= 0.0 and math.isfinite(d_min)):
        raise ConfigError(f'--d-min: must be a stiffness input >= 0 rad, got {d_min!r}')
    ctx = rclpy.Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    ns_clean = '/' + (ns or '').strip('/') if (ns or '').strip('/') else None
    kwargs = {'namespace': ns_clean} if ns_clean else {}
    node = rclpy.create_node(f'soft_ilc_teach_{os.getpid()}', context=ctx, **kwargs)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     history=HistoryPolicy.KEEP_LAST)
    state = {'last': None, 'rec': None, 'devices': list(devices) if devices else None,
             'r': None, 'follow': None, 'limp': False}

    def on_state(msg):
        st = parse_joint_state(msg)
        pos = st.as_dict('position')
        if state['devices'] is None:
            state['devices'] = [n[:-len(SHAFT_SUFFIX)] for n in st.names
                                if n.endswith(SHAFT_SUFFIX)]
        devs = state['devices']
        try:
            q = [pos[d + SHAFT_SUFFIX] for d in devs]
        except KeyError:
            return                                     # another driver's devices
        if state['rec'] is None:
            if not devs:
                return
            state['rec'] = DemonstrationRecorder(len(devs))
            th1 = [pos.get(d + MOTOR_1_SUFFIX, math.nan) for d in devs]
            th2 = [pos.get(d + MOTOR_2_SUFFIX, math.nan) for d in devs]
            r = hold_position(th1, th2)
            state['r'] = [float(x) if math.isfinite(x) else float(qi) for x, qi in zip(r, q)]
        state['rec'].add(st.t_ns * 1e-9, q)
        state['follow'] = q
        if on_sample is not None:
            on_sample(len(state['rec']))

    node.create_subscription(JointState, 'joint_states', on_state, qos)
    pub = node.create_publisher(JointState, 'command', qos)

    def publish():
        if state['r'] is None or state['limp']:
            return
        devs = state['devices']
        r = state['follow'] if mode == 'follow' else state['r']
        names = command_joint_names(devs)
        values = []
        for name in names:
            dev = next(d for d in devs if name.startswith(d + '_'))
            values.append(float(d_min) if name.endswith('_stiffness_virtual_joint')
                          else float(r[devs.index(dev)]))
        pub.publish(build_joint_state(node.get_clock().now().nanoseconds, names, values))

    node.create_timer(1.0 / float(rate), publish)
    try:
        deadline = time.monotonic() + float(wait)
        while state['rec'] is None:
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline:
                who = 'the devices ' + ', '.join(devices) if devices else 'a driver'
                raise ServiceUnavailable(
                    f'no joint_states of {who} within {wait:g} s on '
                    f'{node.resolve_topic_name("joint_states")} '
                    f'(ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID", "0")})')
        publish()
        motors = None
        try:
            if mode == 'off':
                motors = _set_motors_client(node, executor, ns_clean, driver, wait)
                soft_end = time.monotonic() + float(soften)     # soften first, then limp
                while time.monotonic() < soft_end:
                    executor.spin_once(timeout_sec=0.02)
                state['limp'] = True
                _call_set_motors(node, executor, motors, False, wait)
            end = None if duration is None else time.monotonic() + float(duration)
            while (end is None or time.monotonic() < end) and not (stop and stop()):
                executor.spin_once(timeout_sec=0.02)
        except KeyboardInterrupt:
            pass                                       # Ctrl-C ends the demonstration
        finally:
            if state['limp']:
                # motors on again, holding where they are (also after Ctrl-C or an error)
                _call_set_motors(node, executor, motors, True, wait)
        t, q = state['rec'].arrays()
        return t, q, list(state['devices'])
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def _set_motors_client(node, executor, ns_clean, driver, wait):
    """Make a client of the driver's ``~/set_motors`` (``driver`` or the only one in ``ns``)."""
    from std_srvs.srv import SetBool
    prefix = (ns_clean or '') + '/'
    if driver:
        name = driver if driver.startswith('/') else prefix + driver.strip('/')
        name = name.rstrip('/') + '/set_motors'
    else:
        deadline = time.monotonic() + float(wait)
        while True:
            found = sorted(n for n, types in node.get_service_names_and_types()
                           if n.endswith('/set_motors') and 'std_srvs/srv/SetBool' in types
                           and n.startswith(prefix) and n.count('/') == prefix.count('/') + 1)
            if len(found) == 1:
                name = found[0]
                break
            if len(found) > 1:
                raise ConfigError('--mode off: several drivers offer ~/set_motors in '
                                  f'{prefix!r}: {", ".join(found)}; choose one with --driver')
            if time.monotonic() > deadline:
                raise ServiceUnavailable(
                    f'--mode off: no driver offers ~/set_motors in {prefix!r} within {wait:g} s '
                    f'(ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID", "0")}); name it with '
                    '--driver')
            executor.spin_once(timeout_sec=0.1)
    client = node.create_client(SetBool, name)
    if not client.wait_for_service(timeout_sec=float(wait)):
        raise ServiceUnavailable(f'--mode off: {name} not available within {wait:g} s')
    return client


def _call_set_motors(node, executor, client, on: bool, wait: float) -> str:
    """Call ``~/set_motors`` and wait for the reply; raise StateError when it failed."""
    from std_srvs.srv import SetBool
    if client is None:
        return ''
    req = SetBool.Request()
    req.data = bool(on)
    future = client.call_async(req)
    deadline = time.monotonic() + max(float(wait), 5.0)
    while not future.done():
        if time.monotonic() > deadline:
            raise StateError(f'{client.srv_name}: no reply within {max(wait, 5.0):g} s '
                             f'(motors {"on" if on else "off"} requested)')
        executor.spin_once(timeout_sec=0.02)
    res = future.result()
    if not res.success:
        raise StateError(f'{client.srv_name} {str(bool(on)).lower()}: {res.message}')
    return res.message


# ============================================================================ argparse
def register(subparsers) -> None:
    """Add ``demo trial learn update reset abort report`` to the ``soft-ilc`` parser."""
    helps = {'trial': 'run one trial (~/run_trial), with auto_update also the update',
             'learn': 'trials + updates until error_threshold or max_iterations (~/learn)',
             'update': 'off-line update from the last trial (~/update)',
             'reset': 'forget the learned feed-forward, back to r0 (~/reset)',
             'abort': 'stop the running trial and hold position (~/abort)'}
    for cmd, text in helps.items():
        p = subparsers.add_parser(cmd, help=text, description=text)
        p.add_argument('--ns', default='', help='namespace of the controller node (default: none)')
        p.add_argument('--node', action='append', default=None,
                       help='controller node name (default: controller); repeat it to call '
                            'several nodes at once (a sync group)')
        p.add_argument('--timeout', type=float, default=None,
                       help='seconds to wait for the reply (default: forever)')
        p.add_argument('--wait', type=float, default=10.0,
                       help='seconds to wait for the service to appear (default: 10)')
        p.set_defaults(func=_cmd_service, command=cmd)
    p = subparsers.add_parser('demo', help='sim_driver + controller learning paper Experiment 1',
                              description='Start sim_driver and controller, learn, write bags and '
                                          'plots.')
    p.add_argument('--iterations', type=int, default=10, help='number of trials (default 10)')
    p.add_argument('--out', default='soft_ilc_demo',
                   help='output directory (default ./soft_ilc_demo)')
    p.add_argument('--config', default=DEFAULT_CONFIG,
                   help=f'params YAML (default {DEFAULT_CONFIG})')
    p.add_argument('--startup-timeout', type=float, default=60.0, help='s to wait for the nodes')
    p.add_argument('--trial-timeout', type=float, default=300.0, help='s to wait for one trial')
    p.set_defaults(func=_cmd_demo)
    p = subparsers.add_parser('report', help='plots of a run from its bags',
                              description='Read the iteration bags under DIR; draw E(k), feedback '
                                          'RMS, tracking.')
    p.add_argument('dir', help='directory holding the bags (searched recursively)')
    p.add_argument('--out', default=None, help='where to write the PNGs (default DIR/plots)')
    p.set_defaults(func=_cmd_report)
