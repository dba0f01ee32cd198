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
End to end: qbmove_driver on three emulated qbmoves backed by the MuJoCo qbdelta.

``qbmove_emulator --ids 1 2 3 --robot qbdelta_exp4`` (its own process, one device per actuator
A1-A3, the Exp. 4 scene at rest over T1) on a pty, the ``qbmove_driver`` executable on it, and a
probe node in this process that reads ``joint_states`` and publishes on ``command``: the devices
report the Delta's 12-bit joint and motor positions, and a step of A1's r moves joint 1 (the
closed chain moving the others much less) to where the same commands take the simulated Delta.
"""
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from soft_ilc_ros.sim import robot_preset
from soft_ilc_ros.sim.backends import make_simulated_robot
from soft_ilc_ros.sim.config import QBMOVE_ENCODER_RESOLUTION
from soft_ilc_ros.sim.delta_task import EXP4

pytestmark = pytest.mark.e2e

DRIVER = 'soft_ilc_ros.nodes.qbmove_driver_node'
COUNT = QBMOVE_ENCODER_RESOLUTION


def _wait_for(pred, timeout, period=0.05):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(period)
    return bool(pred())


@pytest.fixture
def stack(ros_domain, tmp_path):
    """Start the emulator (Delta at T1) and the driver; yield (q at T1, tmp_path)."""
    from soft_ilc_ros.processes import node_command, raise_priority_preexec, stop_process
    running = []

    def start(name, cmd, **kw):
        log = open(tmp_path / f'{name}.log', 'w')
        running.append((subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, **kw), log))

    q_T1 = [float(x) for x in EXP4.joint_samples()[1][0]]
    link, ready = tmp_path / 'ttyQB0', tmp_path / 'emulator.ready'
    start('emulator', [sys.executable, '-m', 'soft_ilc_ros.qbmove.emulator', '--ids', '1', '2',
                       '3', '--robot', 'qbdelta_exp4', '--q0', *map(repr, q_T1), '--min-step',
                       '0.002', '--link', str(link), '--ready-file', str(ready)],
          preexec_fn=raise_priority_preexec())
    try:
        assert _wait_for(ready.exists, 60.0), (tmp_path / 'emulator.log').read_text()
        start('driver', node_command('qbmove_driver', DRIVER) + [
            '--ros-args', '-p', f'serial_port:={link}', '-p', 'device_ids:=[1, 2, 3]', '-p',
            'autostart:=true', '-p', 'rate:=200.0', '-p', 'timeout:=0.05', '-p',
            'command_timeout:=0.0'], preexec_fn=raise_priority_preexec())
        yield q_T1, tmp_path
    finally:
        for p, log in reversed(running):
            stop_process(p)
            log.close()


def test_driver_moves_the_emulated_delta(stack):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    q_T1, tmp_path = stack
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('delta_probe', context=ctx)
    latest = {}
    lock = threading.Lock()

    def on_js(msg):
        with lock:
            latest.update(zip(msg.name, msg.position))
            latest['_count'] = latest.get('_count', 0) + 1

    node.create_subscription(JointState, 'joint_states', on_js, 50)
    pub = node.create_publisher(JointState, 'command', 10)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    spin = threading.Thread(target=executor.spin, daemon=True)
    spin.start()

    def positions(kind):
        with lock:
            return [latest[f'qbmove{i}_{kind}_joint'] for i in (1, 2, 3)]

    def send(r, d, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            msg = JointState()
            msg.name = [f'qbmove{i}_{j}' for i in (1, 2, 3)
                        for j in ('shaft_joint', 'stiffness_virtual_joint')]
            msg.position = [float(x) for ri in r for x in (ri, d)]
            pub.publish(msg)
            time.sleep(0.02)
    try:
        logs = (lambda: (tmp_path / 'driver.log').read_text()
                + (tmp_path / 'emulator.log').read_text())
        assert _wait_for(lambda: latest.get('_count', 0) > 20, 60.0), logs()
        q = positions('shaft')
        # the devices report the Delta at rest over T1 (within a count: the plant settles by a
        # fraction of a millimetre after its placement), on the 12-bit grid
        assert q == pytest.approx(q_T1, abs=COUNT), (q, q_T1)
        for x in q + positions('motor_1') + positions('motor_2'):
            assert abs(x / COUNT - round(x / COUNT)) < 1e-3, x / COUNT
        # hold where the motors are (r = (theta1 + theta2) / 2, d = 0: the preload against
        # gravity kept), then step A1 up by 0.15 rad: the plate rises, away from the obstacles
        d = 0.0
        r = [(a + b) / 2.0 for a, b in zip(positions('motor_1'), positions('motor_2'))]
        send(r, d, 1.5)
        held = positions('shaft')
        assert held == pytest.approx(q, abs=3 * COUNT), (held, q)      # it stays over T1
        r[0] += 0.15
        send(r, d, 2.0)
        stepped = positions('shaft')
        moved = [b - a for a, b in zip(held, stepped)]
        assert moved[0] > 0.1 and all(abs(m) < 0.3 * moved[0] for m in moved[1:]), (moved, logs())
        m1, m2 = positions('motor_1'), positions('motor_2')
        assert m1 == pytest.approx([x + d for x in r], abs=COUNT) and \
            m2 == pytest.approx([x - d for x in r], abs=COUNT), (m1, m2, r)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        spin.join(timeout=5.0)
    # the same commands on the simulated Delta in this process: the same rest, within 3 counts
    # (half a count of the readings, the Coulomb friction's band, the ticks of the references)
    robot = make_simulated_robot(robot_preset('qbdelta_exp4'))
    robot.reset(np.array(q_T1))
    r_hold = np.array(r) - [0.15, 0.0, 0.0]
    robot.set_command(r_hold, np.zeros(3))
    robot.advance(1.5)
    robot.set_command(np.array(r), np.zeros(3))
    robot.advance(2.0)
    assert stepped == pytest.approx(robot.q, abs=3 * COUNT), (stepped, robot.q)
    print('emulated Delta over qbmove_driver: step of A1 by 0.15 rad moved the joints by',
          [round(m, 4) for m in moved], 'rad; simulated in-process',
          [round(float(x), 4) for x in robot.q - held])
