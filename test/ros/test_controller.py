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
Wiring of the ILC controller node in-process over real DDS (loopback), against a fake driver.

The trial logic (grid, lead, aborts, applied r) is tested without DDS in test/unit/test_trial.py;
here: services, topics, recording, busy/abort handling and the abort paths end to end.

The fake driver is a first-order servo: q follows the commanded r with a 30 ms lag, published as
stamped joint states at 200 Hz.  It can pause publishing to provoke a gap / stale states.
"""
import json
from pathlib import Path
import threading
import time

import numpy as np
import pytest

import rclpy  # a missing rclpy must fail, not skip
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from soft_ilc_ros.errors import ConfigError
from soft_ilc_ros.nodes.controller_node import ControllerNode
from soft_ilc_ros.recording.bag import list_bags, read_bag
from std_msgs.msg import String
from std_srvs.srv import Trigger

pytestmark = pytest.mark.ros


# ---------------------------------------------------------------------------- fixtures
class FakeDriver(Node):
    """Servo q' = (g r - q)/tau at 200 Hz (g < 1: a stable loop) with stamped joint states."""

    def __init__(self, context, device='qbmove1', tau=0.05, gain=0.3, rate=200.0):
        super().__init__('fake_driver', context=context)
        self.device, self.tau, self.gain, self.dt = device, tau, gain, 1.0 / rate
        self.q, self.r, self.d = 0.0, 0.0, 0.0
        self.paused = threading.Event()
        self.stamp_offset = 0.0               # s added to the stamps: a driver clock ahead (> 0)
        self.commands = []
        self.pub = self.create_publisher(JointState, 'joint_states', 10)
        self.create_subscription(JointState, 'command', self._on_command, 50)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _on_command(self, msg):
        vals = dict(zip(msg.name, msg.position))
        self.commands.append(vals)
        self.r = vals.get(f'{self.device}_shaft_joint', self.r)
        self.d = vals.get(f'{self.device}_stiffness_virtual_joint', self.d)

    def _loop(self):
        nxt = time.monotonic()
        while not self._stop.is_set():
            nxt += self.dt
            self.q += (self.gain * self.r - self.q) * min(self.dt / self.tau, 1.0)
            if not self.paused.is_set():
                msg = JointState()
                t_ns = self.get_clock().now().nanoseconds + int(self.stamp_offset * 1e9)
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
                msg.name = [f'{self.device}_shaft_joint', f'{self.device}_motor_1_joint',
                            f'{self.device}_motor_2_joint']
                msg.position = [self.q, self.r + self.d, self.r - self.d]
                msg.velocity = [0.0, 0.0, 0.0]
                try:
                    self.pub.publish(msg)
                except Exception:
                    return
            time.sleep(max(0.0, nxt - time.monotonic()))

    def stop(self):
        self._stop.set()
        self._thread.join(2.0)


def controller_params(tmp_path, **over):
    values = {'joints': ['qbmove1'], 'trajectory.type': 'paper_exp1', 'homing_time': 0.2,
              'settle_time': 0.1, 'storage_dir': str(tmp_path / 'storage'), 'state_timeout': 0.5,
              'auto_update': True, 'R': 1.0, 'control_rate': 50.0, 'abort_error': 2.0}
    values.update(over)
    return [Parameter(k, value=v) for k, v in values.items()]


@pytest.fixture
def ros_ctx(ros_domain):
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


class Harness:
    def __init__(self, ctx, tmp_path, driver=True, **over):
        self.ctx = ctx
        self.node = ControllerNode(context=ctx,
                                   parameter_overrides=controller_params(tmp_path, **over))
        self.client_node = Node('test_client', context=ctx)
        self.iterations = []
        self.client_node.create_subscription(
            String, '/controller/iteration',
            lambda m: self.iterations.append(json.loads(m.data)), 10)
        self.driver = FakeDriver(ctx) if driver else None
        self.executor = SingleThreadedExecutor(context=ctx)   # as the node's main() runs it
        for n in (self.node, self.client_node) + ((self.driver,) if driver else ()):
            self.executor.add_node(n)
        self._spin = threading.Thread(target=self.executor.spin, daemon=True)
        self._spin.start()
        self.clients = {}

    def call(self, name, timeout=60.0):
        cli = self.clients.get(name)
        if cli is None:
            cli = self.client_node.create_client(Trigger, f'/controller/{name}')
            self.clients[name] = cli
        assert cli.wait_for_service(timeout_sec=10.0), name
        fut = cli.call_async(Trigger.Request())
        deadline = time.monotonic() + timeout
        while not fut.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert fut.done(), f'{name}: no reply'
        res = fut.result()
        return res.success, json.loads(res.message)

    def close(self):
        if self.driver is not None:
            self.driver.stop()
        self.executor.shutdown()
        self._spin.join(5.0)                 # the spin thread is out before the context goes
        self.node.destroy_node()
        self.client_node.destroy_node()
        if self.driver is not None:
            self.driver.destroy_node()


@pytest.fixture
def harness(ros_ctx, tmp_path):
    made = []

    def make(**kw):
        h = Harness(ros_ctx, tmp_path, **kw)
        made.append(h)
        return h
    yield make
    for h in made:
        h.close()


# ---------------------------------------------------------------------------- tests
def test_bad_parameter_is_a_clear_config_error(ros_ctx, tmp_path):
    with pytest.raises(ConfigError, match=r'R.*0'):
        ControllerNode(context=ros_ctx, parameter_overrides=controller_params(tmp_path, R=-1.0))


def test_unreadable_joint_state_bytes_are_dropped_and_the_next_state_counts(ros_ctx, tmp_path):
    """The raw joint_states path: garbage is dropped (one warning), rclpy's bytes are read."""
    from rclpy.serialization import serialize_message
    node = ControllerNode(context=ros_ctx, parameter_overrides=controller_params(tmp_path))
    try:
        for junk in (b'', b'\x00\x01\x00\x00garbage', b'\x00\x07' + bytes(40), bytes(range(90))):
            node._on_joint_states(junk)
        assert node.latest() is None
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 500_000_000
        msg.name = ['qbmove1_shaft_joint', 'qbmove1_motor_1_joint', 'qbmove1_motor_2_joint']
        msg.position, msg.velocity = [0.25, 0.5, 0.1], [1.5, 0.0, 0.0]
        node._on_joint_states(serialize_message(msg))      # rclpy's serializer, not ours
        s = node.latest()
        assert s is not None and s.stamp == pytest.approx(12.5)
        assert s.q.tolist() == [0.25] and s.qd.tolist() == [1.5]
        assert s.motor_r.tolist() == pytest.approx([0.3])
        assert s.motor_d.tolist() == pytest.approx([0.2])
    finally:
        node.destroy_node()


def test_wrong_time_calls_fail_with_a_reason(harness):
    h = harness(driver=False, state_timeout=0.2)
    ok, msg = h.call('update')
    assert not ok and 'no finished trial' in msg['error']
    ok, msg = h.call('abort')
    assert not ok and 'nothing to abort' in msg['error']
    ok, msg = h.call('run_trial')
    assert not ok and 'no joint states' in msg['error'] and 'state_timeout' in msg['error']
    assert h.node.learner.iteration == 1


def test_trial_update_recording_and_busy(harness, tmp_path):
    h = harness()
    box = {}
    t = threading.Thread(target=lambda: box.update(r=h.call('run_trial')))
    t.start()
    time.sleep(0.6)                       # homing 0.2 s + settle 0.1 s, then the 2 s trial
    busy_ok, busy_msg = h.call('reset')
    upd_ok, _ = h.call('update')
    t.join(30)
    ok, reply = box['r']
    assert not busy_ok and 'busy' in busy_msg['error']
    assert not upd_ok
    assert ok, reply
    assert reply['k'] == 1 and reply['update']['next_iteration'] == 2
    assert reply['E'] > 0 and reply['max_abs_e'] >= reply['E']
    # the recording: one complete bag with the expected topics
    bag_dir = h.node.bag_dir
    listing = list_bags(bag_dir)
    assert [p.name for p in listing.complete] == [reply['bag'].split('/')[-1]]
    assert not listing.partial
    bag = read_bag(reply['bag'])
    N = len(h.node.reference.t)
    counts = {topic: len(msgs) for topic, msgs in bag.items()}
    for topic in ('/command', '/controller/reference', '/controller/feedforward',
                  '/controller/feedback'):
        assert counts[topic] == N, counts
    assert counts['/controller/iteration'] == 1
    assert counts['/joint_states'] >= 0.8 * N
    summary = json.loads(bag['/controller/iteration'][0][1].data)
    assert summary['E'] == pytest.approx(reply['E'])
    # commands go to this controller's joints only
    names = set(bag['/command'][0][1].name)
    assert names == {'qbmove1_shaft_joint', 'qbmove1_stiffness_virtual_joint'}
    # the iteration topic got the same summary
    deadline = time.monotonic() + 5
    while not h.iterations and time.monotonic() < deadline:
        time.sleep(0.05)
    assert h.iterations and h.iterations[0]['k'] == 1
    # reset: back to k = 1; the old task directory (learning and recordings) is kept aside
    ok, msg = h.call('reset')
    assert ok and msg['next_iteration'] == 1
    aside = Path(msg['previous_learning_kept'])
    assert aside.parent == bag_dir.parent.parent and aside.name.startswith(bag_dir.parent.name)
    assert len(list_bags(Path(msg['recordings_kept'])).complete) == 1
    assert (aside / 'index.json').exists() and list(aside.glob('iter_*.npz'))
    assert not list_bags(bag_dir).complete


@pytest.mark.parametrize('step_mode', ['thread', 'callback'])
def test_gap_in_joint_states_aborts_and_is_not_learned(harness, step_mode):
    h = harness(state_timeout=0.5, step_mode=step_mode)
    box = {}
    t = threading.Thread(target=lambda: box.update(r=h.call('run_trial')))
    t.start()
    time.sleep(1.0)
    h.driver.paused.set()                 # 1 s without states: stale -> abort
    time.sleep(1.0)
    h.driver.paused.clear()
    t.join(30)
    ok, reply = box['r']
    assert not ok and reply['aborted'] and 'stale' in reply['reason']
    assert h.node.learner.iteration == 1 and not h.node.learner.has_pending_trial
    assert reply['bag'].endswith('_aborted')
    assert read_bag(reply['bag'])['/controller/iteration']
    # held: the last command is the measured position at the abort
    last = h.driver.commands[-1]
    assert 'qbmove1_shaft_joint' in last
    ok, msg = h.call('update')
    assert not ok and 'no finished trial' in msg['error']


@pytest.mark.parametrize('step_mode', ['thread', 'callback'])
def test_abort_service_stops_a_running_trial(harness, step_mode):
    h = harness(step_mode=step_mode)
    box = {}
    t = threading.Thread(target=lambda: box.update(r=h.call('run_trial')))
    t.start()
    time.sleep(0.8)
    ok, msg = h.call('abort')
    t.join(30)
    assert ok
    ok, reply = box['r']
    assert not ok and reply['aborted'] and 'abort' in reply['reason']
    assert h.node.learner.iteration == 1


def test_learn_repeats_trials_until_max_iterations_or_threshold(harness):
    """~/learn is Algorithm 1: trial + update until E < error_threshold or max_iterations."""
    h = harness(max_iterations=2)
    ok, reply = h.call('learn', timeout=120.0)
    assert ok, reply
    assert reply['stopped_by'] == 'max_iterations'
    assert [it['k'] for it in reply['iterations']] == [1, 2] and reply['next_iteration'] == 3
    deadline = time.monotonic() + 5
    while len(h.iterations) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert [it['k'] for it in h.iterations] == [1, 2]          # progress on ~/iteration as it goes


def test_learn_stops_at_the_error_threshold(harness):
    """A threshold above the error stops after the first trial, with that trial learned from."""
    h = harness(max_iterations=5, error_threshold=1.0)
    ok, reply = h.call('learn', timeout=120.0)
    assert ok, reply
    assert reply['stopped_by'] == 'error_threshold' and len(reply['iterations']) == 1
    assert reply['next_iteration'] == 2


# ---------------------------------------------------------------------------- executor: events
class LockstepServo(Node):
    """
    The FakeDriver's servo advanced one period per command received, in simulated time.

    Each command ends a cycle: q advances one period under the command in effect, the new state
    is stamped t + dt (``/clock`` first, then ``joint_states``) and the command takes effect.
    After 0.1 s without a command the last state is republished unchanged (same stamp).  The
    loop is then deterministic: two controllers that compute the same law send the same
    commands, whatever their threads.
    """

    def __init__(self, context, device='qbmove1', tau=0.05, gain=0.3, dt=0.02):
        super().__init__('lockstep_servo', context=context)
        self.device, self.tau, self.gain, self.dt = device, tau, gain, dt
        self.t_ns, self.q, self.r, self.d = 1000 * 10 ** 9, 0.0, 0.0, 0.0
        self.commands = []
        self.lock = threading.Lock()
        self.pub_state = self.create_publisher(JointState, 'joint_states', 10)
        self.pub_clock = self.create_publisher(Clock, '/clock', 10)
        self.create_subscription(JointState, 'command', self._on_command, 100)
        self.last_pub = time.monotonic()
        self.create_timer(0.1, self._keepalive)

    def _on_command(self, msg):
        vals = dict(zip(msg.name, msg.position))
        with self.lock:
            self.commands.append((vals[f'{self.device}_shaft_joint'],
                                  vals[f'{self.device}_stiffness_virtual_joint']))
            self.q += (self.gain * self.r - self.q) * min(self.dt / self.tau, 1.0)
            self.t_ns += int(round(self.dt * 1e9))
            self.r = vals[f'{self.device}_shaft_joint']
            self.d = vals[f'{self.device}_stiffness_virtual_joint']
        self._publish()

    def _keepalive(self):
        if time.monotonic() - self.last_pub > 0.1:
            self._publish()

    def _publish(self):
        with self.lock:
            self.last_pub = time.monotonic()
            clock = Clock()
            clock.clock.sec, clock.clock.nanosec = divmod(self.t_ns, 1_000_000_000)
            msg = JointState()
            msg.header.stamp = clock.clock
            msg.name = [f'{self.device}_shaft_joint', f'{self.device}_motor_1_joint',
                        f'{self.device}_motor_2_joint']
            msg.position = [self.q, self.r + self.d, self.r - self.d]
            msg.velocity = [0.0, 0.0, 0.0]
            self.pub_clock.publish(clock)
            self.pub_state.publish(msg)


def _lockstep_trials(ctx, tmp_path, executor, trials=2):
    """Run ``trials`` trials (auto_update) against a LockstepServo; what the loop produced."""
    node = ControllerNode(context=ctx, parameter_overrides=controller_params(
        tmp_path / executor, executor=executor, step_mode='callback', use_sim_time=True,
        state_timeout=5.0))
    servo = LockstepServo(ctx, dt=node.dt)
    client = Node('lockstep_client', context=ctx)
    refs = []
    client.create_subscription(JointState, '/controller/reference', refs.append,
                               QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    ex = SingleThreadedExecutor(context=ctx)
    for n in (node, servo, client):
        ex.add_node(n)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()
    replies = []
    try:
        subscribers = [info.node_name
                       for info in client.get_subscriptions_info_by_topic('/joint_states')]
        cli = client.create_client(Trigger, '/controller/run_trial')
        assert cli.wait_for_service(timeout_sec=10.0)
        for _ in range(trials):
            fut = cli.call_async(Trigger.Request())
            deadline = time.monotonic() + 120
            while not fut.done() and time.monotonic() < deadline:
                time.sleep(0.01)
            assert fut.done(), 'run_trial: no reply'
            assert fut.result().success, fut.result().message
            replies.append(json.loads(fut.result().message))
        n_samples = node.learner.n_samples
        deadline = time.monotonic() + 5
        while len(refs) < trials * n_samples and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        ex.shutdown()
        spin.join(5.0)
        for n in (node, servo, client):
            n.destroy_node()
    return {'commands': list(servo.commands), 'E': [r['E'] for r in replies],
            'next': replies[-1]['update']['next_iteration'], 'n_samples': n_samples,
            'references': len(refs), 'joint_states_subscribers': subscribers}


def test_events_executor_fast_path_learns_exactly_like_the_default(ros_ctx, tmp_path):
    """executor: events (the fast path) sends the same commands and learns the same E(k)."""
    default = _lockstep_trials(ros_ctx, tmp_path, 'single_threaded')
    events = _lockstep_trials(ros_ctx, tmp_path, 'events')
    # wiring: joint_states served by the internal <name>_loop node only in events mode
    assert default['joint_states_subscribers'] == ['controller']
    assert events['joint_states_subscribers'] == ['controller_loop']
    assert len(events['commands']) == len(default['commands']) > 2 * default['n_samples']
    np.testing.assert_allclose(events['commands'], default['commands'], rtol=0, atol=1e-12)
    np.testing.assert_allclose(events['E'], default['E'], rtol=0, atol=1e-12)
    assert events['E'][1] < events['E'][0]                   # it learned (not a trivial match)
    assert events['next'] == default['next'] == 3
    # the side thread published every grid sample's reference (one per sample and trial)
    assert events['references'] == default['references'] == 2 * default['n_samples']
