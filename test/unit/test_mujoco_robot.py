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

"""The MuJoCo backend (soft_ilc_ros.sim.mujoco_robot): agreement with the planar chain, Delta."""
import dataclasses
import inspect

import numpy as np
import pytest

from soft_ilc_ros.errors import ConfigError, SimulationError, SoftIlcError
from soft_ilc_ros.model.delta import forward_kinematics, jacobian
from soft_ilc_ros.sim import robot_preset, SimulatedRobot
from soft_ilc_ros.sim.config import QBMOVE_CURRENT_LIMIT, QBMOVE_ENCODER_RESOLUTION
from soft_ilc_ros.sim.mujoco_robot import DeltaConfig, MujocoObstacle, MujocoRobot

CONTROL_DT = 0.002          # the 500 Hz command period of the drivers


def _trial(robot, n, duration=3.0):
    """Drive a rest-to-rest move with varying stiffness (ZOH at 500 Hz); return q (K, n)."""
    robot.reset(np.zeros(n), d=np.full(n, 0.1))
    out = []
    for k in range(int(round(duration / CONTROL_DT))):
        t = k * CONTROL_DT
        s = min(t / 2.0, 1.0)
        s = s ** 3 * (10.0 - 15.0 * s + 6.0 * s * s)            # quintic 0 -> 1 in 2 s
        r = np.array([0.6 * s + 0.05 * np.sin(3.0 * t), -0.4 * s + 0.05 * np.sin(5.0 * t)])[:n]
        d = np.array([0.1 + 0.2 * s, 0.3 - 0.2 * s])[:n]
        robot.set_command(r, d)
        robot.advance(CONTROL_DT)
        out.append(robot.q)
    return np.array(out)


@pytest.mark.parametrize('preset, n', [('exp1_1dof', 1), ('exp2_2dof', 2)])
def test_backends_agree_on_serial_presets(preset, n):
    # the lab presets as they are: servo lag 10 ms, motor speed limit, Coulomb friction; the
    # 12-bit quantization only affects measurements (the true q are compared)
    cfg = robot_preset(preset)
    assert cfg.servo_time_constant > 0 and cfg.servo_velocity_limit > 0 and max(cfg.coulomb) > 0
    q_chain = _trial(SimulatedRobot(cfg), n)
    q_mujoco = _trial(MujocoRobot(cfg), n)
    assert np.ptp(q_chain, axis=0).min() > 0.3                    # a real motion
    rel_rms = np.sqrt(np.mean((q_mujoco - q_chain) ** 2, axis=0) / np.mean(q_chain ** 2, axis=0))
    assert np.all(rel_rms < 0.01), rel_rms


@pytest.mark.parametrize('preset', ['exp2_3dof', 'exp3_vertical'])
def test_static_torque_matches_planar_chain(preset):
    cfg = robot_preset(preset)
    q = np.linspace(0.3, -0.2, cfg.n_joints)
    assert MujocoRobot(cfg).static_torque(q) == pytest.approx(
        SimulatedRobot(cfg).static_torque(q), rel=1e-9, abs=1e-12)


def test_serial_reset_is_at_rest_under_gravity():
    cfg = dataclasses.replace(robot_preset('exp3_vertical'), coulomb=[0.0])
    rb = MujocoRobot(cfg)
    rb.reset([0.4], d=[0.2])
    rb.advance(0.5)
    assert rb.q == pytest.approx([0.4], abs=1e-6)


@pytest.mark.parametrize('preset, n', [('exp1_1dof', 1), ('exp2_2dof', 2)])
def test_motor_side_bit_identical_across_backends(preset, n):
    # one actuator model (servo lag, speed limit, clamping, seeded noise, quantization) serves
    # both backends: without gravity the motors start at the same equilibrium and follow the
    # same commands to the bit, whatever the links do (the motor current limit, which makes the
    # motors depend on the link, is off here: test_sim covers it on both backends)
    cfg = dataclasses.replace(robot_preset(preset), noise_std=1e-3, seed=3,
                              motor_current_limit=0.0)
    assert cfg.servo_time_constant > 0 and cfg.servo_velocity_limit > 0 and not cfg.gravity
    robots = (SimulatedRobot(cfg), MujocoRobot(cfg))
    for rb in robots:
        rb.reset(np.zeros(n), d=np.full(n, 0.1))
    r_max = 0.0
    for k in range(200):
        r, d = np.full(n, 0.8 * np.sin(0.05 * k)), np.full(n, 0.1 + 0.002 * k)
        meas = []
        for rb in robots:
            rb.set_command(r, d)
            rb.advance(CONTROL_DT)
            meas.append(rb.measure())
        a, b = meas
        assert np.array_equal(a.theta1, b.theta1) and np.array_equal(a.theta2, b.theta2)
        r_max = max(r_max, float(np.abs(robots[0].r).max()))
    assert r_max > 0.3                                          # the motors moved
    assert np.abs(robots[0].q).max() > 0.1 and not np.array_equal(robots[0].q, robots[1].q)


def test_same_public_interface_as_simulated_robot():
    def public(cls):
        return {k for k, _ in inspect.getmembers(cls) if not k.startswith('_')}
    assert public(SimulatedRobot) - public(MujocoRobot) == set()


def test_measurement_quantized_and_complete():
    cfg = robot_preset('exp2_2dof')
    assert cfg.quantization == QBMOVE_ENCODER_RESOLUTION        # 12 bits: 8 ticks of pi/16384
    rb = MujocoRobot(cfg)
    rb.reset([0.1, -0.2], d=[0.1, 0.2])
    rb.set_command([0.3, 0.0], [0.1, 0.2])
    rb.advance(0.1)
    m = rb.measure()
    assert m.time == pytest.approx(0.1)
    count = QBMOVE_ENCODER_RESOLUTION
    for x in (m.q, m.theta1, m.theta2):
        assert np.allclose(x / count, np.round(x / count), atol=1e-9)
    assert np.abs(m.q - rb.q).max() <= count / 2 + 1e-12
    assert m.tau == pytest.approx(rb.elastic_torque())
    assert m.contact_force == 0.0


def test_serial_wall_contact_force():
    cfg = robot_preset('exp1_impact')           # bar at q ~ 0.5 rad
    rb = MujocoRobot(cfg)
    rb.reset([0.0], d=[0.0])
    peak = 0.0
    for k in range(400):
        rb.set_command([min(0.9, 0.9 * k / 200)], [0.0])
        rb.advance(0.005)
        peak = max(peak, rb.contact_force())
    assert 0.45 < rb.q[0] < 0.55                             # stopped by the bar
    assert peak > 1.0
    w = rb.contact_wrench()
    normal = cfg.obstacle.normal_angle
    # the bar pushes along its free-space normal, with the joint torque it cannot resist
    assert w[:2] / np.linalg.norm(w[:2]) == pytest.approx([np.cos(normal), np.sin(normal)],
                                                          abs=1e-3)
    assert rb.measure().contact_force == pytest.approx(rb.contact_force())


# -- the qbdelta
def _delta(**kw):
    return MujocoRobot(DeltaConfig(**kw))


@pytest.mark.parametrize('q', [[1.0, 1.0, 1.0], [0.5, 0.5, 0.5], [0.2, 0.9, 0.4],
                               [0.0, 0.7, 1.2]])
def test_delta_end_effector_matches_forward_kinematics(q):
    rb = _delta(damping=[0.05])
    rb.reset(q, d=[0.4, 0.4, 0.4])
    assert rb.end_effector() == pytest.approx(forward_kinematics(q), abs=1e-12)
    assert rb.loop_error() < 1e-12
    # push the plate 5 mm off the closed loops: MuJoCo's constraints must bring it back to
    # where the kinematics of the (static) joint angles puts it
    adr = rb.model.joint('plate_x').qposadr[0]
    rb.data.qpos[adr:adr + 3] += [0.003, -0.003, 0.003]
    assert rb.loop_error() > 4e-3
    rb.advance(0.5)
    assert rb.q == pytest.approx(q, abs=0.02)                    # held by the springs
    assert np.linalg.norm(rb.end_effector() - forward_kinematics(rb.q)) < 1e-3
    assert rb.loop_error() < 1e-3


def test_delta_static_torque_is_the_virtual_work_of_gravity():
    cfg = DeltaConfig()
    rb = MujocoRobot(cfg)
    q = np.array([0.3, 0.8, 0.5])
    g, mp, mf, lm = cfg.g, cfg.platform_mass, cfg.forearm_mass, cfg.geometry.upper_arm
    # V = g [m_p p_z + sum_i m_f (B_iz + p_z) / 2]; the arm's mass sits on its axis
    J = jacobian(q)
    theta = q - cfg.geometry.joint_offset
    expected = g * ((mp + 1.5 * mf) * J[2] + 0.5 * mf * lm * np.cos(theta))
    assert rb.static_torque(q) == pytest.approx(expected, rel=1e-6)
    assert rb.q == pytest.approx(np.ones(3))                   # the state is left as it was


def test_delta_holds_still_after_reset():
    rb = _delta()
    rb.reset([0.4, 0.6, 0.5], d=[0.2, 0.3, 0.4])
    p0 = rb.end_effector()
    rb.advance(1.0)
    assert rb.q == pytest.approx([0.4, 0.6, 0.5], abs=2e-3)
    assert np.linalg.norm(rb.end_effector() - p0) < 5e-4


def test_delta_moves_as_commanded():
    rb = _delta(servo_time_constant=0.01, servo_velocity_limit=8.0,
                quantization=QBMOVE_ENCODER_RESOLUTION)
    rb.reset([0.5, 0.5, 0.5], d=[0.4, 0.4, 0.4])
    r0 = rb.r
    # lower arm 1, raise arm 2: the plate moves and settles near the new static equilibrium
    rb.set_command(r0 + [0.2, -0.2, 0.0], [0.4, 0.4, 0.4])
    rb.advance(3.0)
    assert rb.q[0] > 0.6 and rb.q[1] < 0.4
    assert np.abs(rb.qd).max() < 0.05
    m = rb.measure()
    count = QBMOVE_ENCODER_RESOLUTION                      # 12 bits on the shaft and the motors
    for x in (m.q, m.theta1, m.theta2):
        assert np.allclose(x / count, np.round(x / count), atol=1e-9)
    assert rb.theta1 == pytest.approx(r0 + [0.6, 0.2, 0.4], abs=1e-9)


@pytest.mark.parametrize('preset', ['qbdelta', 'qbdelta_exp4'])
def test_delta_presets_have_the_lab_imperfections(preset):
    # as every serial lab preset (issue 11): 2 pi / 4096 rad per count on shaft and motors, the
    # servo lag and speed, the firmware's 1.5 A motor current limit (0.9 N m per motor)
    cfg = robot_preset(preset)
    assert cfg.quantization == QBMOVE_ENCODER_RESOLUTION
    assert cfg.servo_time_constant == 0.01 and cfg.servo_velocity_limit == 8.0
    assert cfg.motor_current_limit == QBMOVE_CURRENT_LIMIT
    assert MujocoRobot(cfg).motor_torque_limit() == pytest.approx(0.9)
    # robot.* parameters override them (0 = unlimited), validated like the serial presets'
    from soft_ilc_ros.sim import robot_config_from_dict
    over = robot_config_from_dict({'preset': preset, 'backend': 'mujoco',
                                   'motor_current_limit': 0.0, 'quantization': 0.0})
    assert over.motor_current_limit == 0.0 and over.quantization == 0.0
    with pytest.raises(ConfigError, match='robot.motor_current_limit'):
        robot_config_from_dict({'preset': preset, 'backend': 'mujoco',
                                'motor_current_limit': -1.0})


def test_delta_motor_pushing_an_obstacle_stalls_at_the_current_limit():
    # the tool just over O2's top, all arms commanded 1 rad down: with the 1.5 A limit each motor
    # stays within phi_max of its shaft (0.9 N m on its half of the spring), so the impact on O2
    # is a fraction of what unlimited motors drive into it
    from soft_ilc_ros.model.delta import inverse_kinematics
    from soft_ilc_ros.sim.delta_task import EXP4
    over = EXP4.T2.copy()
    over[1] = EXP4.y_O2
    q = inverse_kinematics(over + [0.0, 0.0, 0.012], robot_preset('qbdelta').geometry)
    peak, worst, phi_max = {}, {}, None
    for limit in (QBMOVE_CURRENT_LIMIT, 0.0):
        rb = MujocoRobot(dataclasses.replace(robot_preset('qbdelta_exp4'),
                                             motor_current_limit=limit))
        rb.reset(q, d=[0.3] * 3)
        rb.set_command(rb.r - 1.0, [0.3] * 3)
        peak[limit] = worst[limit] = 0.0
        for _ in range(100):
            rb.advance(0.01)
            phi = np.r_[rb.theta1, rb.theta2] - np.r_[rb.q, rb.q]
            worst[limit] = max(worst[limit], float(np.max(np.abs(phi))))
            peak[limit] = max(peak[limit], rb.obstacle_forces()['O2'])
        if limit:
            phi_max = float(rb.motor_deflection_limit()[0])          # 0.625 rad
    # the bound is enforced after each servo step; the shaft moves on within the 1 ms step (a few
    # mrad at the impact)
    assert worst[QBMOVE_CURRENT_LIMIT] <= phi_max + 5e-3 and worst[0.0] > 1.5 * phi_max, worst
    assert 0.0 < peak[QBMOVE_CURRENT_LIMIT] < 0.5 * peak[0.0], peak


def test_delta_contact_with_an_obstacle():
    # a block 5 mm under the plate's lower face at q = 0.5 (plate half-height 0.01 m)
    z_plate = forward_kinematics([0.5, 0.5, 0.5])[2] + 0.45
    block = MujocoObstacle('block', 'box', (0.05, 0.05, 0.02), (0.0, 0.0, z_plate - 0.035))
    rb = _delta(obstacles=(block,))
    rb.reset([0.5, 0.5, 0.5], d=[0.2, 0.2, 0.2])
    assert rb.contact_force() == 0.0 and rb.contact_count() == 0
    rb.set_command(rb.r - 0.4, [0.2, 0.2, 0.2])                 # press down
    rb.advance(1.0)
    assert rb.contact_count() >= 1
    w = rb.contact_wrench()
    assert w[2] > 1.0                                           # the block pushes up
    assert abs(w[0]) < 1e-3 * w[2] + 1e-6 and abs(w[1]) < 1e-3 * w[2] + 1e-6
    assert rb.contact_force() == pytest.approx(w[2], rel=1e-6)
    assert rb.measure().contact_force == pytest.approx(rb.contact_force())


@pytest.mark.parametrize('field, value', [('qvel', 1e12), ('qpos', float('nan')),
                                          ('qvel', float('inf'))])
def test_unstable_simulation_raises_and_stays_failed_until_reset(field, value):
    rb = _delta(servo_time_constant=0.01)
    q0 = [0.5, 0.6, 0.4]
    rb.reset(q0, d=[0.4, 0.4, 0.4])
    rb.advance(0.01)
    assert not rb.failure
    # the state a diverging loop reaches (MuJoCo's limit for a "huge" value is 1e10)
    adr = rb.model.joint('plate_z').dofadr[0] if field == 'qvel' else \
        rb.model.joint('plate_z').qposadr[0]
    getattr(rb.data, field)[adr] = value
    t = rb.time
    with pytest.raises(SimulationError, match='MuJoCo simulation unstable') as exc:
        rb.advance(0.005)
    assert isinstance(exc.value, SoftIlcError)
    assert ('QVEL' if field == 'qvel' else 'QPOS') in str(exc.value)
    assert rb.failure == str(exc.value)
    # MuJoCo reset its state (the loops open): no further step is integrated until reset
    with pytest.raises(SimulationError, match='until reset'):
        rb.advance(0.005)
    assert rb.time == pytest.approx(t)
    rb.reset(q0, d=[0.4, 0.4, 0.4])
    assert not rb.failure
    rb.advance(0.5)
    assert rb.q == pytest.approx(q0, abs=2e-3) and rb.loop_error() < 1e-3


def test_overflowing_spring_torque_is_a_simulation_error():
    rb = _delta()
    rb.reset([0.5, 0.5, 0.5], d=[0.4, 0.4, 0.4])
    rb.data.qpos[rb.model.joint('joint0').qposadr[0]] = 1e6     # far beyond any deflection
    with pytest.raises(SimulationError, match='unstable'):
        rb.advance(0.005)


def test_delta_config_validation():
    with pytest.raises(ConfigError, match='delta.damping'):
        DeltaConfig(damping=[-1.0])
    with pytest.raises(ConfigError, match='delta.springs'):
        DeltaConfig(springs=[object()])
    with pytest.raises(ConfigError, match='delta.loop_timeconst'):
        DeltaConfig(loop_timeconst=1e-4)
    with pytest.raises(ConfigError, match='kind'):
        MujocoObstacle('x', 'mesh')
    rb = _delta()
    with pytest.raises(ConfigError, match='d: must be in'):
        rb.set_command([0.5, 0.5, 0.5], [0.0, 0.0, 1.0])
