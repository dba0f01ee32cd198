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
The emulated qbmove devices backed by the MuJoCo qbdelta (``qbmove_emulator --robot qbdelta``).

Three devices, one per actuator A1-A3 (issue 13, deliverable 1), driven with protocol commands
by the real driver code (:class:`~soft_ilc_ros.driver.qbmove_hw.QbmoveHardware` over the
in-memory link, and :class:`~soft_ilc_ros.qbmove.bus.QbmoveBus` over a pty of the console script).
"""
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from soft_ilc_ros.driver.qbmove_hw import QbmoveDriverSettings, QbmoveHardware
from soft_ilc_ros.errors import ConfigError
from soft_ilc_ros.qbmove.bus import QbmoveBus
from soft_ilc_ros.qbmove.emulator import fake_link, QbmoveEmulator, SimRobotPlant
from soft_ilc_ros.qbmove.emulator.cli import cli_plant
from soft_ilc_ros.qbmove.emulator.plants import SteppedPlant
from soft_ilc_ros.qbmove.links import open_transport
from soft_ilc_ros.qbmove.units import ticks_to_rad
from soft_ilc_ros.sim import robot_preset
from soft_ilc_ros.sim.backends import make_simulated_robot
from soft_ilc_ros.sim.config import QBMOVE_ENCODER_RESOLUTION
from soft_ilc_ros.sim.delta_task import EXP4
from soft_ilc_ros.sim.mujoco_robot import MujocoRobot

COUNT = QBMOVE_ENCODER_RESOLUTION                   # one count of the 12-bit encoders, rad
JOINT_OFFSET = robot_preset('qbdelta').geometry.joint_offset
NAMES = [f'qbmove{i}_{j}' for i in (1, 2, 3) for j in ('shaft_joint', 'stiffness_virtual_joint')]


def _wait_for(pred, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return bool(pred())


def test_cli_robot_backs_three_devices_with_the_mujoco_delta():
    q_T1 = EXP4.joint_samples()[1][0]
    plant = cli_plant(['--ids', '1', '2', '3', '--robot', 'qbdelta_exp4', '--q0',
                       *map(str, q_T1), '--min-step', '0.002'])
    assert isinstance(plant, SteppedPlant) and isinstance(plant.plant, SimRobotPlant)
    robot = plant.plant.robot
    assert isinstance(robot, MujocoRobot) and robot.is_delta and plant.n == 3
    # the Exp. 4 scene (obstacles O1, O2) and its 12-bit encoders, at rest over T1
    assert set(robot.obstacle_forces()) == {'O1_left', 'O1_right', 'O2'}
    assert robot.config.quantization == COUNT
    assert robot.q == pytest.approx(q_T1, abs=1e-9)
    for i in range(3):
        r = plant.read(i)
        assert r.q == pytest.approx(q_T1[i], abs=0.5 * COUNT + 1e-12)
        assert r.q / COUNT == pytest.approx(round(r.q / COUNT), abs=1e-9)
    # default: at rest with the arms horizontal (q = joint_offset), no stepping wrapper
    plant = cli_plant(['--ids', '4', '5', '6', '--robot', 'qbdelta'])
    assert isinstance(plant, SimRobotPlant) and not plant.robot.config.obstacles
    assert plant.robot.q == pytest.approx([JOINT_OFFSET] * 3, abs=1e-9)
    with pytest.raises(ConfigError, match="preset 'qbdelta' has 3 joint"):
        cli_plant(['--ids', '1', '2', '--robot', 'qbdelta'])


def _positions(sample):
    """Return (3, 3): per device the shaft, motor 1 and motor 2 positions of a driver sample."""
    return np.array(sample.position, dtype=float).reshape(3, 3)


def test_driver_steps_one_motor_of_the_emulated_delta():
    """A step of A1's r through QbmoveHardware moves joint 1; readings are 12-bit; as the sim."""
    plant = cli_plant(['--ids', '1', '2', '3', '--robot', 'qbdelta', '--min-step', '0.002'])
    emu = QbmoveEmulator(ids=(1, 2, 3), plant=plant)
    hw = QbmoveHardware(QbmoveDriverSettings(device_ids=(1, 2, 3), rate=100.0, timeout=0.05,
                                             command_timeout=0.0, firmware_watchdog=2.0),
                        transport_factory=lambda settings: fake_link(emu))
    samples = []
    d = 0.3
    try:
        hw.configure()
        hw.activate(samples.append)
        assert _wait_for(lambda: len(samples) > 5)
        start = _positions(samples[-1])
        # the devices start where the simulated Delta rests: arms horizontal, the motors preloaded
        # against gravity (theta1 = theta2 > q); activation holds at r = the mean of the 12-bit
        # motor readings, up to half a count off the preload, so the shaft may settle one count
        # away from the rest reading
        assert start[:, 0] == pytest.approx([JOINT_OFFSET] * 3, abs=1.5 * COUNT + 1e-9)
        assert np.all(start[:, 1] > start[:, 0] + 0.1) and np.allclose(start[:, 1], start[:, 2])
        r_hold = start[:, 0].copy()
        assert hw.command(NAMES, [x for r in r_hold for x in (r, d)]).ok
        time.sleep(1.5)
        held = _positions(samples[-1])
        r_step = r_hold.copy()
        r_step[0] += 0.2
        assert hw.command(NAMES, [x for r in r_step for x in (r, d)]).ok
        time.sleep(2.0)
        stepped = _positions(samples[-1])
        assert hw.loop_stats()['cycles'] > 100
    finally:
        hw.close()
    # shaft and motor readings on the 12-bit grid (2 pi / 4096 rad per count)
    for P in (start, held, stepped):
        assert np.allclose(P / COUNT, np.round(P / COUNT), atol=1e-6), P / COUNT
    # the motors went where the driver sent them: theta1,2 = r +- d, within half a count
    assert stepped[:, 1] == pytest.approx(r_step + d, abs=0.5 * COUNT + 1e-4)
    assert stepped[:, 2] == pytest.approx(r_step - d, abs=0.5 * COUNT + 1e-4)
    # the step on A1 moved joint 1; the closed chain moves the others much less
    move = stepped[:, 0] - held[:, 0]
    assert move[0] > 0.15 and np.all(np.abs(move[1:]) < 0.25 * move[0]), move
    # the same commands on a stand-alone simulated Delta: the same rest, within 2 counts (the
    # readings' half count and the Coulomb friction's band of rest positions)
    robot = make_simulated_robot(robot_preset('qbdelta'))
    robot.set_command(r_hold, np.full(3, d))
    robot.advance(1.5)
    assert held[:, 0] == pytest.approx(robot.q, abs=2 * COUNT)
    robot.set_command(r_step, np.full(3, d))
    robot.advance(2.0)
    assert stepped[:, 0] == pytest.approx(robot.q, abs=2 * COUNT)


def test_emulator_process_serves_the_delta_on_a_pty(tmp_path):
    """``qbmove_emulator --ids 1 2 3 --robot qbdelta_exp4`` as its own process, read over a pty."""
    link, ready = tmp_path / 'tty', tmp_path / 'ready'
    proc = subprocess.Popen([sys.executable, '-m', 'soft_ilc_ros.qbmove.emulator', '--ids', '1',
                             '2', '3', '--robot', 'qbdelta_exp4', '--min-step', '0.002',
                             '--link', str(link), '--ready-file', str(ready)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert _wait_for(lambda: ready.exists() or proc.poll() is not None, 60.0)
        assert ready.exists(), proc.communicate(timeout=10)
        bus = QbmoveBus(open_transport('serial', port=ready.read_text()), timeout=0.5)
        try:
            for dev in (1, 2, 3):
                m1, m2, shaft = bus.get_measurements(dev)
                q = ticks_to_rad(shaft, 1)
                assert q == pytest.approx(JOINT_OFFSET, abs=0.5 * COUNT + 1e-9)
                assert shaft % 8 == 0 and m1 % 8 == 0          # 12 bits: steps of 8 ticks at res 1
                assert ticks_to_rad(m1, 1) > q + 0.1 and m1 == m2   # preloaded against gravity
        finally:
            bus.close()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    assert proc.returncode == 0, err
    assert 'devices [1, 2, 3] (SimRobotPlant, min step 0.002 s) serving on' in out.splitlines()[0]
