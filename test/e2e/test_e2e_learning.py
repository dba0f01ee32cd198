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
End to end: sim_driver + controller(s) as processes (console scripts) over DDS on loopback.

Shortened paper Experiment 1 (homing 1 s, settle 0.8 s, 2 s trial).  Params files are written
into tmp_path in the same ROS 2 params format as config/*.yaml.  The nodes are the installed
console scripts next to the test's Python (``.venv/bin/controller`` ...); ``node_command`` falls
back to ``python -c`` (and says so on stderr) only when a script is missing.
"""
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from soft_ilc_ros.cli_ros import service_name, TriggerClient
from soft_ilc_ros.params import ros_yaml as P
from soft_ilc_ros.processes import node_command, raise_priority_preexec, stop_process
from soft_ilc_ros.recording.bag import list_bags, read_bag
import yaml

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

CONTROLLER = 'soft_ilc_ros.nodes.controller_node'
SIM = 'soft_ilc_ros.nodes.sim_driver_node'
REPO = Path(__file__).resolve().parents[2]


def exp2_2dof_model(joint: int) -> dict:
    """Return the nominal model (I, beta, Delta) of one joint of config/paper_exp2_2dof.yaml."""
    nodes = P.load_params_file(REPO / 'config' / 'paper_exp2_2dof.yaml')
    flat = next(v for k, v in nodes.items() if k.split('/')[-1] == 'controller')
    return {f'model.{key}': [float(flat[f'model.{key}'][joint])]
            for key in ('inertia', 'damping', 'load_torque')}


def controller_section(joints, storage, **over):
    p = {'joints': joints, 'model.inertia': [0.005], 'model.damping': [0.02],
         'model.load_torque': [0.0], 'R': 1.0, 'trajectory.type': 'paper_exp1',
         'stiffness.type': 'constant', 'stiffness.value': [0.0], 'homing_time': 1.0,
         'settle_time': 0.8, 'auto_update': True, 'state_timeout': 0.5,
         'storage_dir': str(storage), 'record': True}
    p.update(over)
    return {'ros__parameters': p}


def write_params(tmp_path, n_joints=1, storage=None, extra_nodes=None, **over):
    storage = storage or tmp_path / 'storage'
    joints = [f'qbmove{i + 1}' for i in range(n_joints)]
    doc = {'sim_driver': {'ros__parameters': {
        'joints': joints, 'rate': 200.0, 'command_timeout': 0.5,
        'initial_position': [0.0] * n_joints,
        'robot.preset': 'exp1_1dof' if n_joints == 1 else 'exp2_2dof'}}}
    if extra_nodes is None:
        doc['controller'] = controller_section(['qbmove1'], storage, **over)
    else:
        doc.update(extra_nodes(storage))
    path = tmp_path / 'params.yaml'
    path.write_text(yaml.safe_dump(doc))
    return path


class Procs:
    def __init__(self, tmp_path):
        self.tmp, self.procs = tmp_path, {}

    def start(self, key, module, params, node_name=None, extra=()):
        exe = key.split('#')[0]
        cmd = node_command(exe, module) + ['--ros-args', '--params-file', str(params)]
        if node_name:
            cmd += ['-r', f'__node:={node_name}']
        cmd += list(extra)
        log = open(self.tmp / f'{key.replace("#", "_")}.log', 'a')
        # the driver gets the real-time priority the controller gives itself (if permitted)
        pre = raise_priority_preexec() if exe != 'controller' else None
        self.procs[key] = (subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                            preexec_fn=pre), log)
        return self.procs[key][0]

    def log(self, key):
        return (self.tmp / f'{key.replace("#", "_")}.log').read_text()[-3000:]

    def stop(self, key, sig=None):
        p, log = self.procs.pop(key)
        if sig is not None:
            p.send_signal(sig)
            p.wait(10)
        code = stop_process(p)
        log.close()
        return code

    def close(self):
        for key in list(self.procs):
            self.stop(key)


@pytest.fixture
def procs(ros_domain, tmp_path):
    ps = Procs(tmp_path)
    yield ps
    ps.close()


@pytest.fixture
def client(ros_domain):
    with TriggerClient('e2e_test') as c:
        yield c


def wait_for_driver(client, procs, node='controller', timeout=60.0):
    """Wait until the driver publishes joint_states and the controller's services are up."""
    try:
        client.wait(service_name('', node, 'run_trial'), timeout)
    except Exception as exc:
        pytest.fail(f'{exc}\n{procs.log(node.replace("_j2", "#j2"))}')
    deadline = time.monotonic() + timeout
    while client.node.count_publishers('/joint_states') == 0:
        assert time.monotonic() < deadline, procs.log('sim_driver')
        time.sleep(0.1)
    time.sleep(1.0)


def call(client, service, node='controller', timeout=120.0, wait=60.0):
    ok, msg = client.call(service_name('', node, service), timeout=timeout, wait=wait)
    return ok, json.loads(msg)


@pytest.mark.flaky(reruns=1, reruns_delay=2)   # real-time over DDS on a shared machine: one rerun
def test_learning_over_five_trials_with_bags(procs, client, tmp_path):
    params = write_params(tmp_path)
    procs.start('sim_driver', SIM, params)
    procs.start('controller', CONTROLLER, params)
    wait_for_driver(client, procs)
    replies = []
    for _ in range(5):
        ok, r = call(client, 'run_trial')
        assert ok, (r, procs.log('controller'))
        replies.append(r)
    assert [r['k'] for r in replies] == [1, 2, 3, 4, 5]
    E = [r['E'] for r in replies]
    print('E(k) =', E, 'timing', [r.get('timing') for r in replies], 'updates',
          [r['update'].get('rolled_back') for r in replies])
    assert E[4] <= 0.5 * E[0], E
    bag_dirs = {Path(r['bag']) for r in replies}
    listing = list_bags(next(iter(bag_dirs)).parent)
    assert set(listing.complete) == bag_dirs and not listing.partial
    N = 401                                          # 2 s at 200 Hz, t[-1] = t_f
    for r in replies:
        bag = read_bag(r['bag'])
        counts = {t: len(m) for t, m in bag.items()}
        for topic in ('/command', '/controller/reference', '/controller/feedforward',
                      '/controller/feedback'):
            assert counts[topic] == N, counts
        assert counts['/controller/iteration'] == 1
        assert counts['/joint_states'] >= 0.8 * N, counts
        summary = json.loads(bag['/controller/iteration'][0][1].data)
        assert summary['k'] == r['k'] and summary['E'] == pytest.approx(r['E'])
        assert summary['bag'] == r['bag'] and not summary['aborted']


def test_two_controllers_one_per_joint_learn_at_once(procs, client, tmp_path):
    def nodes(storage):
        # each controller with ITS joint's nominal model: the base joint of the chain carries
        # the distal link (I ~ 0.018 kg m^2, not the 1-dof 0.005)
        # homing/settling as in that config: the chain needs longer to come to rest at qhat(0)
        common = {'abort_error': 1.0, 'homing_time': 1.5, 'settle_time': 1.0}
        return {'controller': controller_section(['qbmove1'], storage, **common,
                                                 **exp2_2dof_model(0)),
                'controller_j2': controller_section(['qbmove2'], storage, **common,
                                                    **exp2_2dof_model(1))}
    params = write_params(tmp_path, n_joints=2, extra_nodes=nodes)
    procs.start('sim_driver', SIM, params)
    procs.start('controller', CONTROLLER, params)
    procs.start('controller#j2', CONTROLLER, params, node_name='controller_j2')
    wait_for_driver(client, procs)
    wait_for_driver(client, procs, 'controller_j2')
    results = {'controller': [], 'controller_j2': []}

    # decentralized ILC runs the trials of all joints together (common t = 0): both calls are
    # issued at the same instant (a barrier), after each client has found its service
    start_together = threading.Barrier(len(results), timeout=120)

    def learn(node):
        with TriggerClient(f'e2e_{node}') as c:
            c.wait(service_name('', node, 'run_trial'), 60)
            for _ in range(3):
                start_together.wait()
                results[node].append(call(c, 'run_trial', node=node))
    threads = [threading.Thread(target=learn, args=(n,)) for n in results]
    for t in threads:
        t.start()
    for t in threads:
        t.join(300)
    for node, res in results.items():
        print(node, [(r.get('E'), r.get('reason'), r.get('timing')) for _, r in res])
        for _, r in res:
            if r.get('bag'):
                ref = read_bag(r['bag'])[f'/{node}/reference']
                print('  T0', ref[0][1].header.stamp.sec + 1e-9 * ref[0][1].header.stamp.nanosec)
    for node, res in results.items():
        assert all(ok for ok, _ in res), (node, res)
        assert [r['k'] for _, r in res] == [1, 2, 3]
        E = [r['E'] for _, r in res]
        print(node, 'E(k) =', E)
        assert E[2] < E[0], (node, E)
        bag = read_bag(res[0][1]['bag'])
        names = {n for _, m in bag['/command'] for n in m.name}
        dev = 'qbmove1' if node == 'controller' else 'qbmove2'
        assert names == {f'{dev}_shaft_joint', f'{dev}_stiffness_virtual_joint'}


STARVED = ('joint states stale', 'joint states have a gap')


def call_trial(client, retries=1):
    """
    Call ``~/run_trial``; once more when the machine starved the driver (stale or gappy states).

    Such a trial is aborted and not learned from (k does not advance), which is the controller
    doing its job; the tests using this check what comes after, not the machine's load.
    """
    ok, r = call(client, 'run_trial')
    while retries > 0 and not ok and any(s in (r.get('reason') or '') for s in STARVED):
        print('trial starved by the machine, once more:', r.get('reason'))
        retries -= 1
        ok, r = call(client, 'run_trial')
    return ok, r


def test_restart_resumes_with_stored_feedforward(procs, client, tmp_path):
    params = write_params(tmp_path)
    procs.start('sim_driver', SIM, params)
    procs.start('controller', CONTROLLER, params)
    wait_for_driver(client, procs)
    for k in (1, 2, 3):
        ok, r = call_trial(client)
        assert ok and r['k'] == k, r
    procs.stop('controller', signal.SIGKILL)
    procs.start('controller', CONTROLLER, params)
    # a fresh participant: the old client still lists the killed server until its DDS lease expires
    with TriggerClient('e2e_after_restart') as fresh:
        wait_for_driver(fresh, procs)
        ok, r = call_trial(fresh)
    assert ok and r['k'] == 4, r
    task_dir = Path(r['bag']).parents[1]
    with np.load(task_dir / 'iter_00003.npz') as z:
        r_ff_next = z['r_ff_next'][:, 0]
    ff = np.array([m.position[0] for _, m in read_bag(r['bag'])['/controller/feedforward']])
    assert np.allclose(ff, r_ff_next, atol=1e-9)


def test_faults_no_driver_driver_lost_busy(procs, client, tmp_path):
    params = write_params(tmp_path)
    procs.start('controller', CONTROLLER, params)
    ok, r = call(client, 'run_trial')
    assert not ok and 'no joint states' in r['error'] and 'state_timeout' in r['error']
    sim = procs.start('sim_driver', SIM, params)
    wait_for_driver(client, procs)
    box = {}
    calling = threading.Event()

    def trial():
        with TriggerClient('e2e_trial') as c:
            c.wait(service_name('', 'controller', 'run_trial'), 60)   # discovery first
            calling.set()
            box['r'] = call(c, 'run_trial')
    t = threading.Thread(target=trial)
    t.start()
    assert calling.wait(60)
    time.sleep(2.8)                       # homing 1 + settle 0.8: inside the 2 s trial
    busy = {s: call(client, s) for s in ('run_trial', 'update', 'reset')}
    for s, (ok, r) in busy.items():
        assert not ok and 'busy' in r['error'], (s, r)
    procs.stop('sim_driver', signal.SIGKILL)
    t.join(60)
    ok, r = box['r']
    assert not ok and r['aborted'] and r['k'] == 1, r
    assert r['bag'].endswith('_aborted')
    ok, u = call(client, 'update')
    assert not ok and 'no finished trial' in u['error']
    ok, a = call(client, 'abort')              # still serving
    assert not ok and 'nothing to abort' in a['error']
    assert sim.poll() is not None


def soft_ilc(*args, timeout=240):
    """Run the installed ``soft-ilc`` console script (ROS_DOMAIN_ID of the ros_domain fixture)."""
    exe = Path(sys.executable).with_name('soft-ilc')
    cmd = [str(exe)] if exe.is_file() else [sys.executable, '-m', 'soft_ilc_ros.cli']
    return subprocess.run(cmd + list(args), capture_output=True, text=True, timeout=timeout,
                          env=dict(os.environ))


@pytest.mark.flaky(reruns=1, reruns_delay=2)   # real-time over DDS on a shared machine: one rerun
def test_demo_learns_writes_bags_and_plots_then_report(ros_domain, tmp_path):
    out = tmp_path / 'demo'
    run = soft_ilc('demo', '--iterations', '3', '--out', str(out))
    assert run.returncode == 0, (run.stdout[-3000:], run.stderr[-3000:])
    lines = run.stdout.splitlines()
    E = [float(line.split('E = ')[1].split()[0])
         for line in lines if line.startswith('iteration ')]
    assert len(E) == 3, run.stdout
    listing = list_bags(next((out / 'storage').rglob('bags')))
    assert len(listing.complete) == 3 and not listing.partial
    pngs = {p.name for p in (out / 'plots').glob('*.png')}
    assert {'error.png', 'feedback_rms.png', 'tracking.png'} <= pngs, pngs
    assert all((out / 'plots' / n).stat().st_size > 10_000 for n in pngs)
    assert f'bags under {out / "storage"}' in run.stdout
    table = json.loads((out / 'plots' / 'iterations.json').read_text())
    # printed with 5 decimals
    assert [row['E'] for row in table['controller']] == pytest.approx(E, abs=1e-5)
    # the nodes are gone (stopped cleanly by the demo)
    for name in ('sim_driver', 'controller'):
        assert 'Traceback' not in (out / 'logs' / f'{name}.log').read_text()
    # soft-ilc report on the same directory (into a fresh folder)
    rep = soft_ilc('report', str(out / 'storage'), '--out', str(tmp_path / 'rep'))
    assert rep.returncode == 0, rep.stderr
    assert {p.name for p in (tmp_path / 'rep').glob('*.png')} == pngs
    bad = soft_ilc('report', str(tmp_path / 'nothing_here'))
    assert bad.returncode == 2 and 'not a directory' in bad.stderr
