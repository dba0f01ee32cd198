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
End to end without hardware: the qbmove_driver executable against the firmware emulator on a pty.

The signal tests run the emulator in this test process (serving a pseudo-terminal behind a symlink)
and check its activation state after the driver exited; the full-stack test runs it as its own
process (``qbmove_emulator --robot ...``) like the device it stands for.  The driver and the
controller run as processes (console scripts), talking DDS on loopback in the test's own domain.
"""
import json
import math
from pathlib import Path
import signal
import subprocess
import time

import pytest
from soft_ilc_ros.qbmove.emulator import FirstOrderPlant
import yaml

pytestmark = pytest.mark.e2e

DRIVER = 'soft_ilc_ros.nodes.qbmove_driver_node'
CONTROLLER = 'soft_ilc_ros.nodes.controller_node'
ROOT = Path(__file__).resolve().parents[2]


def _cmd(executable, module):
    from soft_ilc_ros.processes import node_command
    return node_command(executable, module)


def wait_for(pred, timeout, period=0.05):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(period)
    return bool(pred())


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


def driver_cmd(link, ids, rate=200.0, timeout=0.02, extra=()):
    return _cmd('qbmove_driver', DRIVER) + [
        '--ros-args', '-p', f'serial_port:={link}', '-p', f'device_ids:={list(ids)}', '-p',
        'autostart:=true', '-p', f'rate:={rate}', '-p', f'timeout:={timeout}', *extra]


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_motors_off_after_signal(pty_emulator, procs, tmp_path, sig):
    emu, link = pty_emulator((1, 2), FirstOrderPlant(2))
    p = procs('driver', driver_cmd(link, (1, 2)))
    assert wait_for(lambda: emu.device(1).active and emu.device(2).active, 30.0), \
        (tmp_path / 'driver.log').read_text()
    n0 = emu.device(1).commands.get(132, 0)                       # GET_MEASUREMENTS: the loop runs
    assert wait_for(lambda: emu.device(1).commands.get(132, 0) > n0 + 20, 10.0)
    p.send_signal(sig)
    rc = p.wait(20)
    log = (tmp_path / 'driver.log').read_text()
    assert rc == 0, log
    assert not emu.device(1).active and not emu.device(2).active, log
    assert 'motors off, port closed' in log
    assert 'Failed to publish log message to rosout' not in log      # no log after shutdown


#: Seconds after its start at which the emulator injects the dropped replies (the driver has
#: configured by then: the 1201-byte parameter list is read before).
FAULTS_AFTER = 5.0


@pytest.mark.flaky(reruns=1, reruns_delay=2)   # real-time over DDS on a shared machine: one rerun
@pytest.mark.slow
@pytest.mark.parametrize('n, drop', [(1, 0.0), (3, 0.0), (3, 0.05)],
                         ids=['1dof', '3dof', '3dof-5pct-dropped'])
def test_full_stack_learns_shortened_exp2(procs, qbmove_emulator, tmp_path, n, drop):
    """
    Run controller + qbmove_driver + emulator (n devices on one pty, the Exp 2 arm), 5 trials.

    Three processes, as on a real set-up: the firmware emulator
    (``qbmove_emulator --robot exp2_Ndof``, the device side, which on hardware costs the host no
    CPU), the driver and the controller, each with a raised priority like ``soft-ilc demo`` gives
    its processes.  The paper's config is used as shipped (R = 3 on every joint, the sampled
    synthesis of the delay and the servo lag, see config/paper_exp2_3dof.yaml), shortened to
    4 s.  With ``drop`` > 0 the emulator drops that share of its replies from ``FAULTS_AFTER`` s
    on (after the driver configured, before the first trial): a lost reply costs the driver one
    slot of its cycle and the device's last sample, so the stack still learns (E(5) <= 0.8 E(1);
    without drops 0.7 for 3 dof, 0.85 for 1 dof) without an abort or a lost device.
    """
    from soft_ilc_ros.cli_ros import TriggerClient, service_name
    from soft_ilc_ros.processes import raise_priority_preexec

    ids = tuple(range(1, n + 1))
    q0 = [(-1) ** i * math.pi / 12 for i in ids]                     # qhat(0) of (29)
    faults = ['--drop', str(drop), '--seed', '3', '--faults-after', str(FAULTS_AFTER)] \
        if drop else []
    emulator, link = qbmove_emulator(ids, f'exp2_{n}dof', q0=q0, extra=faults)
    doc = yaml.safe_load((ROOT / 'config' / f'paper_exp2_{n}dof.yaml').read_text())
    # 'controller' or '/**/controller'
    section = next(v for key, v in doc.items() if key.split('/')[-1] == 'controller')
    ctrl = section['ros__parameters']
    ctrl['trajectory']['duration'] = 4.0                            # a few seconds of (29)
    ctrl.update(homing_time=0.5, settle_time=0.3, auto_update=True, state_timeout=0.5,
                storage_dir=str(tmp_path / 'storage'), record=False)
    params = tmp_path / 'params.yaml'
    params.write_text(yaml.safe_dump({'controller': section}))

    procs('driver',
          driver_cmd(str(link), ids, rate=200.0, timeout=0.05,
                     extra=['-p', 'command_timeout:=0.5']), preexec_fn=raise_priority_preexec())
    procs('controller',
          _cmd('controller', CONTROLLER) + ['--ros-args', '--params-file', str(params)])
    from diagnostic_msgs.msg import DiagnosticArray
    loop_diag, device_level, device_values = [], {}, {}          # the driver's status, ~1 Hz

    def on_diag(msg):
        for st in msg.status:
            if st.name == '/qbmove_driver: loop':
                loop_diag.append({kv.key: kv.value for kv in st.values})
            else:                                                # bytes of length 1 in rclpy
                raw = isinstance(st.level, (bytes, bytearray))
                device_level[st.name] = st.level[0] if raw else int(st.level)
                device_values[st.name] = {kv.key: kv.value for kv in st.values}
    with TriggerClient('e2e_hw') as client:
        client.node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
        client.wait(service_name('', 'controller', 'run_trial'), 60.0)
        time.sleep(1.0)
        if drop:                                # the faults are on before the first trial
            assert wait_for(lambda: 'faults on' in (tmp_path / 'emulator.log').read_text(),
                            FAULTS_AFTER + 30.0), (tmp_path / 'emulator.log').read_text()
        E, timing = [], ''
        for k in range(1, 6):
            ok, msg = client.call(service_name('', 'controller', 'run_trial'), timeout=120.0,
                                  wait=30.0)
            reply = json.loads(msg)
            rates = [float(d['achieved_rate']) for d in loop_diag[1:]]
            timing = (f'driver loop: achieved rate min {min(rates, default=0):.1f} Hz, overruns '
                      f'{loop_diag[-1]["overruns"] if loop_diag else "?"}, worst cycle '
                      f'{loop_diag[-1]["max_cycle_time"] if loop_diag else "?"} s; controller '
                      f'{reply.get("timing")}')
            assert ok, (f'trial {k} (E so far {E}): {reply.get("reason")}\n{timing}\n--- '
                        f'controller.log\n{(tmp_path / "controller.log").read_text()[-3000:]}'
                        '\n--- driver.log\n'
                        f'{(tmp_path / "driver.log").read_text()[-3000:]}')
            assert reply['k'] == k
            E.append(reply['E'])
        if drop:
            # no device lost (a snapshot may catch one stale: WARN)
            assert device_level and all(lvl < 2 for lvl in device_level.values()), device_level
            assert all(v['losses'] == '0' for v in device_values.values()), device_values
            stale = {k: v['stale_cycles'] for k, v in device_values.items()}
        else:                                   # all OK
            assert device_level and all(lvl == 0 for lvl in device_level.values()), device_level
    print(f'full stack (emulated hardware, {n} dof, {100 * drop:g} % replies dropped) E(k) =',
          [f'{e:.5f}' for e in E], timing,
          f'; stale cycles {stale}' if drop else '')
    # it learns: issue #11 acceptance 1, E(5) <= 0.7 E(1) for the 3-dof arm (sampled gains with
    # the delay and the servo lag: 0.64-0.68 measured on a healthy 200 Hz loop); 0.8 with
    # dropped replies; the 1-dof shortened task has a higher floor (0.51-0.71 measured): 0.85
    assert E[-1] <= (0.8 if drop else 0.7 if n == 3 else 0.85) * E[0], E
    # decreasing (allowing one plateau)
    assert sum(b < a for a, b in zip(E, E[1:])) >= 3, E
    from soft_ilc_ros.processes import stop_process
    assert stop_process(emulator) == 0
    out = (tmp_path / 'emulator.log').read_text()
    # the driver still had every motor on
    assert f'active devices: {list(ids)}' in out, out
