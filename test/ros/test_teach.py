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
``soft-ilc teach`` over ROS: hold the joints soft, record a hand-moved ``sim_driver``.

The recorder holds the joints soft through ``command`` and records ``joint_states`` of a running
``sim_driver`` while a scripted hand moves the simulated robot.

The hand is the impedance of :mod:`soft_ilc_ros.experiment.teach` acting on the driver's robot
through its parallel-spring term (the driver knows nothing of it, as of a person).
"""
import threading
import time

import numpy as np
import pytest
import rclpy  # a missing rclpy must fail, not skip
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from soft_ilc_ros import cli_ros
from soft_ilc_ros.experiment.teach import waypoint_path
from soft_ilc_ros.ilc.demonstration import fit_demonstration
from soft_ilc_ros.nodes.sim_driver_node import SimDriverNode

pytestmark = pytest.mark.ros
DEVICE = 'qbmove1'
Q0 = 0.1
K_HAND = 20.0


@pytest.mark.parametrize('mode', ['hold', 'off'])
def test_teach_records_a_hand_moved_driver(ros_domain, mode):
    """
    Record a hand-moved driver in ``hold`` and ``off`` mode.

    ``hold``: the joint soft through ``command``; ``off``: softened, then motors switched off
    through the driver's ``~/set_motors`` for the recording and on again at the end.
    """
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    driver = SimDriverNode(context=ctx, parameter_overrides=[
        Parameter('joints', value=[DEVICE]), Parameter('robot.preset', value='exp1_1dof'),
        Parameter('initial_position', value=[Q0]), Parameter('command_timeout', value=0.5)])
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(driver)
    spin = threading.Thread(target=executor.spin, daemon=True)
    spin.start()
    robot = driver.robot
    cfg = robot.config
    r_start = float(robot.r[0])
    path = waypoint_path([[Q0], [0.6]], segment_time=1.5, hold=0.3)
    started = threading.Event()
    limp_seen = []
    stop_hand = threading.Event()
    t_hand = []

    def hand():
        started.wait(10.0)
        t0 = time.monotonic()
        cfg.parallel_rest = (Q0,)
        cfg.parallel_stiffness = (K_HAND,)
        while not stop_hand.is_set():
            t = time.monotonic() - t0
            t_hand.append(t)
            cfg.parallel_rest = (float(path(t)[0][0]),)
            time.sleep(0.002)

    hand_thread = threading.Thread(target=hand, daemon=True)
    hand_thread.start()
    try:
        t, q, devices = cli_ros.record_demonstration(
            duration=path.duration + 0.8, mode=mode, d_min=0.0, rate=50.0, wait=10.0,
            on_sample=lambda n: (started.set(), limp_seen.append(driver._limp)))
        limp_after = driver._limp
        # the driver got the hold: minimum stiffness, the motors' mean where it was
        d_now, r_now = float(robot.d[0]), float(robot.r[0])
    finally:
        stop_hand.set()
        hand_thread.join(2.0)
        executor.shutdown()
        driver.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert devices == [DEVICE]
    if mode == 'off':
        # limp for most of the recording (after the 0.5 s soften), on again at the end
        assert sum(limp_seen) > 0.6 * len(limp_seen), (sum(limp_seen), len(limp_seen))
        assert not limp_seen[0] and not limp_after
    else:
        assert not any(limp_seen)
    assert abs(d_now) < 1e-3, d_now
    assert abs(r_now - r_start) < 2e-3, (r_now, r_start)
    # about the driver's 200 Hz over the recording (loose bound: a loaded machine)
    assert len(t) > 100 * path.duration, len(t)
    assert np.all(np.diff(t) > 0)
    # the recording shows the hand's motion: from Q0 to about 0.6 rad (the spring at d = 0
    # resists the hand by sigma / (sigma + K_HAND) ~ 4 %)
    assert abs(q[0, 0] - Q0) < 0.02
    assert 0.5 < q[-1, 0] < 0.62, q[-1, 0]
    demo = fit_demonstration(t, q)
    assert demo.trajectory.evaluate([demo.duration])[0][0, 0] == pytest.approx(q[-1, 0], abs=0.01)
    assert demo.motion[1] - demo.motion[0] > 0.8
