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
sim_driver over real DDS (loopback): interface contract, command gate, hold/timeout, contact.

Each test runs in its own ROS domain (``ros_domain`` fixture, requested BEFORE rclpy.init) and its
own rclpy Context.  No tight timing asserts: message counts have loose lower bounds only.
"""
import json
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

from geometry_msgs.msg import WrenchStamped
import pytest
import rclpy  # a missing rclpy must fail, not skip
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from soft_ilc_ros.driver.core import state_joint_names
from soft_ilc_ros.nodes import sim_driver_node
from soft_ilc_ros.nodes.ros_common import stamp_to_ns
from soft_ilc_ros.nodes.sim_driver_node import SimDriverNode
from std_msgs.msg import String

pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parents[2]


class Harness:
    """A sim_driver node and a probe node (publishes command, records joint_states)."""

    def __init__(self, joints, preset, params_file=None, **params):
        self.ctx = Context()
        # exactly what `--ros-args --params-file` does for the executable
        if params_file is not None:
            rclpy.init(context=self.ctx, args=['--ros-args', '--params-file', str(params_file)])
            overrides = []
        else:
            rclpy.init(context=self.ctx)
            overrides = [Parameter('joints', value=list(joints)),
                         Parameter('robot.preset', value=preset)]
        overrides += [Parameter(k, value=v) for k, v in params.items()]
        self.driver = SimDriverNode(context=self.ctx, parameter_overrides=overrides)
        self.probe = rclpy.create_node('probe', context=self.ctx)
        self.states = []
        self.wrenches = []
        self._lock = threading.Lock()
        self.probe.create_subscription(JointState, 'joint_states', self._on_state, 100)
        self.probe.create_subscription(WrenchStamped, 'contact_wrench', self._on_wrench, 100)
        self.pub = self.probe.create_publisher(JointState, 'command', 10)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.driver)
        self.ex.add_node(self.probe)
        self.thread = threading.Thread(target=self.ex.spin, daemon=True)
        self.thread.start()
        assert self.wait_for(lambda: len(self.states) > 5
                             and self.pub.get_subscription_count() > 0, 10.0), \
            'no joint_states / no command subscriber'

    def _on_state(self, msg):
        with self._lock:
            self.states.append(msg)

    def _on_wrench(self, msg):
        with self._lock:
            self.wrenches.append(msg)

    def close(self):
        self.ex.shutdown()
        self.driver.destroy_node()
        self.probe.destroy_node()
        rclpy.shutdown(context=self.ctx)
        self.thread.join(timeout=5)

    @staticmethod
    def wait_for(pred, timeout):
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            if pred():
                return True
            time.sleep(0.01)
        return bool(pred())

    def _processed(self):
        return self.driver.core.accepted_count + self.driver.core.rejected_count

    def send(self, names, positions, repeat=1, period=0.02):
        """
        Publish ``repeat`` times; the first one is re-sent until the driver has processed it.

        Discovery on a loaded machine can lag behind the publisher's match.
        """
        before = self._processed()
        t_end = time.monotonic() + 5.0
        while True:
            self._publish(names, positions)
            if self.wait_for(lambda: self._processed() > before, 0.2) or time.monotonic() > t_end:
                break
        for _ in range(repeat - 1):
            time.sleep(period)
            self._publish(names, positions)

    def _publish(self, names, positions):
        msg = JointState()
        msg.header.stamp = self.probe.get_clock().now().to_msg()
        msg.name = list(names)
        msg.position = [float(p) for p in positions]
        self.pub.publish(msg)

    def latest(self):
        with self._lock:
            return self.states[-1]

    def value(self, joint, field='position'):
        msg = self.latest()
        return getattr(msg, field)[list(msg.name).index(joint)]

    def motors(self, dev):
        return self.value(f'{dev}_motor_1_joint'), self.value(f'{dev}_motor_2_joint')

    def settle_motors(self, dev, target1, target2, timeout=3.0, tol=2e-3):
        ok = self.wait_for(lambda: abs(self.motors(dev)[0] - target1) < tol
                           and abs(self.motors(dev)[1] - target2) < tol, timeout)
        if not ok:    # say what was seen instead
            r, d = self.driver.core.held_command
            print(f'settle_motors({dev}): motors {self.motors(dev)}, wanted ({target1}, '
                  f'{target2}); driver holds r={r}, d={d}, '
                  f'rejected={self.driver.core.rejected_count}, states={len(self.states)}')
        return ok


@pytest.fixture
def harness_factory(ros_domain):
    made = []

    def make(joints=('qbmove1',), preset='exp1_1dof', params_file=None, **params):
        h = Harness(joints, preset, params_file, **params)
        made.append(h)
        return h

    yield make
    for h in made:
        h.close()


def cmd(dev, r=None, d=None):
    names, pos = [], []
    if r is not None:
        names.append(f'{dev}_shaft_joint')
        pos.append(r)
    if d is not None:
        names.append(f'{dev}_stiffness_virtual_joint')
        pos.append(d)
    return names, pos


def test_joint_states_names_units_stamps_rate(harness_factory):
    h = harness_factory(joints=('qbmove1', 'qbmove2'), preset='exp2_2dof', rate=200.0)
    n0 = len(h.states)
    time.sleep(1.0)
    with h._lock:
        window = h.states[n0:]
    assert len(window) >= 100, f'only {len(window)} joint_states in ~1 s at 200 Hz'
    names = state_joint_names(['qbmove1', 'qbmove2'])
    stamps = []
    for m in window:
        assert list(m.name) == names
        assert len(m.position) == len(m.velocity) == len(m.effort) == 6
        assert all(math.isfinite(x) for x in list(m.position) + list(m.velocity) + list(m.effort))
        stamps.append(stamp_to_ns(m.header.stamp))
    assert all(b > a for a, b in zip(stamps, stamps[1:])), 'stamps must increase strictly'
    now = h.probe.get_clock().now().nanoseconds
    assert abs(now - stamps[-1]) < 1e9, 'stamps are on the ROS clock (measurement time)'
    mean_period = (stamps[-1] - stamps[0]) / (len(stamps) - 1) * 1e-9
    assert 0.5 / 200.0 < mean_period < 2.0 / 200.0
    # units: motor positions in rad = r +- d; shaft effort = elastic torque, restoring (sign of
    # q - r)
    h.send(*cmd('qbmove1', 0.4, 0.2), repeat=5)
    assert h.settle_motors('qbmove1', 0.6, 0.2)
    assert h.wait_for(lambda: h.value('qbmove1_shaft_joint') > 0.05, 2.0)
    q, tau = h.value('qbmove1_shaft_joint'), h.value('qbmove1_shaft_joint', 'effort')
    if q < 0.35:
        assert tau < 0.0, \
            f'elastic torque tau(q - r) must be negative for q={q} < r=0.4, got {tau}'


@pytest.mark.parametrize('executor', ['single_threaded', 'events'])
def test_command_moves_the_shaft(harness_factory, executor):
    h = harness_factory(executor=executor)
    # events: the command subscription is the fast path's (internal node), not the node's own
    assert (h.driver._fast is not None) == (executor == 'events')
    subs = h.probe.get_subscriptions_info_by_topic('/command')
    assert [i.node_name for i in subs] == (['sim_driver_loop'] if executor == 'events'
                                           else ['sim_driver'])
    assert abs(h.value('qbmove1_shaft_joint')) < 0.01
    h.send(*cmd('qbmove1', 0.5, 0.1), repeat=60)
    assert h.settle_motors('qbmove1', 0.6, 0.4)
    assert h.wait_for(lambda: abs(h.value('qbmove1_shaft_joint') - 0.5) < 0.05, 3.0), \
        h.value('qbmove1_shaft_joint')
    # the published shaft velocity is an estimate: it must settle near 0 at rest
    assert h.wait_for(lambda: abs(h.value('qbmove1_shaft_joint', 'velocity')) < 0.2, 3.0)


def test_bad_commands_never_reach_the_motors(harness_factory):
    h = harness_factory()
    h.send(*cmd('qbmove1', 0.3, 0.1), repeat=5)
    assert h.settle_motors('qbmove1', 0.4, 0.2)
    d_max = h.driver.config.robot.d_max
    bad = {
        'nan r': cmd('qbmove1', math.nan, 0.1),
        'inf d': cmd('qbmove1', 0.2, math.inf),
        'd above d_max': cmd('qbmove1', 0.2, d_max + 0.05),
        'negative d': cmd('qbmove1', 0.2, -0.01),
        'unknown name': (['qbmove7_shaft_joint'], [0.2]),
        'unknown with a valid entry': (['qbmove1_shaft_joint', 'qbmove7_shaft_joint'], [0.2, 0.2]),
        'motor joint': (['qbmove1_motor_1_joint'], [0.2]),
    }
    for label, (names, pos) in bad.items():
        before = h.driver.core.rejected_count
        h.send(names, pos)
        assert h.wait_for(lambda: h.driver.core.rejected_count > before, 3.0), \
            f'{label}: not rejected'
        time.sleep(0.05)
        t1, t2 = h.motors('qbmove1')
        assert abs(t1 - 0.4) < 2e-3 and abs(t2 - 0.2) < 2e-3, \
            f'{label}: motors moved to {t1}, {t2}'
    # bytes that are no JointState (a raw publisher): rejected as a whole, nothing applied
    for junk in (b'\x00\x01\x00\x00' + bytes(3), b'\x00\x01' + bytes(range(60)), b'\xff' * 9):
        before = h.driver.core.rejected_count
        h.pub.publish(junk)
        assert h.wait_for(lambda: h.driver.core.rejected_count > before, 3.0), junk
        t1, t2 = h.motors('qbmove1')
        assert abs(t1 - 0.4) < 2e-3 and abs(t2 - 0.2) < 2e-3, f'{junk!r}: motors moved'
    # a valid command still works afterwards
    h.send(*cmd('qbmove1', 0.1, 0.0), repeat=3)
    assert h.settle_motors('qbmove1', 0.1, 0.1)


def test_r_is_clamped_to_the_position_limits(harness_factory):
    # rate-limited motors: the link can follow
    h = harness_factory(preset='exp1_1dof', command_timeout=5.0)
    lo, hi = h.driver.config.robot.position_limits
    h.send(*cmd('qbmove1', hi + 5.0, 0.0), repeat=5)
    assert h.settle_motors('qbmove1', hi, hi, timeout=4.0, tol=0.01), h.motors('qbmove1')
    assert h.driver.core.held_command[0][0] == hi
    h.send(*cmd('qbmove1', lo - 5.0, 0.0), repeat=5)
    assert h.settle_motors('qbmove1', lo, lo, timeout=4.0, tol=0.01), h.motors('qbmove1')
    assert h.driver.core.held_command[0][0] == lo


def test_subset_command_leaves_the_other_device_alone(harness_factory):
    h = harness_factory(joints=('qbmove1', 'qbmove2'), preset='exp2_2dof')
    h.send(cmd('qbmove1', 0.2, 0.1)[0] + cmd('qbmove2', -0.2, 0.05)[0], [0.2, 0.1, -0.2, 0.05],
           repeat=5)
    assert h.settle_motors('qbmove1', 0.3, 0.1) and h.settle_motors('qbmove2', -0.15, -0.25)
    h.send(*cmd('qbmove2', 0.3), repeat=5)                 # only qbmove2's r
    assert h.settle_motors('qbmove2', 0.35, 0.25)         # its d (0.05) is held
    t1, t2 = h.motors('qbmove1')
    assert abs(t1 - 0.3) < 2e-3 and abs(t2 - 0.1) < 2e-3


def test_command_timeout_holds_the_current_position(harness_factory):
    # exp1_1dof motors move at most 8 rad/s: a single far command is still under way when the
    # 0.1 s timeout fires; the driver must then stop the motors where they are (not go on to r).
    h = harness_factory(command_timeout=0.1)
    h.send(*cmd('qbmove1', 2.0, 0.0))
    assert h.wait_for(lambda: sum(h.motors('qbmove1')) / 2 > 0.05, 2.0), \
        'the command did not start a motion'
    time.sleep(0.8)
    m1 = sum(h.motors('qbmove1')) / 2
    time.sleep(0.3)
    m2 = sum(h.motors('qbmove1')) / 2
    assert 0.05 < m1 < 1.8, f'motors should have stopped short of r=2.0, at {m1}'
    assert abs(m2 - m1) < 1e-3, 'motors keep moving after the timeout'
    assert h.driver.core.held_command[0][0] == pytest.approx(m1, abs=0.05)


def test_contact_wrench_in_the_impact_config(harness_factory, config_dir):
    h = harness_factory(params_file=config_dir / 'paper_exp1_impact.yaml')
    assert h.driver.devices == ['qbmove1'] and h.driver.config.robot.obstacle is not None
    assert h.wait_for(lambda: len(h.wrenches) > 5, 3.0), 'no contact_wrench in the impact config'
    assert h.wrenches[-1].wrench.force.x == 0.0                          # free at q = 0
    h.send(*cmd('qbmove1', 1.0, 0.0), repeat=75)                # push beyond the bar (0.5 rad)
    assert h.wait_for(lambda: h.wrenches[-1].wrench.force.x > 0.1, 3.0), \
        h.wrenches[-1].wrench.force.x
    assert h.value('qbmove1_shaft_joint') < 0.7                           # the bar stops the link


def test_no_contact_wrench_without_obstacle(harness_factory):
    h = harness_factory(preset='exp1_1dof')
    assert h.probe.count_publishers('joint_states') == 1
    assert h.probe.count_publishers('contact_wrench') == 0
    time.sleep(0.2)
    assert h.wrenches == []


def test_executable_starts_from_a_params_file_and_stops_on_sigterm(ros_domain, tmp_path):
    params = tmp_path / 'p.yaml'
    params.write_text('sim_driver:\n  ros__parameters:\n    joints: [qbmove1]\n'
                      '    robot.preset: exp1_1dof\n    rate: 100.0\n')
    proc = subprocess.Popen([sys.executable, '-m', 'soft_ilc_ros.nodes.sim_driver_node',
                             '--ros-args', '--params-file', str(params)], cwd=str(ROOT),
                            env=dict(os.environ, PYTHONPATH=str(ROOT)),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('probe_exe', context=ctx)
    got = []
    node.create_subscription(JointState, 'joint_states', got.append, 10)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        t_end = time.monotonic() + 20
        while len(got) < 10 and time.monotonic() < t_end and proc.poll() is None:
            ex.spin_once(timeout_sec=0.1)
        assert len(got) >= 10, proc.stdout.read() if proc.poll() is not None else 'no joint_states'
        assert list(got[-1].name) == state_joint_names(['qbmove1'])
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, out
    assert 'Traceback' not in out, out


def test_live_parameters_are_validated(harness_factory):
    h = harness_factory()
    res = h.driver.set_parameters([Parameter('command_timeout', value=-1.0)])
    assert not res[0].successful
    res = h.driver.set_parameters([Parameter('velocity_source', value='sideways')])
    assert not res[0].successful and 'velocity_source' in res[0].reason
    res = h.driver.set_parameters([Parameter('rate', value=100.0)])          # read-only
    assert not res[0].successful
    res = h.driver.set_parameters([Parameter('command_timeout', value=2.0),
                                   Parameter('velocity_source', value='true')])
    assert all(r.successful for r in res)
    assert h.driver.core.command_timeout == 2.0
    # velocity_source 'true': the published shaft velocity is the model's, exactly 0 at rest
    assert h.wait_for(lambda: h.value('qbmove1_shaft_joint', 'velocity') == 0.0, 2.0)
    desc = h.driver.describe_parameter('rate')
    assert desc.read_only and desc.floating_point_range and 'Hz' in desc.description


class _BlockingPublish:
    """Stands for a publish() that blocks in the middleware (e.g. a writer waiting)."""

    def __init__(self, real, topic: str, block: float):
        self.real, self.topic, self.block = real, topic, block
        self.threads = set()
        self.calls = 0

    def __call__(self, publisher, msg):
        if publisher.topic_name.endswith(self.topic):
            self.threads.add(threading.current_thread().name)
            self.calls += 1
            time.sleep(self.block)
        return self.real(publisher, msg)


def test_a_blocking_publish_never_holds_up_the_loop(harness_factory, monkeypatch):
    """joint_states publish blocking 1 s: the loop keeps its rate; drops go to ~/timing."""
    h = harness_factory(rate=200.0, timing_report_period=0.5)
    reports = []
    h.probe.create_subscription(String, 'sim_driver/timing',
                                lambda m: reports.append(json.loads(m.data)), 10)
    blocking = _BlockingPublish(sim_driver_node.publish_releasing_gil, '/joint_states', 1.0)
    monkeypatch.setattr(sim_driver_node, 'publish_releasing_gil', blocking)
    n0, c0 = len(reports), h.driver.cycles
    time.sleep(2.0)
    cycles = h.driver.cycles - c0
    assert h.wait_for(lambda: len(reports) > n0 + 3, 5.0), reports
    during = reports[n0:]
    worst = max(r['period_max_ms'] for r in during)
    print(f'2 s with a 1 s publish: {cycles} cycles at 200 Hz, worst period {worst:.1f} ms, '
          f'publisher {h.driver._outbox.stats()}')
    assert blocking.calls >= 1 and blocking.threads == {'sim_driver_publisher'}
    assert cycles > 200                                  # loose: 400 expected, 2 if it blocked
    assert worst < 500.0                                 # loose: far below the 1 s block
    assert during[-1]['publish_dropped'] > 100, during        # counted since the start
    assert max(r['publish_max_ms'] for r in during) >= 1000.0, during


def test_publish_releasing_gil_delivers_the_message_unchanged(ros_domain):
    """The GIL-free publish path (serialized, through rcl) delivers what publish() would."""
    from soft_ilc_ros.nodes.ros_common import build_joint_state, publish_releasing_gil
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('gil_free_probe', context=ctx)
    got = []
    node.create_subscription(JointState, 'gil_free', got.append, 10)
    pub = node.create_publisher(JointState, 'gil_free', 10)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        msg = build_joint_state(123_456_789_012, ['a', 'b'], [0.5, -1.25], [1.0, 2.0], [3.0, 4.0])
        t_end = time.monotonic() + 10.0
        while not got and time.monotonic() < t_end:
            assert publish_releasing_gil(pub, msg)
            ex.spin_once(timeout_sec=0.1)
        assert got, 'nothing received'
        m = got[0]
        assert stamp_to_ns(m.header.stamp) == 123_456_789_012 and list(m.name) == ['a', 'b']
        assert list(m.position) == [0.5, -1.25] and list(m.velocity) == [1.0, 2.0]
        assert list(m.effort) == [3.0, 4.0]
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
