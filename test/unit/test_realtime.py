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
realtime_priority: the parameter, the refusal path, and the loop thread really at SCHED_FIFO.

The real checks run in child processes (a granted request also raises the other threads of the
process, locks its memory and freezes its heap: not something to do to the pytest process).  As
root (CI) the loop thread must be at SCHED_FIFO; without the permission the request must be
refused in one line with normal scheduling -- either way the test asserts what it saw.
"""
import errno
import json
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time

import pytest
from soft_ilc_ros import realtime
from soft_ilc_ros.driver.qbmove_hw import QBMOVE_DRIVER_SCHEMA, QbmoveDriverSettings
from soft_ilc_ros.errors import ConfigError
from soft_ilc_ros.params.schema import (check_value, CONTROLLER_SCHEMA, REALTIME_PRIORITY_MAX,
                                        SIM_DRIVER_SCHEMA)

ROOT = Path(__file__).resolve().parents[2]


def _can_fifo() -> bool:
    """Whether this process may use SCHED_FIFO (asked of the kernel, in a child)."""
    return subprocess.run(['chrt', '-f', '1', 'true'], capture_output=True).returncode == 0


def _spec(schema, name='realtime_priority'):
    return next(s for s in schema if s.name == name)


@pytest.mark.parametrize('schema, default', [(SIM_DRIVER_SCHEMA, 0), (CONTROLLER_SCHEMA, 0),
                                             (QBMOVE_DRIVER_SCHEMA, 0)])
def test_every_loop_node_has_one_read_only_priority_parameter_0_to_99(schema, default):
    spec = _spec(schema)
    assert (spec.type, spec.default, spec.read_only) == ('integer', default, True)
    assert (spec.min, spec.max) == (0, REALTIME_PRIORITY_MAX) == (0, 99)
    assert check_value(spec, 0) == 0 and check_value(spec, 99) == 99
    for bad in (-1, 100):
        with pytest.raises(ConfigError, match=r'realtime_priority: must be in \[0, 99\]'):
            check_value(spec, bad, 'sim_driver.')
    with pytest.raises(ConfigError, match='realtime_priority'):
        check_value(spec, 1.5, strict=True)


def test_qbmove_settings_carry_the_priority_and_refuse_a_bad_one():
    assert QbmoveDriverSettings().realtime_priority == 0
    assert QbmoveDriverSettings.from_params({'realtime_priority': 50}).realtime_priority == 50
    with pytest.raises(ConfigError, match='realtime_priority'):
        QbmoveDriverSettings.from_params({'realtime_priority': 120})


def test_priority_0_changes_nothing(monkeypatch):
    def boom(*args):
        raise AssertionError('sched_setscheduler called for priority 0')
    monkeypatch.setattr(os, 'sched_setscheduler', boom)
    res = realtime.make_realtime(0)
    assert (res.priority, res.requested, res.ok, res.policy) == (0, 0, True, 'SCHED_OTHER')
    assert 'normal scheduling' in res.text()
    with pytest.raises(ValueError, match=r'\[0, 99\]'):
        realtime.make_realtime(100)


def test_eperm_gives_one_warning_line_and_normal_scheduling(monkeypatch):
    calls = []

    def refuse(pid, policy, param):
        calls.append((pid, policy, param.sched_priority))
        raise PermissionError(errno.EPERM, 'Operation not permitted')
    monkeypatch.setattr(os, 'sched_setscheduler', refuse)
    monkeypatch.setattr(realtime, 'lock_memory',
                        lambda: pytest.fail('memory locked although the priority was refused'))
    res = realtime.make_realtime(50)
    assert calls and calls[0][0] == 0 and calls[0][2] == 50        # the calling thread only
    assert calls[0][1] & ~getattr(os, 'SCHED_RESET_ON_FORK', 0) == os.SCHED_FIFO
    assert (res.priority, res.requested, res.ok, res.policy) == (0, 50, False, 'SCHED_OTHER')
    assert 'EPERM' in res.error and 'CAP_SYS_NICE' in res.error
    line = res.text()
    assert '\n' not in line and 'refused' in line and line.endswith('normal scheduling')
    assert res.as_dict()['realtime_priority'] == 0
    assert res.as_dict()['realtime_error'] == res.error


_CHILD = r"""
import json, os, threading
from soft_ilc_ros import realtime
out = {}
def loop():
    out['result'] = realtime.make_realtime(7).as_dict()
    out['tid'] = threading.get_native_id()
    out['policy'] = realtime.thread_policy(out['tid'])
t = threading.Thread(target=loop)
t.start(); t.join()
out['main'] = realtime.thread_policy(threading.get_native_id())
with open('/proc/self/status') as f:
    out['vmlck_kb'] = int(next(l.split()[1] for l in f if l.startswith('VmLck')))
child = threading.Thread(target=lambda: out.update(child=realtime.thread_policy(
    threading.get_native_id())))
child.start(); child.join()
print(json.dumps(out))
"""


def test_loop_thread_is_sched_fifo_and_the_others_are_companions():
    rc = subprocess.run([sys.executable, '-c', _CHILD], capture_output=True, text=True,
                        cwd=str(ROOT), timeout=60)
    assert rc.returncode == 0, rc.stderr
    out = json.loads(rc.stdout)
    reset = getattr(os, 'SCHED_RESET_ON_FORK', 0)
    if _can_fifo():
        assert out['result']['realtime_priority'] == 7 and out['result']['realtime_error'] == ''
        assert out['policy'][0] & ~reset == os.SCHED_FIFO and out['policy'][1] == 7
        # the main thread (a GIL holder) at the companion priority; its new threads at normal
        assert out['main'][0] & ~reset == os.SCHED_FIFO
        assert out['main'][1] == realtime.COMPANION_PRIORITY
        assert out['result']['realtime_companions'] >= 1
        assert out['child'] == [os.SCHED_OTHER, 0]
        assert out['result']['memory_locked'] and out['vmlck_kb'] > 0
    else:
        assert out['result']['realtime_priority'] == 0
        assert 'EPERM' in out['result']['realtime_error']
        assert out['policy'] == [os.SCHED_OTHER, 0]


def test_a_section_restores_the_thread_policy():
    code = ('import json, os\nfrom soft_ilc_ros import realtime\n'
            'with realtime.realtime_section(3, lock=False) as r:\n'
            '    inside = realtime.thread_policy(0)\n'
            'print(json.dumps([r.priority, inside, realtime.thread_policy(0)]))\n')
    rc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                        cwd=str(ROOT), timeout=60)
    assert rc.returncode == 0, rc.stderr
    prio, inside, after = json.loads(rc.stdout)
    assert after == [os.SCHED_OTHER, 0]
    if _can_fifo():
        assert prio == 3 and inside[1] == 3
    else:
        assert prio == 0 and inside == [os.SCHED_OTHER, 0]


def _threads(pid: int) -> list:
    out = []
    for tid in os.listdir(f'/proc/{pid}/task'):
        try:
            out.append(realtime.thread_policy(int(tid)))
        except OSError:
            pass
    return out


def _no_cap_sys_nice() -> list:
    """Prefix that runs a command without CAP_SYS_NICE (as root: ``setpriv``), or []."""
    if os.geteuid() == 0 and shutil.which('setpriv'):
        return ['setpriv', '--bounding-set', '-sys_nice']
    return []


@pytest.mark.parametrize('permitted', [True, False], ids=['as_is', 'without_cap_sys_nice'])
def test_sim_driver_loop_thread_runs_at_the_parameter_priority(ros_domain, tmp_path, permitted):
    log = tmp_path / 'sim_driver.log'
    prefix = [] if permitted else _no_cap_sys_nice()
    with open(log, 'w') as f:
        proc = subprocess.Popen(
            [*prefix, sys.executable, '-u', '-m', 'soft_ilc_ros.nodes.sim_driver_node',
             '--ros-args', '-p', 'joints:=[qbmove1]', '-p', 'rate:=100.0',
             '-p', 'realtime_priority:=11'],
            cwd=str(ROOT), stdout=f, stderr=subprocess.STDOUT)
    try:
        reset = getattr(os, 'SCHED_RESET_ON_FORK', 0)
        want = 11 if _can_fifo() and permitted else 0
        end = time.monotonic() + 30.0
        while time.monotonic() < end and proc.poll() is None:
            if want and any(p[1] == want for p in _threads(proc.pid)) \
                    and 'memory locked' in log.read_text():
                break
            if not want and 'refused' in log.read_text():
                break
            time.sleep(0.1)
        assert proc.poll() is None, log.read_text()
        threads = _threads(proc.pid)
        if want:
            loops = [p for p in threads if p[1] == want]
            assert len(loops) == 1 and loops[0][0] & ~reset == os.SCHED_FIFO, threads
            assert 'sim_driver_loop: SCHED_FIFO priority 11, memory locked' in log.read_text()
        else:
            assert all(p == (os.SCHED_OTHER, 0) for p in threads), threads
            warned = [line for line in log.read_text().splitlines()
                      if 'realtime_priority 11 refused' in line]
            assert len(warned) == 1 and '[WARN]' in warned[0], log.read_text()
            assert 'EPERM' in warned[0] and warned[0].endswith('normal scheduling')
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
