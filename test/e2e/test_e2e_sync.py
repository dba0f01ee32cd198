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
End to end: a 2-dof robot, one controller process per joint, trials synchronized by sync_group.

``config/paper_exp2_2dof.yaml`` (the 2-link chain, its per-joint nominal models, R = 3, the
paper's stiffness profiles b/a) with a one-period trial (t_f = pi s) and the homing/settle of
test_e2e_learning.  The per-joint desired motions (29) are given as CSV so that each one-joint
controller follows its own joint's q_i (the sign alternates with i).  The same robot learned by
ONE controller of both joints is the reference for E(5).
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

import numpy as np
import pytest
from sensor_msgs.msg import JointState
from soft_ilc_ros.cli_ros import service_name, ServiceUnavailable, TriggerClient
from soft_ilc_ros.ilc.trajectory import PaperExp2Cosine
from soft_ilc_ros.params import ros_yaml as P
from soft_ilc_ros.processes import node_command, raise_priority_preexec, stop_process
from soft_ilc_ros.recording.bag import read_bag
import yaml

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

CONTROLLER = 'soft_ilc_ros.nodes.controller_node'
SIM = 'soft_ilc_ros.nodes.sim_driver_node'
REPO = Path(__file__).resolve().parents[2]
DURATION = math.pi                 # one period of (29)
RATE = 200.0
PERIOD = 1.0 / RATE
NODES = ('controller', 'controller_j2')
# realtime_priority of every loop process (driver and both controllers, as config/hardware/
# qbmove_hardware.yaml): three 200 Hz loops on 2 cores.  Without it (SOFT_ILC_SYNC_RT=0) commands
# of the split group act a cycle later than predicted on 4-24 % of the samples of trials 2-5 and
# E(5) comes out +13 ... +97 % above one process; with it 0 mispredicted samples, E(5) within 1 %.
# Where SCHED_FIFO is refused (no CAP_SYS_NICE) the nodes warn and run normally.
RT = int(os.environ.get('SOFT_ILC_SYNC_RT', '50'))


def write_params(tmp_path, storage, split: bool) -> Path:
    """Params of config/paper_exp2_2dof.yaml: one controller of both joints, or one per joint."""
    nodes = P.load_params_file(REPO / 'config' / 'paper_exp2_2dof.yaml')
    flat = {k.split('/')[-1]: v for k, v in nodes.items()}
    t = np.arange(0.0, DURATION + 1e-9, 1e-3)
    q, _, _ = PaperExp2Cosine(n_joints=2, duration=DURATION).evaluate(t)
    for cols, name in (([0, 1], 'q12.csv'), ([0], 'q1.csv'), ([1], 'q2.csv')):
        header = ','.join(['t'] + [f'q_{c + 1}' for c in cols])
        np.savetxt(tmp_path / name, np.c_[t, q[:, cols]], delimiter=',', header=header,
                   comments='')
    base = dict(flat['controller'])
    base.update({'trajectory.type': 'csv', 'trajectory.path': str(tmp_path / 'q12.csv'),
                 'homing_time': 1.5, 'settle_time': 1.0, 'abort_error': 1.0,
                 'state_timeout': 0.5, 'auto_update': True, 'record': True,
                 'storage_dir': str(storage)})
    driver = dict(flat['sim_driver'], initial_position=[0.0, 0.0])
    if RT:
        base['realtime_priority'] = RT
        driver['realtime_priority'] = RT
    doc = {'sim_driver': {'ros__parameters': driver}}
    if not split:
        doc['controller'] = {'ros__parameters': base}
        path = tmp_path / 'single.yaml'
    else:
        members = [f'/{n}' for n in NODES]
        for i, node in enumerate(NODES):
            p = dict(base)
            p.update({'joints': [base['joints'][i]],
                      'trajectory.path': str(tmp_path / f'q{i + 1}.csv'),
                      'stiffness.profiles': [base['stiffness.profiles'][i]],
                      'sync_group': 'arm', 'sync_members': members, 'sync_timeout': 5.0,
                      'max_iterations': 9})
            for key in ('model.inertia', 'model.damping', 'model.load_torque'):
                p[key] = [base[key][i]]
            doc[node] = {'ros__parameters': p}
        path = tmp_path / 'split.yaml'
    path.write_text(yaml.safe_dump(json.loads(json.dumps(doc))))   # no YAML aliases
    return path


class Procs:
    def __init__(self, tmp_path):
        self.tmp, self.procs = tmp_path, {}

    def start(self, key, exe, module, params, node_name=None):
        cmd = node_command(exe, module) + ['--ros-args', '--params-file', str(params)]
        if node_name:
            cmd += ['-r', f'__node:={node_name}']
        log = open(self.tmp / f'{key}.log', 'a')
        pre = raise_priority_preexec() if exe != 'controller' else None
        self.procs[key] = (subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                            preexec_fn=pre), log)

    def log(self, key):
        return (self.tmp / f'{key}.log').read_text()

    def kill(self, key):
        p, log = self.procs.pop(key)
        p.send_signal(signal.SIGKILL)
        p.wait(10)
        log.close()

    def close(self):
        for key in list(self.procs):
            p, log = self.procs.pop(key)
            stop_process(p)
            log.close()


@pytest.fixture
def procs(ros_domain, tmp_path):
    ps = Procs(tmp_path)
    yield ps
    ps.close()


def wait_ready(client, procs, nodes, timeout=60.0):
    for node in nodes:
        try:
            client.wait(service_name('', node, 'run_trial'), timeout)
        except ServiceUnavailable as exc:
            pytest.fail(f'{exc}\n{procs.log(node)[-3000:]}')
    deadline = time.monotonic() + timeout
    while client.node.count_publishers('/joint_states') == 0:
        assert time.monotonic() < deadline, procs.log('sim_driver')[-3000:]
        time.sleep(0.1)
    time.sleep(1.0)


def soft_ilc(*args, timeout=120):
    exe = Path(sys.executable).with_name('soft-ilc')
    cmd = [str(exe)] if exe.is_file() else [sys.executable, '-m', 'soft_ilc_ros.cli']
    return subprocess.run(cmd + list(args), capture_output=True, text=True, timeout=timeout,
                          env=dict(os.environ))


def parse_multi(stdout: str) -> dict:
    """Parse what ``soft-ilc trial --node A --node B`` prints: {node: (success, reply)}."""
    out, node, lines = {}, None, []
    for line in stdout.splitlines() + ['node: <end>']:
        if line.startswith('node: '):
            if node is not None:
                out[node] = (lines[0] == 'success: true', json.loads('\n'.join(lines[1:])))
            node, lines = line[len('node: '):].strip('/'), []
        else:
            lines.append(line)
    return out


def starved(replies) -> bool:
    """Whether the whole group aborted because the driver's joint states stalled."""
    reasons = [r.get('reason') or '' for _, r in replies.values()]
    stalled = ['joint states have a gap' in x or 'joint states stale' in x for x in reasons]
    aborted = [bool(r.get('aborted')) for _, r in replies.values()]
    return len(reasons) == len(NODES) and all(aborted) and any(stalled)


def first_stamps(reply, node):
    """Stamps of the first ~/reference and of the first trial /command in the trial's bag (s)."""
    bag = read_bag(reply['bag'])
    ref = bag[f'/{node}/reference'][0][1].header.stamp
    cmd = bag['/command'][0][1].header.stamp
    return ref.sec + 1e-9 * ref.nanosec, cmd.sec + 1e-9 * cmd.nanosec


def call_apart(nodes, gap):
    """Call ~/run_trial of ``nodes`` from separate clients, ``gap`` s apart; the replies."""
    replies = {}

    def one(node, delay):
        with TriggerClient(f'e2e_{node}') as c:
            c.wait(service_name('', node, 'run_trial'), 60)
            go.wait(60)
            time.sleep(delay)
            try:
                ok, msg = c.call(service_name('', node, 'run_trial'), timeout=60)
                replies[node] = (ok, json.loads(msg))
            except ServiceUnavailable as exc:
                replies[node] = (False, {'error': str(exc)})
    go = threading.Event()
    threads = [threading.Thread(target=one, args=(n, i * gap)) for i, n in enumerate(nodes)]
    for t in threads:
        t.start()
    return go, threads, replies


def test_two_synchronized_controllers_start_together_learn_like_one_and_abort_together(
        procs, ros_domain, tmp_path):
    # reference: ONE controller process of both joints
    single = write_params(tmp_path, tmp_path / 'storage_single', split=False)
    procs.start('sim_driver', 'sim_driver', SIM, single)
    procs.start('controller', 'controller', CONTROLLER, single)
    with TriggerClient('e2e_sync') as client:
        wait_ready(client, procs, ['controller'])
        E_single = []
        for k in range(1, 6):
            ok, msg = client.call(service_name('', 'controller', 'run_trial'), timeout=120)
            reply = json.loads(msg)
            assert ok and reply['k'] == k, reply
            E_single.append(reply['E'])
            late_single = reply['timing']['mispredicted_samples']
            print('one process', k, reply['E'], reply['timing']['mispredicted_samples'])
    procs.close()

    split = write_params(tmp_path, tmp_path / 'storage_split', split=True)
    procs.start('sim_driver', 'sim_driver', SIM, split)
    procs.start('controller', 'controller', CONTROLLER, split)
    procs.start('controller_j2', 'controller', CONTROLLER, split, node_name='controller_j2')
    with TriggerClient('e2e_sync2') as client:
        wait_ready(client, procs, NODES)
    # (a) one soft-ilc trial with both --node, trials 1..5
    E_split, diffs = [], {'cli': [], 'apart': []}
    for k in range(1, 6):
        run = soft_ilc('trial', '--node', NODES[0], '--node', NODES[1], '--timeout', '90')
        replies = parse_multi(run.stdout)
        if starved(replies):                     # the loaded machine stalled the driver: once more
            run = soft_ilc('trial', '--node', NODES[0], '--node', NODES[1], '--timeout', '90')
            replies = parse_multi(run.stdout)
        assert run.returncode == 0 and set(replies) == set(NODES), \
            '\n'.join([run.stdout, run.stderr] + [procs.log(n)[-2000:] for n in NODES])
        for node, (ok, r) in replies.items():
            assert ok and r['k'] == k and r['sync']['group'] == 'arm', (node, r)
        stamps = {n: first_stamps(r, n) for n, (_, r) in replies.items()}
        diffs['cli'].append([abs(stamps[NODES[0]][i] - stamps[NODES[1]][i]) for i in (0, 1)])
        E_split.append(float(np.mean([replies[n][1]['E'] for n in NODES])))
        late_split = max(r['timing']['mispredicted_samples'] for _, r in replies.values())
        print('two processes', k, [(r['E'], r['timing']['mispredicted_samples'])
                                   for _, r in replies.values()])
        assert replies[NODES[0]][1]['sync']['start'] == replies[NODES[1]][1]['sync']['start']
    # (b) two service calls 0.5 s apart, trials 6 and 7
    for k in (6, 7):
        for attempt in range(2):
            go, threads, replies = call_apart(NODES, 0.5)
            go.set()
            for t in threads:
                t.join(120)
            if attempt or not starved(replies):    # a stalled driver: the same k once more
                break
        for node, (ok, r) in replies.items():
            assert ok and r['k'] == k, (node, r)
        stamps = {n: first_stamps(r, n) for n, (_, r) in replies.items()}
        diffs['apart'].append([abs(stamps[NODES[0]][i] - stamps[NODES[1]][i]) for i in (0, 1)])
    print('E(k) one process:', E_single, 'two synchronized processes:', E_split)
    print('first ~/reference, first trial /command stamp differences (s):', diffs)
    for mode, d in diffs.items():
        assert len(d) == (5 if mode == 'cli' else 2)
        assert all(ref <= PERIOD + 1e-9 and cmd <= PERIOD + 1e-9 for ref, cmd in d), (mode, d)
    # E(5) of the same robot learned by one process: within 10 % when both trials 5 ran with
    # the loop on time; a loaded machine (commands acting a sample later than predicted on more
    # than 5 % of the samples) shifts E(k) of either run by tens of %, then only 50 % is asked
    N = int(round(DURATION * RATE)) + 1
    clean = max(late_single, late_split) <= 0.05 * N
    print(f'E(5): {E_split[4]:.5f} (two processes) vs {E_single[4]:.5f} (one), mispredicted '
          f'samples in trial 5: {late_split} / {late_single} of {N}; clean = {clean}')
    assert E_split[4] == pytest.approx(E_single[4], rel=0.10 if clean else 0.5), \
        (E_split, E_single)
    assert E_split[4] < E_split[0], E_split
    # soft-ilc learn with both --node: trials 8 and 9 (max_iterations), every one synchronized
    run = soft_ilc('learn', '--node', NODES[0], '--node', NODES[1], '--timeout', '90')
    replies = parse_multi(run.stdout)
    assert run.returncode == 0 and set(replies) == set(NODES), \
        '\n'.join([run.stdout, run.stderr] + [procs.log(n)[-2000:] for n in NODES])
    for node, (_, r) in replies.items():
        assert r['stopped_by'] == 'max_iterations' and r['next_iteration'] == 10, r
        assert [it['k'] for it in r['iterations']] == [8, 9], r
    diffs['learn'] = [[abs(a - b) for a, b in zip(first_stamps(i0, NODES[0]),
                                                  first_stamps(i1, NODES[1]))]
                      for i0, i1 in zip(replies[NODES[0]][1]['iterations'],
                                        replies[NODES[1]][1]['iterations'])]
    print('soft-ilc learn: first stamp differences (s):', diffs['learn'])
    assert all(ref <= PERIOD + 1e-9 and cmd <= PERIOD + 1e-9 for ref, cmd in diffs['learn'])

    # a member killed mid-trial: the other aborts (naming it), holds, and still serves
    go, threads, replies = call_apart(NODES, 0.0)
    with TriggerClient('e2e_watch') as watch:
        seen = []
        watch.node.create_subscription(JointState, '/controller_j2/reference',
                                       lambda m: seen.append(m), 10)
        go.set()
        deadline = time.monotonic() + 30
        while not seen and time.monotonic() < deadline:
            watch.executor.spin_once(timeout_sec=0.05)
        assert seen, procs.log('controller_j2')[-3000:]
        time.sleep(1.0)                                  # mid-trial (t_f = pi s)
        procs.kill('controller_j2')
        threads[0].join(60)
        ok, r = replies['controller']
        assert not ok and r['aborted'] and r['k'] == 10, r
        assert '/controller_j2' in r['reason'] and 'silent' in r['reason'], r
        assert r['bag'].endswith('_aborted')
        ok, a = watch.call(service_name('', 'controller', 'abort'))
        assert not ok and 'nothing to abort' in json.loads(a)['error']
        # the next trial waits for the missing member, then refuses naming it
        ok, msg = watch.call(service_name('', 'controller', 'run_trial'), timeout=60)
        r = json.loads(msg)
        assert not ok and r['k'] == 10 and '/controller_j2' in r['reason'], r
        assert 'sync_timeout' in r['reason'], r
    log = procs.log('controller')
    assert 'Traceback' not in log, log[-3000:]
