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
Issue #10 acceptance 8: peers SIGKILLed while subscribed to joint_states do not stall a driver.

Each driver (``sim_driver``; ``qbmove_driver`` over the firmware emulator) runs as its own
process with the defaults of ``ros2 run`` (here: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``).
``KILLS`` times a plain Jazzy peer process (the rmw's transports, shared memory included)
subscribes RELIABLE to joint_states, receives samples and is SIGKILLed; a long-lived monitor in
this process subscribes too.  Checked:

* the driver's participant has no Fast DDS shared-memory transport (no ``dds.shm.*`` thread, no
  ``/dev/shm/fastrtps_port*`` mapping): the root cause of the 0.33 s stalls, the SHM port health
  check that sleeps 333 ms in the writing thread (see
  :func:`soft_ilc_ros.nodes.ros_common.configure_dds_transport`), cannot occur; with
  ``SOFT_ILC_DDS_SHM=1`` this check fails;
* every peer is discovered and served (the driver over UDP, the peer with shared memory);
* joint_states keep flowing to the monitor after the kills, with no publish error;
* loose timing bounds (a loaded 2-core machine): the driver's longest single publish and its
  longest loop period over the kills stay below ``max(STALL, 2 x`` the longest loop period of a
  window as long without any peer, measured just before) -- ``STALL`` = 0.3 s is below the
  333 ms health-check sleep; the second term keeps a machine that starves every process alike
  from failing the test.  The figure asked by the acceptance (no period > 2 periods, 20 kills)
  is measured by ``bench/bench_peer_kill.py``, not asserted here.
"""
import json
from pathlib import Path
import select
import signal
import subprocess
import sys
import threading
import time

import pytest
from soft_ilc_ros.processes import node_command, stop_process

pytestmark = pytest.mark.e2e

KILLS = 5
#: Loose bound [s] on one publish and on one loop period: below the 333 ms SHM health check.
STALL = 0.3
RATE = 200.0
#: Seconds of the window without peers measured before the kills (at least one 1 Hz report).
CONTROL = 3.0
#: Seconds a peer may take to start and receive its samples.
PEER_TIMEOUT = 60.0

PEER = r"""
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node('peer_kill_peer')
n = [0]
def on_state(msg):
    n[0] += 1
    if n[0] == 20:
        print('received', flush=True)
node.create_subscription(JointState, 'joint_states', on_state,
                         QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
rclpy.spin(node)
"""


class Monitor:
    """Long-lived subscriber: joint_states count, the drivers' loop and publish reports."""

    def __init__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node('peer_kill_monitor', context=self.ctx)
        self.lock = threading.Lock()
        self.states = 0
        self.reports = []          # (monotonic time, worst period s, longest publish s, errors)
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(JointState, 'joint_states', self.on_state, qos)
        self.node.create_subscription(String, 'sim_driver/timing', self.on_timing, 10)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self.on_diag, 10)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def on_state(self, msg) -> None:
        with self.lock:
            self.states += 1

    def on_timing(self, msg) -> None:
        rep = json.loads(msg.data)
        if 'period_max_ms' in rep:
            with self.lock:
                self.reports.append((time.monotonic(), rep['period_max_ms'] * 1e-3,
                                     rep['publish_max_ms'] * 1e-3, rep['publish_errors']))

    def on_diag(self, msg) -> None:
        for st in msg.status:
            values = {kv.key: kv.value for kv in st.values}
            if st.name.endswith(': loop') and 'window_max_period' in values:
                with self.lock:
                    self.reports.append((time.monotonic(), float(values['window_max_period']),
                                         float(values['max_publish_time']),
                                         int(values['publish_errors'])))

    def count(self) -> int:
        with self.lock:
            return self.states

    def window(self, t0: float, t1: float) -> list:
        with self.lock:
            return [r[1:] for r in self.reports if t0 <= r[0] <= t1]

    def close(self) -> None:
        import rclpy
        self.executor.shutdown()
        self.thread.join(timeout=5.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def wait_for(pred, timeout: float, period: float = 0.05) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(period)
    return bool(pred())


def shared_memory_in_use(pid: int) -> list:
    """Fast DDS shared-memory threads and port mappings of process ``pid``."""
    task = Path(f'/proc/{pid}/task')
    threads = [(t / 'comm').read_text().strip() for t in task.iterdir()]
    ports = [line.split()[-1] for line in Path(f'/proc/{pid}/maps').read_text().splitlines()
             if '/dev/shm/fastrtps_port' in line]
    return [t for t in threads if t.startswith('dds.shm')] + sorted(set(ports))


@pytest.fixture
def procs(ros_domain, tmp_path):
    running = []

    def start(name, cmd, preexec_fn=None):
        log = open(tmp_path / f'{name}.log', 'w')
        p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, preexec_fn=preexec_fn)
        running.append((p, log))
        return p
    yield start
    for p, log in reversed(running):
        stop_process(p)
        log.close()


def start_driver(kind: str, procs, qbmove_emulator) -> subprocess.Popen:
    if kind == 'sim':
        return procs('driver', node_command('sim_driver', 'soft_ilc_ros.nodes.sim_driver_node') + [
            '--ros-args', '-p', 'joints:=[qbmove1, qbmove2, qbmove3]', '-p', f'rate:={RATE}',
            '-p', 'timing_report_period:=0.25', '-p', 'command_timeout:=60.0'])
    _, link = qbmove_emulator((1, 2, 3), 'exp2_3dof')
    return procs('driver', node_command('qbmove_driver', 'soft_ilc_ros.nodes.qbmove_driver_node')
                 + ['--ros-args', '-p', f'serial_port:={link}', '-p', 'device_ids:=[1, 2, 3]',
                    '-p', 'autostart:=true', '-p', f'rate:={RATE}', '-p', 'timeout:=0.02',
                    '-p', 'command_timeout:=0.0'])


@pytest.mark.flaky(reruns=1, reruns_delay=2)   # real-time over DDS on a shared machine: one rerun
@pytest.mark.parametrize('kind', ['sim', 'qbmove'])
def test_peers_sigkilled_while_subscribed_do_not_stall_the_driver(
        kind, procs, qbmove_emulator, tmp_path):
    driver = start_driver(kind, procs, qbmove_emulator)
    log = tmp_path / 'driver.log'
    monitor = Monitor()
    try:
        assert wait_for(lambda: monitor.count() > 50 or driver.poll() is not None, 60.0), \
            log.read_text()
        assert driver.poll() is None, log.read_text()
        assert shared_memory_in_use(driver.pid) == [], \
            'the driver uses Fast DDS shared memory: ' + log.read_text()
        assert wait_for(lambda: monitor.window(0.0, time.monotonic()), 10.0), log.read_text()
        time.sleep(CONTROL)                    # the same load, no peer: what the machine gives
        control = max(r[0] for r in monitor.window(time.monotonic() - CONTROL, time.monotonic()))
        bound = max(STALL, 2.0 * control)
        t0 = time.monotonic()
        for k in range(KILLS):
            peer = subprocess.Popen([sys.executable, '-c', PEER], stdout=subprocess.PIPE,
                                    stderr=subprocess.DEVNULL, text=True)
            ready, _, _ = select.select([peer.stdout], [], [], PEER_TIMEOUT)
            got = peer.stdout.readline() if ready else ''     # 20 samples (or the peer died)
            peer.send_signal(signal.SIGKILL)
            peer.wait()
            peer.stdout.close()
            assert 'received' in got, f'peer {k} did not receive joint_states'
            time.sleep(0.5)
        n = monitor.count()
        time.sleep(1.5)                        # past the kills; at least one report after them
        t1 = time.monotonic()
        assert driver.poll() is None, log.read_text()
        assert monitor.count() > n + RATE * 0.5, 'joint_states stopped after the kills'
        reports = monitor.window(t0, t1)
        assert reports, 'no loop report during the kills'
        worst = max(r[0] for r in reports)
        publish = max(r[1] for r in reports)
        assert all(r[2] == 0 for r in reports), f'publish errors: {reports}'
        assert publish < bound, f'a publish took {publish:.3f} s (no peer: {control:.3f} s)'
        assert worst < bound, f'a loop period took {worst:.3f} s (no peer: {control:.3f} s)'
        assert shared_memory_in_use(driver.pid) == []
    finally:
        monitor.close()
