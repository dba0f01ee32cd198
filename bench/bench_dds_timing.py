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
DDS timing of the sim driver <-> controller loop (3 joints at 200, 500, 1000 Hz).

Starts the real ``sim_driver`` executable as its own process (both loop modes: ``thread`` =
absolute-deadline loop in a dedicated thread, ``timer`` = rclpy timer in the executor) and either

* ``--controller echo``: in this process, a minimal echo controller that answers every
  ``joint_states`` message with a ``command`` (hold the measured position, stiffness 0) stamped
  with the state's stamp, or
* ``--controller real``: the real ``controller`` executable (its own process) running one ILC trial
  (3-joint minimum-jerk motion) at ``control_rate`` = the driver rate, once per combination of
  its ``step_mode`` (``--step-modes thread callback``); its commands carry the stamp of the
  joint state they were computed from, so "latency" is then the same round trip as with the
  echo controller.

Printed per case:

* driver rate: achieved cycle rate of the driver loop and its period jitter |T - 1/rate| p50/p99
  (from the driver's own ~/timing report over the measuring window);
* rx rate: echo: joint_states rate seen by the controller; real: command rate arriving at the
  driver;
* latency: joint_state stamp (measurement time) -> command arrival at the driver, p50/p99,
  i.e. the full driver -> controller -> driver path through DDS (same host, loopback).

Usage: ``.venv/bin/python bench/bench_dds_timing.py [--controller echo|real|both] [--duration 1.5]
[--rates 200 500 1000] [--modes thread timer] [--real-modes thread]
[--step-modes thread callback] [--executors single_threaded events]
[--driver-executor same|single_threaded|events] [--priority none|nice|fifo|param]
[--repeat N]`` (default: everything once, about 70 s).  ``--executors``: the controller's
``executor`` parameter (``events`` = the fast path of :mod:`soft_ilc_ros.nodes.fast_path`; the
echo controller then spins an EventsExecutor too); ``--driver-executor``: the sim_driver's
``executor`` (who serves its ``command`` subscription; default: the controller's value);
``--priority``: start the driver and the
real controller under ``nice -n -10`` or ``chrt -f 10`` (every thread of the process; run the
bench itself under ``chrt`` as well for the echo controller), or (``param``) with their
``realtime_priority`` parameter at ``PARAM_PRIORITY`` (the loop / fast-path / trial thread at
SCHED_FIFO, the other threads at SCHED_FIFO 1, memory locked, heap frozen:
:mod:`soft_ilc_ros.realtime`; the echo controller's spinning thread likewise).  Every row also
shows the load average when the case started.  The goals reported at the end: at 500 Hz the
latency p99 is at most 1 ms; at 1 kHz the achieved rate is within 1 % of the target without
overruns; on a shared machine use ``--repeat 5`` and read the medians.  The configuration that
reaches them here: ``--controller real --step-modes callback --executors events --priority
param`` (controller and driver on their fast paths, both at ``realtime_priority`` 50).
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import threading
import time

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
import rclpy  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.experimental import EventsExecutor  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from soft_ilc_ros.driver.core import joint_names  # noqa: E402
from soft_ilc_ros.realtime import make_realtime  # noqa: E402
from std_msgs.msg import String  # noqa: E402

JOINTS = ['qbmove1', 'qbmove2', 'qbmove3']
#: SCHED_FIFO priority of the driver and controller processes with ``--priority fifo``.
FIFO_PRIORITY = 10
#: ``realtime_priority`` of the driver and controller with ``--priority param``.
PARAM_PRIORITY = 50
EXECUTORS = ('single_threaded', 'events')
DRIVER = [sys.executable, '-m', 'soft_ilc_ros.nodes.sim_driver_node']


def driver_params_file(directory: Path) -> Path:
    """sim_driver section for a 3-joint chain (defaults of RobotConfig otherwise)."""
    path = directory / 'bench_dds.yaml'
    # '/**/': matches the node in any namespace
    path.write_text('/**/sim_driver:\n  ros__parameters:\n'
                    f'    joints: [{", ".join(JOINTS)}]\n'
                    '    initial_position: [0.0, 0.0, 0.0]\n'
                    '    command_timeout: 1.0\n')
    return path


class EchoController:
    """Answers each joint_states with a command carrying the state's stamp (measures rx rate)."""

    def __init__(self, node):
        self.node = node
        self.names = []
        for j in JOINTS:
            jn = joint_names(j)
            self.names += [jn.shaft, jn.stiffness]
        self.shaft_idx = None
        self.pub = node.create_publisher(JointState, 'command', 10)
        node.create_subscription(JointState, 'joint_states', self.on_state, 10)
        node.create_subscription(String, 'sim_driver/timing', self.on_timing, 10)
        self.count = 0
        self.timing = []

    def on_state(self, msg: JointState) -> None:
        if self.shaft_idx is None:
            # fixed layout
            self.shaft_idx = [list(msg.name).index(joint_names(j).shaft) for j in JOINTS]
        self.count += 1
        cmd = JointState()
        cmd.header.stamp = msg.header.stamp
        cmd.name = self.names
        pos = []
        for i in self.shaft_idx:
            pos += [msg.position[i], 0.0]
        cmd.position = pos
        self.pub.publish(cmd)

    def on_timing(self, msg: String) -> None:
        self.timing.append(json.loads(msg.data))


def set_double(node, service, name, value, timeout=5.0) -> None:
    client = node.create_client(SetParameters, service)
    if not client.wait_for_service(timeout_sec=timeout):
        raise RuntimeError(f'{service} not available')
    req = SetParameters.Request()
    value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))
    req.parameters = [ParameterMsg(name=name, value=value)]
    fut = client.call_async(req)
    t_end = time.monotonic() + timeout
    while not fut.done() and time.monotonic() < t_end:
        time.sleep(0.01)
    if not fut.done() or not fut.result().results[0].successful:
        raise RuntimeError(f'setting {name} on {service} failed')
    node.destroy_client(client)


def spin_events(ex, stop: threading.Event, priority: int = 0) -> None:
    """Spin an EventsExecutor here (its spin() outside the main thread delivers nothing)."""
    make_realtime(priority)
    try:
        while not stop.is_set():
            ex.spin_once(timeout_sec=0.1)
    finally:
        ex.shutdown()


def priority_prefix(priority: str) -> list:
    """Command prefix of the driver / controller processes for ``--priority``."""
    if priority == 'nice':
        return ['nice', '-n', '-10']
    if priority == 'fifo':
        return ['chrt', '-f', str(FIFO_PRIORITY)]
    return []


def priority_args(priority: str) -> list:
    """ROS arguments of the driver / controller processes for ``--priority``."""
    return ['-p', f'realtime_priority:={PARAM_PRIORITY}'] if priority == 'param' else []


def run_case(rate: float, mode: str, duration: float, params: Path, domain: int,
             executor: str = 'single_threaded', priority: str = 'none',
             driver_executor: str = 'single_threaded') -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONPATH=str(ROOT))
    # private namespace: other robots on this domain do not interfere
    ns = f'/bench_dds_{os.getpid()}'
    proc = subprocess.Popen(
        [*priority_prefix(priority), *DRIVER, '--ros-args', '-r',
         f'__ns:={ns}', '--params-file', str(params),
         '-p', f'rate:={rate:.1f}', '-p', f'loop_mode:={mode}', '-p', 'timing_report_period:=30.0',
         '-p', f'executor:={driver_executor}', *priority_args(priority), '--log-level', 'warn'],
        env=env, cwd=str(ROOT), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('bench_echo_controller', namespace=ns, context=ctx)
    echo = EchoController(node)
    stop = threading.Event()
    if executor == 'events':
        ex = EventsExecutor(context=ctx)
        ex.add_node(node)
        spinner = threading.Thread(target=spin_events, daemon=True, args=(
            ex, stop, PARAM_PRIORITY if priority == 'param' else 0))
    else:
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        spinner = threading.Thread(target=ex.spin, daemon=True)
    spinner.start()
    try:
        t_end = time.monotonic() + 20.0
        while echo.count < 50 and time.monotonic() < t_end:      # discovery + warm-up
            if proc.poll() is not None:
                raise RuntimeError(f'sim_driver exited: {proc.stdout.read()}')
            time.sleep(0.05)
        if echo.count < 50:
            raise RuntimeError('no joint_states from sim_driver')
        time.sleep(0.5)
        # restart the driver's statistics: the next ~/timing report covers exactly this window
        set_double(node, f'{ns}/sim_driver/set_parameters', 'timing_report_period', duration)
        n0, t0 = echo.count, time.monotonic()
        n_reports = len(echo.timing)
        while len(echo.timing) == n_reports and time.monotonic() < t0 + duration + 10.0:
            time.sleep(0.02)
        n1, t1 = echo.count, time.monotonic()
        if len(echo.timing) == n_reports:
            raise RuntimeError('no ~/timing report from sim_driver')
        rep = echo.timing[-1]
        rep['rx_rate_hz'] = (n1 - n0) / (t1 - t0)
        return rep
    finally:
        if executor == 'events':
            stop.set()
            spinner.join(5.0)
        else:
            ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()


def real_params_file(directory: Path, rate: float, window: float) -> Path:
    """Write controller + sim_driver sections: 3 joints, a ``window`` s trial at ``rate``."""
    path = directory / f'bench_real_{int(rate)}.yaml'
    joints = ', '.join(JOINTS)
    path.write_text(f"""/**/controller:
  ros__parameters:
    joints: [{joints}]
    model: {{inertia: [0.005], damping: [0.02], load_torque: [0.0], spring: qbmove}}
    Q: [1.0, 0.01]
    R: 1.0
    control_rate: {rate:.1f}
    trajectory: {{type: min_jerk, duration: {window:.3f}, start: [0.0], goal: [0.3]}}
    stiffness: {{type: constant, value: [0.0]}}
    homing_time: 0.3
    settle_time: 0.2
    auto_update: false
    record: false
    storage_dir: {str(directory / 'store')}
/**/sim_driver:
  ros__parameters:
    joints: [{joints}]
    initial_position: [0.0, 0.0, 0.0]
    command_timeout: 1.0
""")
    return path


def run_real_case(rate: float, mode: str, duration: float, tmp: Path, domain: int,
                  step_mode: str = 'thread', executor: str = 'single_threaded',
                  priority: str = 'none', driver_executor: str = 'single_threaded') -> dict:
    """Run one trial of the real controller against the sim_driver; return the timing report."""
    from std_srvs.srv import Trigger

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONPATH=str(ROOT))
    ns = f'/bench_dds_{os.getpid()}'
    trial = duration + 1.0                      # the window sits inside the trial
    params = real_params_file(tmp, rate, trial)
    common = ['--ros-args', '-r', f'__ns:={ns}', '--params-file', str(params), '--log-level',
              'warn', *priority_args(priority)]
    prefix = priority_prefix(priority)
    driver = subprocess.Popen([*prefix, *DRIVER, *common,
                               '-p', f'rate:={rate:.1f}', '-p', f'loop_mode:={mode}',
                               '-p', 'timing_report_period:=60.0',
                               '-p', f'executor:={driver_executor}'],
                              env=env, cwd=str(ROOT), stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True)
    ctrl = subprocess.Popen([*prefix, sys.executable, '-m', 'soft_ilc_ros.nodes.controller_node',
                             *common, '-p', f'step_mode:={step_mode}',
                             '-p', f'executor:={executor}'],
                            env=env, cwd=str(ROOT), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('bench_observer', namespace=ns, context=ctx)
    timing = []
    node.create_subscription(String, 'sim_driver/timing',
                             lambda m: timing.append(json.loads(m.data)), 10)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    spinner = threading.Thread(target=ex.spin, daemon=True)
    spinner.start()
    try:
        client = node.create_client(Trigger, f'{ns}/controller/run_trial')
        t_end = time.monotonic() + 60.0
        while not client.wait_for_service(timeout_sec=0.2):
            for p, what in ((driver, 'sim_driver'), (ctrl, 'controller')):
                if p.poll() is not None:
                    raise RuntimeError(f'{what} exited: {p.stdout.read()}')
            if time.monotonic() > t_end:
                raise RuntimeError('controller ~/run_trial not available')
        while (node.count_publishers(f'{ns}/joint_states') < 1
               or node.count_subscribers(f'{ns}/joint_states') < 1
               or node.count_subscribers(f'{ns}/command') < 1):
            if time.monotonic() > t_end:
                raise RuntimeError('driver and controller did not discover each other')
            time.sleep(0.1)
        time.sleep(1.0)                          # let the controller receive a few states
        fut = client.call_async(Trigger.Request())
        time.sleep(0.3 + 0.2 + 0.5)             # homing + settle + 0.5 s into the trial
        if fut.done() and not fut.result().success:
            raise RuntimeError(f'run_trial failed at once: {fut.result().message}')
        n_reports = len(timing)
        set_double(node, f'{ns}/sim_driver/set_parameters', 'timing_report_period', duration)
        while len(timing) == n_reports and time.monotonic() < t_end + duration + 10.0:
            time.sleep(0.02)
        if len(timing) == n_reports:
            raise RuntimeError('no ~/timing report from sim_driver')
        rep = timing[-1]
        t_wait = time.monotonic() + 30.0
        while not fut.done() and time.monotonic() < t_wait:
            time.sleep(0.05)
        reply = json.loads(fut.result().message) if fut.done() else {'error': 'no reply'}
        rep['trial'] = reply
        rep['rx_rate_hz'] = rep.get('command_latency_n', 0) / duration
        return rep
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        for p in (ctrl, driver):
            p.terminate()
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()


def _median(values) -> float:
    import statistics
    values = [v for v in values if v == v]          # NaN: a failed run
    return statistics.median(values) if values else float('nan')


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--controller', choices=['echo', 'real', 'both'], default='both')
    ap.add_argument('--duration', type=float, default=1.5, help='measuring window per case (s)')
    ap.add_argument('--rates', type=float, nargs='+', default=[200.0, 500.0, 1000.0])
    ap.add_argument('--modes', nargs='+', default=['thread', 'timer'], choices=['thread', 'timer'],
                    help='driver loop modes (echo controller)')
    ap.add_argument('--real-modes', nargs='+', default=['thread'], choices=['thread', 'timer'],
                    help='driver loop modes with the real controller')
    ap.add_argument('--step-modes', nargs='+', default=['thread', 'callback'],
                    choices=['thread', 'callback'], help='controller step_mode values (real)')
    ap.add_argument('--executors', nargs='+', default=['single_threaded'], choices=EXECUTORS,
                    help="controller 'executor' values (real) / the echo controller's executor")
    ap.add_argument('--driver-executor', choices=('same',) + EXECUTORS, default='same',
                    help="the sim_driver's 'executor' (who serves its command subscription); "
                         "'same': the controller's")
    ap.add_argument('--priority', default='none', choices=['none', 'nice', 'fifo', 'param'],
                    help='start the driver (and the real controller) under nice -n -10 or '
                         f'chrt -f {FIFO_PRIORITY} (needs root / CAP_SYS_NICE)')
    ap.add_argument('--repeat', type=int, default=1,
                    help='run every case this many times (interleaved)')
    ap.add_argument('--domain', type=int,
                    default=int(os.environ.get('ROS_DOMAIN_ID', '0') or 0) or 42)
    args = ap.parse_args(argv)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        params = driver_params_file(Path(tmp))
        kinds = ['echo', 'real'] if args.controller == 'both' else [args.controller]
        cases = []
        for kind in kinds:
            if kind == 'echo':
                cases += [('echo', mode, (None, ex)) for mode in args.modes
                          for ex in args.executors]
            else:
                cases += [('real', mode, (step, ex)) for mode in args.real_modes
                          for step in args.step_modes for ex in args.executors]
        for kind, mode, (step, executor) in cases * max(1, args.repeat):
            for rate in args.rates:
                load = os.getloadavg()[0]
                drv = executor if args.driver_executor == 'same' else args.driver_executor
                if kind == 'echo':
                    rep = run_case(rate, mode, args.duration, params, args.domain, executor,
                                   args.priority, drv)
                    label = f'echo/{executor[:6]}'
                else:
                    try:
                        rep = run_real_case(rate, mode, args.duration, Path(tmp), args.domain,
                                            step, executor, args.priority, drv)
                    except RuntimeError as exc:          # e.g. the trial aborted at once
                        rep = {'trial': {'error': str(exc)[:200]}, 'rx_rate_hz': float('nan')}
                    label = f'{step}/{executor[:6]}'
                rep['load'] = load
                results.append((label, mode, rate, rep))
                print(f'  done: {label} {mode:6s} {rate:6.0f} Hz (load {load:.1f})',
                      file=sys.stderr, flush=True)
    nan = float('nan')
    print(f'\nsim_driver <-> controller over DDS (loopback), {len(JOINTS)} joints, '
          f'{args.duration:g} s window per case, {os.cpu_count()} CPUs, priority '
          f'{args.priority}, driver executor {args.driver_executor}, load average '
          f'{os.getloadavg()[0]:.1f} at the end')
    print('ctrl: echo/<executor> or <step_mode>/<executor> of the real controller; load: the '
          '1-min load average when the case started')
    hdr = (f'{"ctrl":17s}{"loop":7s}{"target":>7s}{"driver":>8s}{"err":>7s}{"jit p50":>8s}'
           f'{"jit p99":>8s}{"overrun":>8s}{"rx rate":>8s}{"lat p50":>8s}{"lat p99":>8s}'
           f'{"load":>6s}')
    print(hdr)
    print(f'{"":24s}{"Hz":>7s}{"Hz":>8s}{"%":>7s}{"ms":>8s}{"ms":>8s}{"":>8s}{"Hz":>8s}'
          f'{"ms":>8s}{"ms":>8s}')
    for kind, mode, rate, rep in results:
        achieved = rep.get('rate_hz', nan)
        print(f'{kind:17s}{mode:7s}{rate:7.0f}{achieved:8.1f}{100 * (achieved - rate) / rate:7.2f}'
              f'{rep.get("jitter_p50_ms", nan):8.3f}{rep.get("jitter_p99_ms", nan):8.3f}'
              f'{rep.get("overruns", 0):8d}{rep["rx_rate_hz"]:8.1f}'
              f'{rep.get("command_latency_p50_ms", nan):8.3f}'
              f'{rep.get("command_latency_p99_ms", nan):8.3f}{rep["load"]:6.1f}')
    if args.repeat > 1:
        print(f'medians over {args.repeat} runs (interleaved):')
        seen = []
        for kind, mode, rate, _ in results:
            if (kind, mode, rate) in seen:
                continue
            seen.append((kind, mode, rate))
            reps = [r for k, m, t, r in results if (k, m, t) == (kind, mode, rate)]
            rates = [r.get('rate_hz', nan) for r in reps]
            med = _median(rates)
            print(f'  {kind:17s}{mode:7s}{rate:6.0f} Hz: rate {med:7.1f} Hz '
                  f'({100 * (med - rate) / rate:+.2f} %, within 1 % in '
                  f'{sum(abs(x - rate) <= 0.01 * rate for x in rates)}/{len(rates)}), overruns '
                  f'{_median([r.get("overruns", 0) for r in reps]):g} (max '
                  f'{max(r.get("overruns", 0) for r in reps)}), latency p50 '
                  f'{_median([r.get("command_latency_p50_ms", nan) for r in reps]):.3f} / p99 '
                  f'{_median([r.get("command_latency_p99_ms", nan) for r in reps]):.3f} ms, load '
                  f'{_median([r["load"] for r in reps]):.1f}')
    print('latency: joint_state stamp -> command at the driver (round trip)')
    for kind, mode, rate, rep in results:
        trial = rep.get('trial', {})
        if not kind.startswith('echo'):
            if 'error' in trial or trial.get('aborted'):
                print(f'  {kind} {mode} {rate:.0f} Hz: trial NOT completed: '
                      f'{trial.get("error") or trial.get("reason")}')
            else:
                print(f'  {kind} {mode} {rate:.0f} Hz: trial {trial.get("k")} completed, E = '
                      f'{trial.get("E", nan):.4f} rad')
        if args.repeat > 1:
            continue
        if rate == 500.0:
            p99 = rep.get('command_latency_p99_ms', nan)
            print(f'goal (500 Hz: latency p99 <= 1 ms), {kind}, {mode} loop: '
                  f'{"met" if p99 <= 1.0 else "NOT met"} ({p99:.3f} ms)')
        if rate == 1000.0:
            err = abs(rep.get('rate_hz', 0.0) - rate) / rate
            ok = err <= 0.01 and rep.get('overruns', 0) == 0
            print(f'goal (1 kHz within 1 %, no overrun), {kind}, {mode} loop: '
                  f'{"met" if ok else "NOT met"} ({100 * err:.2f} %, '
                  f'{rep.get("overruns", 0)} overruns)')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
