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
Loop stalls of both drivers while peers holding a RELIABLE joint_states subscription are SIGKILLed.

For each driver -- ``sim_driver`` (3 joints at 500 Hz) and ``qbmove_driver`` (3 devices at
200 Hz over the firmware emulator on a pty) -- started as its own process, ``--kills`` times
(default 20): start a peer process with a RELIABLE joint_states subscription (a plain Jazzy
process: the rmw's transports, shared memory included), let it receive 50 samples, SIGKILL it,
wait ``--settle`` s.  Printed per driver and publication mode: the driver's own worst loop
period (sim_driver: ``period_max_ms`` of its ``~/timing`` reports; qbmove_driver:
``window_max_period`` of its ``/diagnostics`` loop status) over the kills, in ms and in periods,
the 99th percentile of the reported windows' worst periods (``p99``), how many kills saw a
period longer than 2 periods, the longest gap between the stamps of consecutive joint_states a
long-lived monitor subscriber received, the publisher thread's longest single publish
(``publish``) and how many kills saw one of 0.3 s or more (``>0.3s``: Fast DDS's shared-memory
port health check sleeps 333 ms, see :func:`soft_ilc_ros.nodes.ros_common.
configure_dds_transport`), and (``no peer``) the worst period of ``--controls`` windows of the
same length measured before, without any peer: the load of the machine alone.  The bench
raises its own priority (``--nice``, where allowed) and the emulator's (it stands for
hardware), so that a loaded machine delays the monitor less; drivers and peers start at the
normal nice value (the drivers raise their own).

The drivers publish from a publisher thread through
:func:`~soft_ilc_ros.nodes.ros_common.publish_releasing_gil`, so a DataWriter that blocks
(seen as a long ``stamp gap``: samples not published meanwhile) holds up only that thread; the
loop's worst period stays at what the machine's load gives (``no peer``).  Code that publishes
in the loop with rclpy's ``publish()`` (which holds the GIL) shows the block in the loop itself
(then ``stamp gap`` = loop stall).  ``--code-root DIR`` runs the drivers from another checkout
(e.g. ``git archive`` of an older commit; its reports may lack the worst-period fields, then
only the stamp gap is printed).  ``--modes`` chooses the rmw_fastrtps publication mode of the
driver process (``RMW_FASTRTPS_PUBLICATION_MODE``; default: the rmw default, SYNCHRONOUS).

Usage: ``.venv/bin/python bench/bench_peer_kill.py [--drivers sim qbmove] [--kills 20]
[--modes SYNCHRONOUS ASYNCHRONOUS] [--verbose]`` (about 2 min per driver and mode).  Before /
after: ``--code-root`` of an older checkout, or ``SOFT_ILC_DDS_SHM=1`` (shared memory kept).
The goal: no loop period longer than 2 periods over the 20 kills; on a loaded machine compare
with the ``no peer`` figure (the load alone).
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import threading
import time

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from soft_ilc_ros.nodes.ros_common import raise_priority  # noqa: E402
from std_msgs.msg import String  # noqa: E402

PEER = r"""
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node('peer_kill_peer')
n = [0]
def on_state(msg):
    n[0] += 1
    if n[0] == 50:
        print('received', flush=True)
node.create_subscription(JointState, 'joint_states', on_state,
                         QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
rclpy.spin(node)
"""


class Monitor:
    """Long-lived subscriber: the drivers' loop reports and the joint_states stamp gaps."""

    def __init__(self, domain: int):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node('peer_kill_monitor', context=self.ctx)
        self.lock = threading.Lock()
        self.reports = []          # (monotonic time, worst period s)
        self.publish = []          # (monotonic time, publisher thread's longest publish s)
        self.gaps = []             # (monotonic time, stamp gap s)
        self.last_stamp = None
        self.policy = '?'          # the driver's loop scheduling as it reports it
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(JointState, 'joint_states', self.on_state, qos)
        self.node.create_subscription(String, 'sim_driver/timing', self.on_timing, 10)
        from diagnostic_msgs.msg import DiagnosticArray
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self.on_diag, 10)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def on_state(self, msg) -> None:
        t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        with self.lock:
            if self.last_stamp is not None:
                self.gaps.append((time.monotonic(), t - self.last_stamp))
            self.last_stamp = t

    def on_timing(self, msg) -> None:
        rep = json.loads(msg.data)
        with self.lock:
            if 'period_max_ms' in rep:
                self.reports.append((time.monotonic(), rep['period_max_ms'] * 1e-3))
            self.policy = f'{rep.get("realtime_policy", "?")} {rep.get("realtime_priority", "")}'
            if 'publish_max_ms' in rep:
                self.publish.append((time.monotonic(), rep['publish_max_ms'] * 1e-3))

    def on_diag(self, msg) -> None:
        for st in msg.status:
            if st.name.endswith(': loop'):
                values = {kv.key: kv.value for kv in st.values}
                with self.lock:
                    self.policy = (f'{values.get("realtime_policy", "?")} '
                                   f'{values.get("realtime_priority", "")}')
                    if 'window_max_period' in values:
                        self.reports.append((time.monotonic(),
                                             float(values['window_max_period'])))
                    if 'max_publish_time' in values:
                        self.publish.append((time.monotonic(),
                                             float(values['max_publish_time'])))

    def worst(self, t0: float, t1: float) -> tuple[float, float, float]:
        """Worst reported period, worst stamp gap received in [t0, t1] and its arrival time."""
        with self.lock:
            rep = [p for t, p in self.reports if t0 <= t <= t1]
            gap = max(((g, t) for t, g in self.gaps if t0 <= t <= t1),
                      default=(float('nan'), float('nan')))
        return max(rep, default=float('nan')), gap[0], gap[1]

    def publish_overall(self) -> float:
        """Longest single publish the driver reported since its start (start-up included)."""
        with self.lock:
            return max((p for _, p in self.publish), default=float('nan'))

    def windows(self, t0: float, t1: float) -> list:
        """Every reported window's longest period [s] received in [t0, t1]."""
        with self.lock:
            return [p for t, p in self.reports if t0 <= t <= t1]

    def publish_max(self, t0: float, t1: float) -> float:
        """
        Longest single publish of the driver's publisher thread that ended in [t0, t1].

        The drivers report the maximum since their start: a new maximum in the window is the
        window's; none (0) means no publish in it was longer than the earlier ones.
        """
        with self.lock:
            before = max((p for t, p in self.publish if t < t0), default=0.0)
            inside = max((p for t, p in self.publish if t0 <= t <= t1), default=0.0)
        return inside if inside > before else 0.0

    def close(self) -> None:
        self.executor.shutdown()
        self.thread.join(timeout=5.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


#: Nice decrement the bench took for itself (its monitor and the emulator); 0 if not allowed.
RAISED = [0]


def _normal_priority() -> None:
    """Child processes other than the emulator start at the normal nice value."""
    if RAISED[0]:
        os.nice(RAISED[0])


def start(cmd, env, log: Path, raised: bool = False) -> subprocess.Popen:
    out = open(log, 'w')
    # `python -m` puts the working directory first on sys.path: run from the code root
    return subprocess.Popen(cmd, env=env, cwd=env['PYTHONPATH'].split(os.pathsep)[0],
                            stdout=out, stderr=subprocess.STDOUT,
                            preexec_fn=None if raised else _normal_priority)


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def run(driver: str, mode: str, kills: int, settle: float, domain: int, code_root: Path,
        tmp: Path, controls: int = 5, verbose: bool = False, priority: int = 0,
        prefix: tuple = ()) -> dict:
    """One driver in one publication mode and ``realtime_priority``: ``kills`` peers killed."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), RMW_FASTRTPS_PUBLICATION_MODE=mode,
               PYTHONPATH=str(code_root) + os.pathsep + os.environ.get('PYTHONPATH', ''))
    procs = []
    if driver == 'sim':
        rate = 500.0
        cmd = [sys.executable, '-m', 'soft_ilc_ros.nodes.sim_driver_node', '--ros-args',
               '-p', 'joints:=[qbmove1, qbmove2, qbmove3]', '-p', f'rate:={rate}',
               '-p', 'timing_report_period:=0.25', '-p', 'command_timeout:=60.0',
               '-p', f'realtime_priority:={priority}']
    else:
        rate = 200.0
        link, ready = tmp / f'ttyQB_{mode}', tmp / f'emulator_{mode}.ready'
        # the emulator stands for the devices' own CPUs: as real time as the driver
        fifo = ['chrt', '-f', str(priority)] if priority else []
        procs.append(start([*fifo, sys.executable, '-m', 'soft_ilc_ros.qbmove.emulator',
                            '--ids', '1', '2', '3', '--robot', 'exp2_3dof', '--min-step',
                            '0.002', '--link', str(link), '--ready-file', str(ready)],
                           env, tmp / 'emulator.log',
                           raised=True))       # the emulator stands for hardware
        end = time.monotonic() + 30.0
        while not ready.exists() and time.monotonic() < end:
            time.sleep(0.05)
        cmd = [sys.executable, '-m', 'soft_ilc_ros.nodes.qbmove_driver_node', '--ros-args',
               '-p', f'serial_port:={link}', '-p', 'device_ids:=[1, 2, 3]',
               '-p', 'autostart:=true', '-p', f'rate:={rate}', '-p', 'timeout:=0.02',
               '-p', 'command_timeout:=0.0', '-p', f'realtime_priority:={priority}']
    # the peers: a plain Jazzy process (the rmw's LOCALHOST transports, shared memory included)
    peer_env = {k: v for k, v in env.items() if k not in ('FASTRTPS_DEFAULT_PROFILES_FILE',
                                                          'FASTDDS_BUILTIN_TRANSPORTS')}
    monitor = Monitor(domain)
    per_kill, publish, windows = [], [], []
    try:
        log = tmp / f'{driver}_{mode}.log'
        procs.append(start([*prefix, *cmd], env, log))
        end = time.monotonic() + 60.0
        while time.monotonic() < end and not monitor.worst(0.0, time.monotonic())[1] > 0:
            if procs[-1].poll() is not None:
                raise SystemExit(f'{driver} driver exited: {log.read_text()}')
            time.sleep(0.1)
        time.sleep(2.5)                              # past start-up and the first reports
        control = []
        for _ in range(controls):                    # the same windows without any peer
            t0 = time.monotonic()
            time.sleep(2.0 + settle)
            control.append(monitor.worst(t0, time.monotonic())[0])
        for _ in range(kills):
            t0 = time.monotonic()
            peer = subprocess.Popen([sys.executable, '-c', PEER], env=peer_env,
                                    stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                                    preexec_fn=_normal_priority)
            got = False
            for line in peer.stdout:
                if 'received' in line:
                    got = True
                    break
            t_kill = time.monotonic()
            peer.send_signal(signal.SIGKILL)
            peer.wait()
            time.sleep(settle)
            worst, gap, t_gap = monitor.worst(t0, time.monotonic() + 0.1)
            per_kill.append((worst, gap, got))
            pub_max = monitor.publish_max(t0, time.monotonic() + 0.1)
            publish.append(pub_max)
            windows += monitor.windows(t0, time.monotonic() + 0.1)
            if verbose:
                print(f'    {driver} {mode}: peer up {t_kill - t0:.2f} s, worst period '
                      f'{worst * 1e3:.1f} ms, worst stamp gap {gap * 1e3:.1f} ms received '
                      f'{t_gap - t_kill:+.2f} s after the kill, longest publish '
                      f'{pub_max * 1e3:.1f} ms (0: none longer than before)',
                      file=sys.stderr, flush=True)
        publish_overall = monitor.publish_overall()
    finally:
        for p in reversed(procs):
            stop(p)
        monitor.close()
    period = 1.0 / rate
    worst = max((w for w, _, _ in per_kill), default=float('nan'))
    gap = max((g for _, g, _ in per_kill), default=float('nan'))
    p99 = float(np.percentile(windows, 99)) if windows else float('nan')
    return {'driver': driver, 'mode': mode, 'rate': rate, 'kills': len(per_kill),
            'priority': priority, 'policy': monitor.policy.strip(),
            'p99_periods': p99 / period, 'windows': len(windows),
            'publish_ms': max(publish, default=float('nan')) * 1e3,
            'publish_333': sum(1 for x in publish if x >= 0.3),
            'publish_overall_ms': publish_overall * 1e3,
            'received': sum(g for _, _, g in per_kill), 'worst_ms': worst * 1e3,
            'worst_periods': worst / period,
            'over_2': sum(1 for w, _, _ in per_kill if w > 2 * period),
            'gap_ms': gap * 1e3,
            'control_ms': max(control, default=float('nan')) * 1e3,
            'per_kill_ms': sorted(round(w * 1e3, 1) for w, _, _ in per_kill)}


def kernel_threads() -> list[int]:
    """Pids of the unbound kworkers (the tty flip buffers' work) and the ksoftirqd threads."""
    out = []
    for pid in os.listdir('/proc'):
        try:
            comm = Path(f'/proc/{pid}/comm').read_text().strip()
        except (OSError, ValueError):
            continue
        if comm.startswith(('kworker/u', 'ksoftirqd/')):
            out.append(int(pid))
    return out


def raise_kernel_threads(priority: int) -> list[int]:
    """SCHED_FIFO ``priority`` for :func:`kernel_threads` (those at normal scheduling)."""
    done = []
    for pid in kernel_threads():
        try:
            if os.sched_getscheduler(pid) == os.SCHED_OTHER:
                os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(priority))
                done.append(pid)
        except OSError:
            continue
    return done


def restore_kernel_threads(pids) -> None:
    """Back to SCHED_OTHER (threads that ended meanwhile are skipped)."""
    for pid in pids:
        try:
            os.sched_setscheduler(pid, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            continue


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--drivers', nargs='+', default=['sim', 'qbmove'], choices=['sim', 'qbmove'])
    ap.add_argument('--modes', nargs='+', default=['SYNCHRONOUS'],
                    choices=['ASYNCHRONOUS', 'SYNCHRONOUS'])
    ap.add_argument('--kills', type=int, default=20)
    ap.add_argument('--priorities', type=int, nargs='+', default=[0, 50],
                    help='realtime_priority of the drivers (0 = normal scheduling; the emulator '
                         'runs under chrt -f with the same priority)')
    ap.add_argument('--settle', type=float, default=1.5, help='s after each kill')
    ap.add_argument('--controls', type=int, default=5,
                    help='windows without a peer measured first (the load alone)')
    ap.add_argument('--verbose', action='store_true', help='one line per kill')
    ap.add_argument('--driver-prefix', default='',
                    help="command prefix of the driver process, e.g. 'chrt -f 40' (every thread "
                         'of the process at that priority; for comparisons)')
    ap.add_argument('--kernel-threads-fifo', type=int, default=0, metavar='N',
                    help='for the run, SCHED_FIFO N for the unbound kworkers (which carry a '
                         "pty's or a USB serial adapter's data to the reader) and ksoftirqd "
                         '(loopback packets under load), restored afterwards; 0 = leave them')
    ap.add_argument('--code-root', type=Path, default=ROOT)
    ap.add_argument('--domain', type=int,
                    default=int(os.environ.get('ROS_DOMAIN_ID', '0') or 0) or 42)
    ap.add_argument('--nice', type=int, default=10,
                    help='nice decrement of the bench (its monitor) and of the emulator, where '
                         'allowed: the figures are the drivers, not the load on the monitor')
    args = ap.parse_args(argv)
    if args.nice > 0 and raise_priority(args.nice):
        RAISED[0] = args.nice
    results = []
    raised = raise_kernel_threads(args.kernel_threads_fifo) if args.kernel_threads_fifo else []
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for driver in args.drivers:
                for mode in args.modes:
                    for prio in args.priorities:
                        rep = run(driver, mode, args.kills, args.settle, args.domain,
                                  args.code_root.resolve(), Path(tmp), args.controls,
                                  args.verbose, prio, tuple(args.driver_prefix.split()))
                        results.append(rep)
                        print(f'  done: {driver} {mode} priority {prio} (load average '
                              f'{os.getloadavg()[0]:.1f})', file=sys.stderr, flush=True)
    finally:
        restore_kernel_threads(raised)
    kernel = (f'{len(raised)} kernel threads (unbound kworkers, ksoftirqd) at SCHED_FIFO '
              f'{args.kernel_threads_fifo}' if raised else 'kernel threads as they are')
    print(f'\npeers with a RELIABLE joint_states subscription SIGKILLed, {os.cpu_count()} CPUs, '
          f'load average {os.getloadavg()[0]:.1f} at the end; {kernel}')
    print(f'{"driver":8s}{"publication":>14s}{"prio":>5s}{"rate":>6s}{"kills":>6s}{"recv":>5s}'
          f'{"worst":>9s}{"worst":>9s}{"p99":>8s}{"> 2 T":>6s}{"stamp gap":>10s}'
          f'{"publish":>9s}{">0.3s":>6s}{"no peer":>9s}')
    print(f'{"":8s}{"mode":>14s}{"":>5s}{"Hz":>6s}{"":>6s}{"":>5s}{"ms":>9s}{"periods":>9s}'
          f'{"periods":>8s}{"":>6s}{"ms":>10s}{"max ms":>9s}{"":>6s}{"ms":>9s}')
    ok = True
    for r in results:
        print(f'{r["driver"]:8s}{r["mode"]:>14s}{r["priority"]:5d}{r["rate"]:6.0f}'
              f'{r["kills"]:6d}{r["received"]:5d}'
              f'{r["worst_ms"]:9.1f}{r["worst_periods"]:9.2f}{r["p99_periods"]:8.2f}'
              f'{r["over_2"]:6d}{r["gap_ms"]:10.1f}{r["publish_ms"]:9.1f}{r["publish_333"]:6d}'
              f'{r["control_ms"]:9.1f}')
        print(f'{"":8s}loop thread as reported: {r["policy"]}')
        print(f'{"":8s}worst period per kill (ms, sorted): {r["per_kill_ms"]}')
        print(f'{"":8s}longest publish since the driver started: '
              f'{r["publish_overall_ms"]:.1f} ms')
        if r['priority']:
            ok = ok and r['over_2'] == 0 and r['worst_periods'] <= 2.0
    print('goal (no loop period > 2 periods over the kills, with realtime_priority): '
          + ('met' if ok else 'NOT met'))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
