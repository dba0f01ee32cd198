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
qbmove_driver lifecycle node against the firmware emulator over a real pty (rclpy, DDS loopback).

The emulator (FirstOrderPlant, in this process) serves a pty behind a symlink; the node opens the
symlink like a USB adapter.  A probe node talks to the driver over DDS only.
"""
import json
import math
import os
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
import pytest
import rclpy  # a missing rclpy must fail, not skip
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from soft_ilc_ros.model.spring import QbmoveSpring
from soft_ilc_ros.nodes import qbmove_driver_node
from soft_ilc_ros.nodes.qbmove_driver_node import QbmoveDriverNode
from soft_ilc_ros.qbmove.codec import encode_frame
from soft_ilc_ros.qbmove.commands import activate_payload, Command
from soft_ilc_ros.qbmove.emulator import Faults, FirstOrderPlant, QbmoveEmulator, serve_pty
from soft_ilc_ros.qbmove.errors import QbmoveError
from soft_ilc_ros.qbmove.units import rad_per_tick, rad_to_ticks
from std_srvs.srv import SetBool, Trigger

pytestmark = pytest.mark.ros
IDS = (1, 2, 3)


def wait_for(pred, timeout=10.0, period=0.02):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = pred()
        if value:
            return value
        time.sleep(period)
    return pred()


class Probe:
    """A plain node on the other side of DDS: subscribes, publishes commands, calls services."""

    def __init__(self, ctx):
        self.node = rclpy.create_node('probe', context=ctx)
        self.lock = threading.Lock()
        self.js = None
        self.js_count = 0
        self.diag = None
        self.node.create_subscription(JointState, 'joint_states', self._on_js, 50)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)
        self.cmd = self.node.create_publisher(JointState, 'command', 10)
        self.change = self.node.create_client(ChangeState, '/qbmove_driver/change_state')
        self.get_state = self.node.create_client(GetState, '/qbmove_driver/get_state')
        self.info = self.node.create_client(Trigger, '/qbmove_driver/get_info')

    def _on_js(self, msg):
        with self.lock:
            self.js = msg
            self.js_count += 1

    def _on_diag(self, msg):
        with self.lock:
            self.diag = msg

    def call(self, client, request, timeout=10.0):
        assert client.wait_for_service(timeout_sec=timeout), \
            f'service {client.srv_name} not available'
        fut = client.call_async(request)
        assert wait_for(fut.done, timeout), f'no reply from {client.srv_name}'
        return fut.result()

    def transition(self, tid):
        return self.call(self.change, ChangeState.Request(transition=Transition(id=tid))).success

    def state(self):
        return self.call(self.get_state, GetState.Request()).current_state.label

    def send(self, names, positions):
        msg = JointState()
        msg.name = list(names)
        msg.position = [float(p) for p in positions]
        self.cmd.publish(msg)

    def joint_state(self):
        with self.lock:
            return self.js

    def diag_status(self, name, fresh_after=None):
        """Diagnostics of item ``name`` as (level, message, values) (latest array)."""
        with self.lock:
            arr = self.diag
        if arr is None:
            return None
        for st in arr.status:
            if st.name == f'/qbmove_driver: {name}':
                return st.level[0], st.message, {kv.key: kv.value for kv in st.values}
        return None


@pytest.fixture
def emulator(tmp_path):
    emu = QbmoveEmulator(ids=IDS, plant=FirstOrderPlant(len(IDS)))
    link = str(tmp_path / 'ttyQB0')
    server = serve_pty(emu, link)
    box = {'emu': emu, 'server': server, 'link': link}
    yield box
    box['server'].stop()


@pytest.fixture
def ros(ros_domain):
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    thread = threading.Thread(target=executor.spin, daemon=True)
    nodes = []

    def add(node):
        nodes.append(node)
        executor.add_node(node)
        return node
    box = {'ctx': ctx, 'add': add}
    thread.start()
    yield box
    executor.shutdown(timeout_sec=2.0)
    for node in nodes:
        node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    thread.join(timeout=5.0)


def make_driver(ros, link, **params):
    values = {'serial_port': link, 'device_ids': list(IDS), 'rate': 100.0, 'timeout': 0.02,
              'command_timeout': 0.0, **params}
    overrides = [Parameter(k, value=v) for k, v in values.items()]
    return ros['add'](QbmoveDriverNode(context=ros['ctx'], parameter_overrides=overrides))


def pty_fds(path):
    """Count this process' descriptors open on the pty behind ``path``."""
    target = os.path.realpath(path)
    n = 0
    for fd in os.listdir('/proc/self/fd'):
        try:
            n += os.readlink(f'/proc/self/fd/{fd}') == target
        except OSError:
            pass
    return n


def active(emu):
    return [emu.device(i).active for i in IDS]


def motors_off(emu, dev_id):
    """Switch device ``dev_id``'s motors off the way the firmware does it: an ACTIVATE 0 frame."""
    emu.handle(encode_frame(dev_id, Command.ACTIVATE, activate_payload(False)))
    assert not emu.device(dev_id).active


def js_by_name(msg):
    return {n: (p, v, e) for n, p, v, e in zip(msg.name, msg.position, msg.velocity, msg.effort)}


def test_lifecycle_services_units_and_command_path(emulator, ros):
    emu, link = emulator['emu'], emulator['link']
    # other units on device 2: ticks * pi / 2**12
    emu.device(2).params.resolutions = (3, 3, 3)
    emu.place(2, 0.30, 0.10, 0.2)
    emu.place(3, -0.2, -0.2, -0.21)
    make_driver(ros, link)
    probe = Probe(ros['ctx'])
    ros['add'](probe.node)
    fds_before = pty_fds(link)

    assert probe.state() == 'unconfigured'
    # by label, as `ros2 lifecycle set /qbmove_driver configure` sends it
    assert probe.call(probe.change,
                      ChangeState.Request(transition=Transition(label='configure'))).success
    assert probe.state() == 'inactive'
    assert pty_fds(link) == fds_before + 1              # the node holds the port open
    info = json.loads(probe.call(probe.info, Trigger.Request()).message)
    assert [d['id'] for d in info['devices']] == list(IDS)
    assert info['devices'][1]['resolution'] == [3, 3, 3]
    assert info['devices'][0]['d_max_rad'] == pytest.approx(3000 * rad_per_tick(1))
    assert active(emu) == [False] * 3

    assert probe.transition(Transition.TRANSITION_ACTIVATE)
    assert active(emu) == [True] * 3
    assert wait_for(lambda: probe.joint_state() is not None and len(probe.joint_state().name) == 9)
    msg = probe.joint_state()
    assert msg.name[:3] == ['qbmove1_shaft_joint', 'qbmove1_motor_1_joint',
                            'qbmove1_motor_2_joint']
    spring = QbmoveSpring()
    got = js_by_name(msg)
    for dev_id in IDS:
        m1, m2, sh = emu.measurement_ticks(dev_id)     # the plant rests: measurements are stable
        res = emu.device(dev_id).params.resolutions
        th1, th2 = m1 * rad_per_tick(res[0]), m2 * rad_per_tick(res[1])
        q = sh * rad_per_tick(res[2])
        name = f'qbmove{dev_id}'
        assert got[f'{name}_shaft_joint'][0] == pytest.approx(q, abs=1e-12)
        assert got[f'{name}_motor_1_joint'][0] == pytest.approx(th1, abs=1e-12)
        assert got[f'{name}_motor_2_joint'][0] == pytest.approx(th2, abs=1e-12)
        tau = float(spring.torque(q - (th1 + th2) / 2, (th1 - th2) / 2))
        assert got[f'{name}_shaft_joint'][2] == pytest.approx(tau, abs=1e-9)
        i1, i2 = emu._currents(emu.device(dev_id))
        assert got[f'{name}_motor_1_joint'][2] == pytest.approx(i1 / 1000.0, abs=2e-3)
        assert got[f'{name}_motor_2_joint'][2] == pytest.approx(i2 / 1000.0, abs=2e-3)
    assert got['qbmove2_shaft_joint'][0] == pytest.approx(0.2, abs=rad_per_tick(3))   # placed

    # command (r, d) -> SET_INPUTS theta1 = r + d, theta2 = r - d in ticks of each device's
    # resolution
    r1, d1, r2, d2 = 0.4, 0.1, -0.3, 0.2
    probe.send(['qbmove1_shaft_joint', 'qbmove1_stiffness_virtual_joint',
                'qbmove2_shaft_joint', 'qbmove2_stiffness_virtual_joint'], [r1, d1, r2, d2])
    want1 = (rad_to_ticks(r1 + d1, 1), rad_to_ticks(r1 - d1, 1))
    want2 = (rad_to_ticks(r2 + d2, 3), rad_to_ticks(r2 - d2, 3))
    assert wait_for(lambda: emu.device(1).inputs == want1 and emu.device(2).inputs == want2), \
        (emu.device(1).inputs, want1, emu.device(2).inputs, want2)
    held3 = emu.device(3).inputs                    # device 3 not commanded: holds where it was
    assert held3 == emu.measurement_ticks(3)[:2] or \
        abs(held3[0] - emu.measurement_ticks(3)[0]) <= 1
    # the plant follows; joint_states follows the plant
    assert wait_for(lambda: abs(js_by_name(probe.joint_state())['qbmove1_motor_1_joint'][0]
                                - (r1 + d1)) < 1e-3)

    # subset: only d of device 1 -> r kept
    probe.send(['qbmove1_stiffness_virtual_joint'], [0.05])
    want = (rad_to_ticks(r1 + 0.05, 1), rad_to_ticks(r1 - 0.05, 1))
    assert wait_for(lambda: emu.device(1).inputs == want)

    # deactivate -> motors off, port still open; activate again -> motors on
    assert probe.transition(Transition.TRANSITION_DEACTIVATE)
    assert active(emu) == [False] * 3 and pty_fds(link) == fds_before + 1
    assert probe.transition(Transition.TRANSITION_ACTIVATE)
    assert active(emu) == [True] * 3
    # shutdown from active: motors off, port closed
    assert probe.transition(Transition.TRANSITION_ACTIVE_SHUTDOWN)
    assert probe.state() == 'finalized'
    assert active(emu) == [False] * 3
    assert pty_fds(link) == fds_before


def test_bad_commands_never_reach_the_motors(emulator, ros):
    emu, link = emulator['emu'], emulator['link']
    node = make_driver(ros, link, autostart=True)
    assert active(emu) == [True] * 3
    probe = Probe(ros['ctx'])
    ros['add'](probe.node)
    probe.send(['qbmove1_shaft_joint', 'qbmove1_stiffness_virtual_joint'], [0.2, 0.1])
    good = (rad_to_ticks(0.3), rad_to_ticks(0.1))
    assert wait_for(lambda: emu.device(1).inputs == good)
    d_max = node.hw.devices[0].d_max
    for names, pos in ((['qbmove1_shaft_joint'], [math.nan]),
                       (['qbmove1_shaft_joint'], [math.inf]),
                       (['qbmove1_stiffness_virtual_joint'], [d_max + 0.01]),
                       (['qbmove1_stiffness_virtual_joint'], [-0.01]),
                       # unknown -> all rejected
                       (['qbmove1_shaft_joint', 'qbmove9_shaft_joint'], [0.5, 0.0]),
                       (['qbmove1_motor_1_joint'], [0.5])):
        probe.send(names, pos)
    time.sleep(0.3)
    assert emu.device(1).inputs == good
    assert node.hw.core.rejected_count == 6
    # r beyond the limits is clamped, not rejected
    probe.send(['qbmove1_shaft_joint', 'qbmove1_stiffness_virtual_joint'], [100.0, 0.0])
    assert wait_for(lambda: emu.device(1).inputs == (15000, 15000))


def test_hold_after_command_timeout(emulator, ros):
    emu, link = emulator['emu'], emulator['link']
    emu.plant.shaft_tau = 20.0                   # the shaft lags the motors far behind
    make_driver(ros, link, autostart=True, command_timeout=0.3)
    probe = Probe(ros['ctx'])
    ros['add'](probe.node)
    probe.send(['qbmove1_shaft_joint', 'qbmove1_stiffness_virtual_joint'], [0.5, 0.0])
    assert wait_for(lambda: emu.device(1).inputs == (rad_to_ticks(0.5),) * 2)
    # after the timeout the references are the motors' CURRENT mean (theta1 + theta2) / 2 (the
    # motors stay where they are), not the shaft position
    time.sleep(0.6)
    m1, m2, shaft = emu.measurement_ticks(1)
    r_hold = emu.device(1).inputs[0]
    assert r_hold == emu.device(1).inputs[1]
    assert abs(r_hold - (m1 + m2) / 2) <= 1, (r_hold, m1, m2)
    assert abs(r_hold - rad_to_ticks(0.5)) <= 1
    assert abs(shaft - r_hold) > 500, (shaft, r_hold)      # holding q would have moved the motors


def test_command_path_on_the_events_executor(emulator, ros):
    """With executor events the fast path serves command; it goes with the cleanup."""
    emu, link = emulator['emu'], emulator['link']
    make_driver(ros, link, autostart=True, executor='events')
    probe = Probe(ros['ctx'])
    ros['add'](probe.node)

    def subscribers():
        return [i.node_name for i in probe.node.get_subscriptions_info_by_topic('/command')]
    assert wait_for(lambda: subscribers() == ['qbmove_driver_loop']), subscribers()
    probe.send(['qbmove1_shaft_joint', 'qbmove1_stiffness_virtual_joint'], [0.3, 0.1])
    want = (rad_to_ticks(0.4), rad_to_ticks(0.2))
    assert wait_for(lambda: emu.device(1).inputs == want), (emu.device(1).inputs, want)
    assert probe.transition(Transition.TRANSITION_DEACTIVATE)
    assert probe.transition(Transition.TRANSITION_CLEANUP)
    assert wait_for(lambda: subscribers() == []), subscribers()


def _diag(probe, name):
    return wait_for(lambda: probe.diag_status(name), 5.0)


def test_faults_drops_and_corruption_keep_the_rate(emulator, ros):
    emu, link = emulator['emu'], emulator['link']
    node = make_driver(ros, link, autostart=True, rate=100.0, timeout=0.005)
    assert active(emu) == [True] * 3
    emu.faults = Faults(drop_prob=0.05, corrupt_prob=0.01)
    probe = Probe(ros['ctx'])
    ros['add'](probe.node)
    time.sleep(3.0)
    loop = wait_for(lambda: (s := probe.diag_status('loop'))
                    and float(s[2]['achieved_rate']) > 0 and s, 3.0)
    rate = float(loop[2]['achieved_rate'])
    lost = sum(int(probe.diag_status(f'qbmove{i}')[2]['lost_replies']) for i in IDS)
    corrupted = sum(int(probe.diag_status(f'qbmove{i}')[2]['corrupted_replies']) for i in IDS)
    stale = sum(int(probe.diag_status(f'qbmove{i}')[2]['stale_cycles']) for i in IDS)
    timeouts = sum(int(probe.diag_status(f'qbmove{i}')[2]['timeouts']) for i in IDS)
    print(f'faults: achieved {rate:.1f} Hz of 100, lost {lost}, corrupted {corrupted}, '
          f'timeouts {timeouts}, stale cycles {stale}')
    assert rate > 40.0                                   # loose: keeps running near its rate
    # every lost reply is one failed single-attempt request; the device keeps its last sample
    assert lost > 0 and corrupted > 0 and timeouts > 0
    assert all(probe.diag_status(f'qbmove{i}')[2]['state'] == 'ok' for i in IDS)
    assert sum(emu.device(i).replies_dropped for i in IDS) > 0
    n0 = probe.js_count
    assert wait_for(lambda: probe.js_count > n0 + 20)
    assert node.hw.fatal is None


def test_device_vanishing_is_reported_others_held_then_recovers(emulator, ros):
    emu, link = emulator['emu'], emulator['link']
    node = make_driver(ros, link, autostart=True, recovery_interval=0.05,
                       recovery_interval_max=0.2)
    probe = Probe(ros['ctx'])
    ros['add'](probe.node)
    probe.send(['qbmove1_shaft_joint', 'qbmove3_shaft_joint'], [0.2, -0.2])
    assert wait_for(lambda: emu.device(1).inputs == (rad_to_ticks(0.2),) * 2)

    emu.vanish(2)
    assert wait_for(lambda: (s := probe.diag_status('qbmove2')) and s[2]['state'] == 'lost', 5.0)
    level, msg, values = probe.diag_status('qbmove2')
    assert level == 2 and 'lost' in msg
    assert probe.diag_status('loop')[0] == 2
    held1, held3 = emu.device(1).inputs, emu.device(3).inputs
    # must not move while held
    probe.send(['qbmove1_shaft_joint', 'qbmove3_shaft_joint'], [0.6, 0.6])
    time.sleep(0.4)
    assert (emu.device(1).inputs, emu.device(3).inputs) == (held1, held3)
    assert wait_for(lambda: set(probe.joint_state().name) >= {'qbmove1_shaft_joint',
                                                              'qbmove3_shaft_joint'}
                    and 'qbmove2_shaft_joint' not in probe.joint_state().name)

    with emu.lock:                          # it comes back after a power cycle: motors off
        emu.restore(2)
        motors_off(emu, 2)
    assert wait_for(lambda: (s := probe.diag_status('qbmove2')) and s[2]['state'] == 'ok', 5.0)
    assert int(probe.diag_status('qbmove2')[2]['recoveries']) == 1
    assert emu.device(2).active
    assert wait_for(lambda: probe.diag_status('loop')[0] == 0, 5.0)
    # new commands apply again
    probe.send(['qbmove1_shaft_joint', 'qbmove2_shaft_joint'], [0.6, 0.1])
    assert wait_for(lambda: emu.device(1).inputs == (rad_to_ticks(0.6),) * 2 and
                    emu.device(2).inputs == (rad_to_ticks(0.1),) * 2)
    assert 'qbmove2_shaft_joint' in probe.joint_state().name
    assert node.hw.fatal is None


def test_port_disappearing_and_coming_back(emulator, ros):
    emu, link = emulator['emu'], emulator['link']
    node = make_driver(ros, link, autostart=True, recovery_interval=0.05,
                       recovery_interval_max=0.2)
    probe = Probe(ros['ctx'])
    ros['add'](probe.node)
    assert wait_for(lambda: probe.joint_state() is not None)

    emulator['server'].stop()                 # adapter unplugged: pty closed, symlink removed
    assert not os.path.lexists(link)
    assert wait_for(lambda: (s := probe.diag_status('loop')) and s[2]['port_ok'] == 'False', 5.0)
    level, msg, _ = probe.diag_status('loop')
    assert level == 2 and 'port lost' in msg
    assert all(probe.diag_status(f'qbmove{i}')[2]['state'] == 'lost' for i in IDS)
    time.sleep(0.5)                                      # reopen attempts fail cleanly meanwhile
    assert node.hw is not None and node.hw.fatal is None

    for i in IDS:                                        # the devices lost power with the adapter
        motors_off(emu, i)
    emulator['server'] = serve_pty(emu, link)   # re-plugged: a new pty behind the same name
    assert wait_for(lambda: (s := probe.diag_status('loop')) and s[0] == 0
                    and s[2]['port_ok'] == 'True', 8.0)
    assert active(emu) == [True] * 3
    assert int(probe.diag_status('loop')[2]['port_reopens']) >= 1
    probe.send(['qbmove3_shaft_joint'], [0.3])
    assert wait_for(lambda: emu.device(3).inputs == (rad_to_ticks(0.3),) * 2)
    n0 = probe.js_count
    assert wait_for(lambda: probe.js_count > n0 + 10)


def test_configure_fails_cleanly_without_device(emulator, ros):
    link = emulator['link']
    node = make_driver(ros, link, device_ids=[1, 7])      # 7 does not exist
    probe = Probe(ros['ctx'])
    ros['add'](probe.node)
    assert not probe.transition(Transition.TRANSITION_CONFIGURE)
    assert probe.state() == 'unconfigured'
    assert node.hw is None and pty_fds(link) == 1    # only the emulator's own slave descriptor


def test_loop_crash_goes_through_on_error_with_motors_off(emulator, ros):
    emu, link = emulator['emu'], emulator['link']
    node = make_driver(ros, link, autostart=True)
    probe = Probe(ros['ctx'])
    ros['add'](probe.node)
    assert active(emu) == [True] * 3

    def boom(now):
        raise RuntimeError('injected bug')
    node.hw._cycle = boom
    assert wait_for(lambda: active(emu) == [False] * 3, 3.0)
    assert wait_for(lambda: probe.state() == 'unconfigured', 5.0)
    assert node.hw is None


def test_invalid_parameters_are_rejected(emulator, ros):
    node = make_driver(ros, emulator['link'])
    res = node.set_parameters([Parameter('baud_rate', value=115200)])
    assert not res[0].successful and 'baud_rate' in res[0].reason and '2000000' in res[0].reason
    res = node.set_parameters([Parameter('device_names', value=['a', 'b'])])
    assert not res[0].successful and 'device_names' in res[0].reason
    res = node.set_parameters([Parameter('transport', value='usb')])
    assert not res[0].successful and 'one of serial|can' in res[0].reason
    assert node.set_parameters([Parameter('rate', value=5000.0)])[0].successful is False
    res = node.set_parameters([Parameter('device_names', value=['left', 'mid', 'right'])])
    assert res[0].successful


def test_diagnostics_names_come_from_the_fully_qualified_node_name(emulator, ros):
    """Two drivers (namespaces /left and /right) publish statuses that never collide."""
    left = ros['add'](QbmoveDriverNode(context=ros['ctx'], namespace='left', parameter_overrides=[
        Parameter('serial_port', value=emulator['link']), Parameter('device_ids', value=[1]),
        Parameter('autostart', value=True), Parameter('command_timeout', value=0.0)]))
    ros['add'](QbmoveDriverNode(context=ros['ctx'], namespace='right'))       # not configured
    names = set()
    lock = threading.Lock()

    def on_diag(msg):
        with lock:
            names.update(st.name for st in msg.status)
    node = ros['add'](rclpy.create_node('diag_probe', context=ros['ctx']))
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    want = {'/left/qbmove_driver: loop', '/left/qbmove_driver: qbmove1',
            '/right/qbmove_driver: loop'}
    assert wait_for(lambda: want <= names, 10.0), names
    assert left.get_fully_qualified_name() == '/left/qbmove_driver'
    assert all(n.startswith(('/left/qbmove_driver: ', '/right/qbmove_driver: ')) for n in names)


def test_diagnostics_report_a_failed_autostart_as_error(emulator, ros):
    """After autostart failed the loop status is ERROR with the reason, never 'OK'."""
    node = make_driver(ros, emulator['link'], device_ids=[1, 7], autostart=True)   # no ID 7
    assert node.hw is None
    probe = Probe(ros['ctx'])
    ros['add'](probe.node)
    level, message, values = _diag(probe, 'loop')
    assert level == 2, message
    assert 'configure failed' in message and 'ID 7' in message, message
    assert 'configure failed' in values['last_error']
    # a later successful configure clears it: the status says what the driver is now
    node.set_parameters([Parameter('device_ids', value=[1])])
    assert probe.transition(Transition.TRANSITION_CONFIGURE)
    assert wait_for(lambda: (s := probe.diag_status('loop')) and s[0] == 0
                    and 'configured, motors off' in s[1], 5.0), probe.diag_status('loop')
    # an activate that fails (motors cannot be switched on) is an ERROR too

    def refuse(publish):
        raise QbmoveError('GET_ACTIVATE: motors stayed off')
    node.hw.activate = refuse
    assert not probe.transition(Transition.TRANSITION_ACTIVATE)
    assert wait_for(lambda: (s := probe.diag_status('loop')) and s[0] == 2
                    and 'activate failed' in s[1], 5.0), probe.diag_status('loop')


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


def test_a_blocking_publish_never_holds_up_the_bus_loop(emulator, ros, monkeypatch):
    """joint_states publish blocking 1 s: the bus loop keeps its rate; drops are reported."""
    emu, link = emulator['emu'], emulator['link']
    node = make_driver(ros, link, autostart=True, rate=100.0)
    probe = Probe(ros['ctx'])
    ros['add'](probe.node)
    assert wait_for(lambda: probe.js_count > 5)
    blocking = _BlockingPublish(qbmove_driver_node.publish_releasing_gil, '/joint_states', 1.0)
    monkeypatch.setattr(qbmove_driver_node, 'publish_releasing_gil', blocking)
    c0, n0 = node.hw.cycles, emu.device(1).commands.get(132, 0)     # GET_MEASUREMENTS
    node.hw.loop_stats()                                            # restart the window
    time.sleep(2.0)
    cycles = node.hw.cycles - c0
    stats = node.hw.loop_stats()
    print(f'2 s with a 1 s publish: {cycles} cycles at 100 Hz, window max period '
          f'{stats["window_max_period"] * 1e3:.1f} ms, publisher {node._outbox.stats()}')
    assert blocking.calls >= 1 and blocking.threads == {'qbmove_publisher'}
    assert cycles > 100                                  # loose: 200 expected, 2 if it blocked
    assert emu.device(1).commands.get(132, 0) - n0 > 100
    assert stats['window_max_period'] < 0.5              # loose: far below the 1 s block
    assert node._outbox.stats()['dropped'] > 50
    loop = wait_for(lambda: (s := probe.diag_status('loop')) and int(
        s[2].get('publish_dropped', 0)) > 50 and s, 5.0)
    assert loop and float(loop[2]['max_publish_time']) >= 1.0, loop


def test_set_motors_service_limp_reading_on_and_holding(emulator, ros):
    """``~/set_motors`` over DDS and a pty: off while joint_states go on, on holding in place."""
    emu, link = emulator['emu'], emulator['link']
    make_driver(ros, link, autostart=True)
    probe = Probe(ros['ctx'])
    ros['add'](probe.node)
    motors = probe.node.create_client(SetBool, '/qbmove_driver/set_motors')
    assert wait_for(lambda: active(emu) == [True] * 3)
    reply = probe.call(motors, SetBool.Request(data=False))
    assert reply.success and 'motors off on 3 device(s)' in reply.message, reply.message
    assert active(emu) == [False] * 3
    emu.place(1, 0.35, 0.25, 0.3)                     # moved by hand while limp
    assert wait_for(lambda: abs(js_by_name(probe.joint_state())['qbmove1_shaft_joint'][0]
                                - 0.3) < 2e-3)
    inputs = emu.device(1).inputs
    probe.send(['qbmove1_shaft_joint'], [-0.4])      # refused while the motors are off
    time.sleep(0.6)                                   # > two activation checks per device
    assert emu.device(1).inputs == inputs and active(emu) == [False] * 3
    assert wait_for(lambda: (_diag(probe, 'loop') or (0, ''))[0] == 1)
    assert 'motors off on request' in _diag(probe, 'loop')[1]
    reply = probe.call(motors, SetBool.Request(data=True))
    assert reply.success and 'holding the present motor positions' in reply.message
    assert active(emu) == [True] * 3
    m1, m2, _ = emu.measurement_ticks(1)
    assert wait_for(lambda: abs(emu.device(1).inputs[0] - m1) <= 4
                    and abs(emu.device(1).inputs[1] - m2) <= 4)
    probe.send(['qbmove1_shaft_joint'], [-0.4])
    assert wait_for(lambda: emu.device(1).inputs == (rad_to_ticks(-0.4),) * 2)
