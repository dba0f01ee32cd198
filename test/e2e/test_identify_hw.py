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
``~/identify`` over the emulated hardware: emulator + qbmove_driver + controller processes.

The firmware emulator (``qbmove_emulator --robot PRESET``: 12-bit encoders, the servo lag, the
Coulomb friction and the current limit of the lab preset) stands for the devices, the
``qbmove_driver`` talks to it over a pty at 200 Hz and the ``controller`` runs the experiment of
the shipped paper config; ``soft-ilc identify --node controller`` calls it.  The figures must be
within 10 % (I, Delta) and 20 % (beta) of the emulated robot's truth, for 1 joint (the vertical
Exp. 3 robot: a load torque to find) and 3 joints (the Exp. 2 arm).
"""
import json
import math
from pathlib import Path
import subprocess
import sys

import pytest
from soft_ilc_ros.experiment.identify import true_model
from soft_ilc_ros.params.configs import ControllerConfig
from soft_ilc_ros.params.ros_yaml import load_params_file, node_params
from soft_ilc_ros.sim.presets import robot_preset
import yaml

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[2]
CASES = {'1dof': ('paper_exp3.yaml', 'exp3_vertical', [0.0]),
         '3dof': ('paper_exp2_3dof.yaml', 'exp2_3dof', [-math.pi / 12, math.pi / 12,
                                                        -math.pi / 12])}


def _cmd(executable, module):
    from soft_ilc_ros.processes import node_command
    return node_command(executable, module)


@pytest.fixture
def procs(ros_domain, tmp_path):
    running = []

    def start(name, cmd, preexec_fn=None):
        log = open(tmp_path / f'{name}.log', 'w')
        p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, preexec_fn=preexec_fn)
        running.append((p, log))
        return p
    yield start
    from soft_ilc_ros.processes import stop_process
    for p, log in running:
        stop_process(p)
        log.close()


@pytest.mark.flaky(reruns=1, reruns_delay=2)   # real-time over DDS on a shared machine: one rerun
@pytest.mark.parametrize('case', sorted(CASES))
def test_identify_over_emulated_hardware(procs, qbmove_emulator, tmp_path, case):
    from soft_ilc_ros.processes import raise_priority_preexec
    config, preset, q0 = CASES[case]
    n = len(q0)
    ids = tuple(range(1, n + 1))
    _, link = qbmove_emulator(ids, preset, q0=q0)
    doc = yaml.safe_load((ROOT / 'config' / config).read_text())
    section = next(v for key, v in doc.items() if key.split('/')[-1] == 'controller')
    section['ros__parameters'].update(homing_time=1.0, settle_time=0.5, state_timeout=1.0,
                                      storage_dir=str(tmp_path / 'storage'))
    params = tmp_path / 'params.yaml'
    params.write_text(yaml.safe_dump({'controller': section}))
    procs('driver', _cmd('qbmove_driver', 'soft_ilc_ros.nodes.qbmove_driver_node') + [
        '--ros-args', '-p', f'serial_port:={link}', '-p', f'device_ids:={list(ids)}', '-p',
        'autostart:=true', '-p', 'rate:=200.0', '-p', 'timeout:=0.05', '-p',
        'command_timeout:=0.5'], preexec_fn=raise_priority_preexec())
    procs('controller', _cmd('controller', 'soft_ilc_ros.nodes.controller_node')
          + ['--ros-args', '--params-file', str(params)])
    out = subprocess.run([sys.executable, '-m', 'soft_ilc_ros.cli', 'identify', '--node',
                          'controller', '--wait', '60', '--timeout', '120'],
                         capture_output=True, text=True, timeout=200)
    logs = '\n'.join(f'--- {p}\n' + (tmp_path / f'{p}.log').read_text()[-3000:]
                     for p in ('emulator', 'driver', 'controller'))
    assert out.returncode == 0, out.stdout + out.stderr + logs
    status, _, text = out.stdout.partition('\n')         # 'success: true' then the JSON
    assert status == 'success: true', out.stdout
    reply = json.loads(text)
    flat = node_params(load_params_file(params), 'controller')
    ctrl = ControllerConfig.from_params(flat, base_dir=ROOT / 'config')
    truth = true_model(ctrl, robot_preset(preset))
    table = []
    for tr in truth:
        got = reply['joints'][tr['joint']]
        table.append({k: (round(got[k], 6), round(tr[k], 6))
                      for k in ('inertia', 'damping', 'coulomb', 'load_torque')})
    print(f'{case}: (identified, truth) {table}; residuals '
          f'{[reply["joints"][t["joint"]]["residual"] for t in truth]}')
    for tr in truth:
        got = reply['joints'][tr['joint']]
        assert got['inertia'] == pytest.approx(tr['inertia'], rel=0.10), table
        assert got['damping'] == pytest.approx(tr['damping'], rel=0.20), table
        assert got['load_torque'] == pytest.approx(tr['load_torque'], rel=0.10), table
    # the overlay is what a second --params-file applies
    flat.update(node_params(load_params_file(reply['overlay']), 'controller'))
    model = ControllerConfig.from_params(flat, base_dir=ROOT / 'config').models
    assert [m.inertia for m in model] == pytest.approx(
        [reply['joints'][t['joint']]['inertia'] for t in truth], rel=1e-5)
