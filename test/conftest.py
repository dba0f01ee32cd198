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
Shared test configuration.

Every test process talks DDS on loopback only and in its own domain, so parallel runs on one
machine never see each other.  ``ros_domain`` hands each ROS test a fresh domain id as well.
``qbmove_emulator`` (a process) and ``pty_emulator`` (in the test process) serve the firmware
emulator on a pty behind ``tmp_path / 'ttyQB0'``.
"""
import itertools
import os
from pathlib import Path
import subprocess
import sys
import time

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONFIG_DIR = ROOT / 'config'

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('MPLBACKEND', 'Agg')
_BASE_DOMAIN = int(os.environ.get('ROS_DOMAIN_ID', '0') or 0) % 100
os.environ['ROS_DOMAIN_ID'] = str(_BASE_DOMAIN)
_domains = itertools.count(1)


@pytest.fixture
def ros_domain(monkeypatch):
    """Give this test a domain id of its own (1..101), exported to child processes too."""
    domain = (_BASE_DOMAIN + next(_domains)) % 101 + 1
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return domain


@pytest.fixture
def config_dir():
    return CONFIG_DIR


@pytest.fixture
def python_exe():
    return sys.executable


@pytest.fixture
def small_tmpfs(tmp_path):
    """
    Mount a 4 MiB tmpfs (a disk that fills up) for the test; unmount it afterwards.

    Needs root; fails (does not skip) without it unless ``SOFT_ILC_ALLOW_NO_TMPFS=1``.
    """
    mnt = tmp_path / 'tmpfs'
    mnt.mkdir()
    rc = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=4m', 'tmpfs', str(mnt)],
                        capture_output=True, text=True)
    if rc.returncode != 0:
        if os.environ.get('SOFT_ILC_ALLOW_NO_TMPFS') == '1':
            pytest.skip(f'cannot mount a tmpfs ({rc.stderr.strip()}); allowed by '
                        'SOFT_ILC_ALLOW_NO_TMPFS=1')
        pytest.fail(f'cannot mount a tmpfs (needs root): {rc.stderr.strip()}; set '
                    'SOFT_ILC_ALLOW_NO_TMPFS=1 to skip this test explicitly')
    yield mnt
    subprocess.run(['umount', '-l', str(mnt)], check=False)


def _wait_for(pred, timeout, period=0.05):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(period)
    return bool(pred())


@pytest.fixture
def qbmove_emulator(procs, tmp_path):
    """
    Start ``qbmove_emulator`` as its own process on a pty; return (process, link) once it serves.

    Uses the test module's ``procs(name, cmd, preexec_fn)`` fixture (log ``emulator.log``, stopped
    with the other processes) and a raised priority (it stands for hardware); the emulator links
    its pty to ``tmp_path / 'ttyQB0'`` and writes ``emulator.ready`` when it serves.
    """
    from soft_ilc_ros.processes import node_command, raise_priority_preexec

    def start(ids, robot, q0=None, extra=(), min_step=0.002):
        link, ready = tmp_path / 'ttyQB0', tmp_path / 'emulator.ready'
        initial = ['--q0', *map(repr, q0)] if q0 is not None else []
        proc = procs('emulator', node_command('qbmove_emulator', 'soft_ilc_ros.qbmove.emulator')
                     + ['--ids', *map(str, ids), '--robot', robot, *initial, '--min-step',
                        str(min_step), '--link', str(link), '--ready-file', str(ready), *extra],
                     preexec_fn=raise_priority_preexec())
        assert _wait_for(ready.exists, 30.0), (tmp_path / 'emulator.log').read_text()
        return proc, link
    return start


@pytest.fixture
def pty_emulator(tmp_path):
    """
    Serve a :class:`QbmoveEmulator` in this process on a pty; ``start(ids, plant)``.

    Returns (emulator, link) with the link ``str(tmp_path / 'ttyQB0')``; the servers stop at
    teardown (after the fixtures that use them).
    """
    from soft_ilc_ros.qbmove.emulator import QbmoveEmulator, serve_pty
    servers = []

    def start(ids, plant):
        emu = QbmoveEmulator(ids=ids, plant=plant)
        link = str(tmp_path / 'ttyQB0')
        servers.append(serve_pty(emu, link))
        return emu, link
    yield start
    for s in servers:
        s.stop()
