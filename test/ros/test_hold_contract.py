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
Hold contract of every driver: a joint loaded by gravity does not move when the driver holds.

Holding means commanding the motor-side equilibrium r = (theta1 + theta2) / 2 as measured
(:func:`soft_ilc_ros.driver.core.hold_position`), at activation (before the first command) and
on a command timeout.  The same test runs against ``sim_driver`` and against ``qbmove_driver``
over the firmware emulator on a pty, both on the vertical Exp 3 robot started at q = 0, where
gravity deflects the spring by about 0.29 rad: commanding the shaft position q instead would move
the motors' mean by that much.  The truth is read from the simulated robot itself (no sensor
quantization): the motors' mean and the shaft must move less than :data:`TOL` rad.
"""
import threading
import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from soft_ilc_ros.nodes.qbmove_driver_node import QbmoveDriverNode
from soft_ilc_ros.nodes.sim_driver_node import SimDriverNode
from soft_ilc_ros.qbmove.emulator import SimRobotPlant
from soft_ilc_ros.sim.presets import robot_preset
from soft_ilc_ros.sim.robot import SimulatedRobot

pytestmark = pytest.mark.ros

PRESET = 'exp3_vertical'
Q0 = 0.0
#: Largest admissible motion (rad) of the motors' mean and of the shaft while holding.
TOL = 2e-3
COMMAND_TIMEOUT = 0.3
DEVICE = 'qbmove1'
SHAFT, STIFFNESS = f'{DEVICE}_shaft_joint', f'{DEVICE}_stiffness_virtual_joint'
MOTOR_1, MOTOR_2 = f'{DEVICE}_motor_1_joint', f'{DEVICE}_motor_2_joint'


def wait_for(pred, timeout, period=0.02):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(period)
    return bool(pred())


def truth(robot, lock=None):
    """(motors' mean, shaft) of the simulated robot's joint 0 [rad], noise free."""
    if lock is not None:
        with lock:
            return truth(robot)
    return (float((robot.theta1[0] + robot.theta2[0]) / 2.0), float(robot.q[0]))


class Rig:
    """One driver (kind ``sim_driver`` or ``qbmove_driver``) plus a probe node in one context."""

    def __init__(self, kind, pty_emulator):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.lock = None
        if kind == 'sim_driver':
            # the state before the driver exists: the same preset at rest at Q0
            ref = SimulatedRobot(robot_preset(PRESET))
            ref.reset(np.array([Q0]))
            self.before_activation = truth(ref)
            self.driver = SimDriverNode(context=self.ctx, parameter_overrides=[
                Parameter('joints', value=[DEVICE]), Parameter('robot.preset', value=PRESET),
                Parameter('initial_position', value=[Q0]),
                Parameter('command_timeout', value=COMMAND_TIMEOUT)])
            self.robot = self.driver.robot
        else:
            robot = SimulatedRobot(robot_preset(PRESET))
            emu, link = pty_emulator((1,), SimRobotPlant(robot, q0=[Q0]))
            self.robot, self.lock = robot, emu.lock
            self.before_activation = truth(robot, self.lock)
            self.driver = QbmoveDriverNode(context=self.ctx, parameter_overrides=[
                Parameter('serial_port', value=link),
                Parameter('device_ids', value=[1]), Parameter('rate', value=100.0),
                Parameter('timeout', value=0.02), Parameter('autostart', value=True),
                Parameter('command_timeout', value=COMMAND_TIMEOUT)])
            assert emu.device(1).active
        self.probe = rclpy.create_node('hold_probe', context=self.ctx)
        self.states = []
        self._lock = threading.Lock()
        self.probe.create_subscription(JointState, 'joint_states', self._on_state, 50)
        self.pub = self.probe.create_publisher(JointState, 'command', 10)
        self.executor.add_node(self.driver)
        self.executor.add_node(self.probe)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _on_state(self, msg):
        with self._lock:
            self.states.append(msg)

    def truth(self):
        return truth(self.robot, self.lock)

    def measured_motors(self, n=10):
        """Mean (theta1, theta2) of the last ``n`` joint_states messages."""
        with self._lock:
            msgs = self.states[-n:]
        pos = [dict(zip(m.name, m.position)) for m in msgs]
        return (float(np.mean([p[MOTOR_1] for p in pos])),
                float(np.mean([p[MOTOR_2] for p in pos])))

    def command(self, r, d):
        msg = JointState()
        msg.name = [SHAFT, STIFFNESS]
        msg.position = [float(r), float(d)]
        self.pub.publish(msg)

    def close(self):
        self.executor.shutdown(timeout_sec=2.0)
        self.driver.destroy_node()
        self.probe.destroy_node()
        rclpy.try_shutdown(context=self.ctx)
        self.thread.join(timeout=5.0)        # the pty server stops after (pty_emulator)


@pytest.fixture(params=['sim_driver', 'qbmove_driver'])
def rig(request, ros_domain, pty_emulator):
    r = Rig(request.param, pty_emulator)
    yield r
    r.close()


def _moved(before, after):
    return max(abs(a - b) for a, b in zip(before, after))


def test_hold_keeps_a_gravity_loaded_joint_in_place(rig):
    mean0, q0 = rig.before_activation
    assert abs(q0 - mean0) > 0.2, 'the joint must be deflected by its load for this test'
    assert wait_for(lambda: len(rig.states) > 20, 15.0), 'no joint_states'
    time.sleep(0.5)
    moved_activation = _moved(rig.before_activation, rig.truth())

    # a controller commanding the motors where they are, then going silent past the timeout
    th1, th2 = rig.measured_motors()
    r, d = (th1 + th2) / 2.0, max(0.0, (th1 - th2) / 2.0)
    assert wait_for(lambda: rig.pub.get_subscription_count() > 0, 10.0)
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        rig.command(r, d)
        time.sleep(0.02)
    before_silence = rig.truth()
    time.sleep(COMMAND_TIMEOUT + 0.7)
    moved_timeout = _moved(before_silence, rig.truth())
    print(f"{type(rig.driver).__name__}: motion of the motors' mean / shaft at activation "
          f'{1e3 * moved_activation:.3f} mrad, on the command timeout {1e3 * moved_timeout:.3f} '
          'mrad')
    assert moved_activation < TOL, (rig.before_activation, rig.truth())
    assert moved_timeout < TOL, (before_silence, rig.truth())
