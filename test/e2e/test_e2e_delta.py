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
End to end, paper Experiment 4 over ROS: sim_driver on the MuJoCo qbdelta + controller.

config/paper_exp4_delta.yaml as it is (the obstacles O1, O2 in the scene, contact-tolerant
abort, ``homing_waypoints`` bringing the tool back over the obstacles from where a trial
stopped) with the robot started at qhat(0), 10 trials through ``~/run_trial`` and nothing
else: the first one is blocked by the obstacles and learned from, no trial aborts (homing
included), E(10) < E(1), and every bag holds the ``contact_wrench`` of the simulated obstacles.
Two controller overrides make the loop stand the ROS command delay of a loaded machine (see
``_params``): the velocity weight Q22 = 0.001 (delta unchanged) and the fast path.
"""
import json
from pathlib import Path

import numpy as np
import pytest
from soft_ilc_ros.params import ros_yaml as P
from soft_ilc_ros.recording.bag import read_bag
from soft_ilc_ros.sim.delta_task import EXP4
from test_e2e_learning import call, CONTROLLER, procs, SIM, wait_for_driver  # noqa: F401
from test_e2e_learning import client  # noqa: F401
import yaml

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / 'config' / 'paper_exp4_delta.yaml'
TRIALS = 10


def _params(tmp_path) -> Path:
    """Return the Exp. 4 params file with absolute CSV paths, this test's storage, q0 = qhat(0)."""
    nodes = P.load_params_file(CONFIG)
    ctrl = dict(next(v for k, v in nodes.items() if k.split('/')[-1] == 'controller'))
    sim = dict(next(v for k, v in nodes.items() if k.split('/')[-1] == 'sim_driver'))
    for key in ('trajectory.path', 'stiffness.path'):
        ctrl[key] = str(CONFIG.parent / ctrl[key])
    ctrl.update({'storage_dir': str(tmp_path / 'storage'), 'record': True, 'auto_update': True,
                 'settle_time': 1.0, 'state_timeout': 0.5,
                 # homing / settle limit: on a loaded machine a sim_driver stall (up to ~1 s
                 # measured, simulated as one 0.25 s step) kicks the stiff Delta at qhat(0)
                 'abort_error': 1.0,
                 # Q = diag(1, 0.001), not the paper's diag(1, 0.01): delta (9)/(10) and K_pon
                 # depend on Q11 / R only (0.557 N m/rad either way); Q22 sets the velocity gain
                 # K_don, 0.057 s with 0.01, 0.024 s with 0.001, and so the loop-delay margin,
                 # while this ROS loop on a loaded 2-core machine measures 1-14 periods of
                 # command delay (p50, reply 'timing').  Offline (bench/bench_exp4_delay_margin.py,
                 # 12-bit encoders, 1.5 A motor current limit), E of trials 1 -> 4 at a mean delay
                 # of 4 / 6 / 8 periods: 0.01 0.147 -> 0.052 / 0.153 -> 0.094 / 0.177 -> 0.154;
                 # 0.001 0.139 -> 0.042 / 0.141 -> 0.043 / 0.150 -> 0.089 (without the current
                 # limit 0.01 went unstable from 3 periods: a growing 7 Hz oscillation of joints 1
                 # and 3 while settling at qhat(0)).
                 'Q': [1.0, 0.001],
                 # the fast path: the command is published in the joint_states callback (the
                 # single-threaded executor's measured delay is 7-50 periods under load)
                 'executor': 'events'})
    q0 = EXP4.joint_samples()[1][0]
    sim['initial_position'] = [float(x) for x in q0]
    doc = {'controller': {'ros__parameters': ctrl}, 'sim_driver': {'ros__parameters': sim}}
    path = tmp_path / 'params.yaml'
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.mark.flaky(reruns=1, reruns_delay=2)   # real-time over DDS on a shared machine: one rerun
def test_delta_learns_through_contacts_over_ros(procs, client, tmp_path):  # noqa: F811
    params = _params(tmp_path)
    procs.start('sim_driver', SIM, params)
    procs.start('controller', CONTROLLER, params)
    wait_for_driver(client, procs)
    replies = []
    for _ in range(TRIALS):
        ok, r = call(client, 'run_trial', timeout=90.0)
        print('trial', r.get('k'), 'E =', r.get('E'), 'aborted:', r.get('aborted'),
              r.get('reason', ''), 'timing:', r.get('timing'))
        assert ok, (r, procs.log('controller'), procs.log('sim_driver'))
        assert not r.get('aborted'), r
        replies.append(r)
    E = [r['E'] for r in replies]
    print('E(k) =', [round(x, 5) for x in E])
    assert [r['k'] for r in replies] == list(range(1, TRIALS + 1))
    assert E[-1] < E[0], E
    peaks, counts = [], []
    for r in replies:
        bag = read_bag(r['bag'])
        wrenches = bag.get('/contact_wrench', [])
        counts.append(len(wrenches))
        assert len(wrenches) > 100, {t: len(m) for t, m in bag.items()}
        f = np.array([[w.wrench.force.x, w.wrench.force.y, w.wrench.force.z]
                      for _, w in wrenches])
        peaks.append(float(np.max(np.linalg.norm(f, axis=1))))
    print('contact_wrench messages per bag =', counts)
    print('peak contact force per trial [N] =', [round(x, 2) for x in peaks])
    assert peaks[0] > 1.0, peaks              # the first trial is blocked by an obstacle
    assert json.loads(json.dumps(replies[-1]))['k'] == TRIALS
