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

"""qbmove hardware logic without ROS: settings, loop, held mode, recovery (in-memory emulator)."""
import math
import time

import pytest

from soft_ilc_ros.driver.qbmove_hw import (QBMOVE_DRIVER_SCHEMA, QbmoveDriverSettings,
                                           QbmoveHardware)
from soft_ilc_ros.errors import ConfigError, StateError
from soft_ilc_ros.model.spring import QbmoveSpring
from soft_ilc_ros.qbmove.emulator import fake_link, FirstOrderPlant, QbmoveEmulator, serve_can
from soft_ilc_ros.qbmove.units import rad_per_tick, rad_to_ticks


def wait_for(pred, timeout=3.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return bool(pred())


@pytest.mark.parametrize('kw, words', [
    ({'device_ids': ()}, ['device_ids', 'at least one']),
    ({'device_ids': (1, 1)}, ['device_ids', 'unique']),
    ({'device_ids': (0,)}, ['device_ids', '[1, 127]', '0']),
    ({'device_ids': (1.5,)}, ['device_ids', 'integer']),
    ({'device_ids': (1, 2), 'device_names': ('a',)}, ['device_names', '2 names']),
    ({'device_ids': (1, 2), 'device_names': ('a', 'a')}, ['device_names', 'unique']),
    ({'device_names': ('has space',)}, ['without spaces']),
    ({'transport': 'usb'}, ['transport', 'one of serial|can', "'usb'"]),
    ({'baud_rate': 115200}, ['baud_rate', '2000000', '460800', '115200']),
    ({'rate': 0.0}, ['rate', '[1.0, 1000.0]', '0.0']),
    ({'rate': math.nan}, ['rate']),
    ({'timeout': 0.0}, ['timeout', '[0.001, 1.0]']),
    ({'max_repeats': -1}, ['max_repeats', '[0, 10]']),
    ({'firmware_watchdog': 6.0}, ['firmware_watchdog', '[0.0, 5.0]', '6.0']),
    ({'command_timeout': -1.0}, ['command_timeout']),
    ({'recovery_interval': 1.0, 'recovery_interval_max': 0.5},
     ['recovery_interval_max', '>= recovery_interval']),
    ({'recovery_interval': 0.001}, ['recovery_interval', '[0.01, 60.0]']),
    ({'use_ack': 'yes'}, ['use_ack', 'bool (true/false)', "'yes'"]),
    ({'currents_every': 0}, ['currents_every', '[1, 1000]']),
])
def test_settings_reject_bad_values_with_clear_messages(kw, words):
    with pytest.raises(ConfigError) as info:
        QbmoveDriverSettings(**kw)
    for w in words:
        assert w in str(info.value), str(info.value)


def test_settings_defaults_names_and_unknown_parameters():
    s = QbmoveDriverSettings.from_params({'device_ids': [3, 5], 'device_names': []})
    assert s.device_names == ('qbmove3', 'qbmove5')
    s = QbmoveDriverSettings.from_params({'device_ids': [3, 5], 'device_names': ['', 'wrist']})
    assert s.device_names == ('qbmove3', 'wrist')
    with pytest.raises(ConfigError, match='unknown parameter.*rate_hz'):
        QbmoveDriverSettings.from_params({'rate_hz': 100.0})
    names = {p.name for p in QBMOVE_DRIVER_SCHEMA}
    for required in ('serial_port', 'baud_rate', 'transport', 'can_interface', 'can_channel',
                     'device_ids', 'device_names', 'rate', 'max_repeats', 'timeout',
                     'command_timeout', 'use_ack', 'firmware_watchdog', 'autostart'):
        assert required in names
    assert QbmoveDriverSettings().rate == 200.0


@pytest.fixture
def rig():
    emu = QbmoveEmulator(ids=(1, 2), plant=FirstOrderPlant(2))
    links = []

    def factory(settings):
        t = fake_link(emu)
        links.append(t)
        return t
    settings = QbmoveDriverSettings(device_ids=(1, 2), rate=200.0, timeout=0.01,
                                    recovery_interval=0.02, recovery_interval_max=0.05,
                                    command_timeout=0.0, firmware_watchdog=1.0)
    hw = QbmoveHardware(settings, transport_factory=factory)
    yield emu, hw, links
    hw.close()


def test_configure_activate_command_and_close(rig):
    emu, hw, _ = rig
    emu.device(2).params.position_limits = (-8000, 9000, -7000, 8000)
    emu.place(1, 0.2, 0.1, 0.15)
    with pytest.raises(StateError):
        hw.activate()
    hw.configure()
    assert hw.devices[1].limits == ((-8000 * rad_per_tick(1), 9000 * rad_per_tick(1)),
                                    (-7000 * rad_per_tick(1), 8000 * rad_per_tick(1)))
    assert hw.core.gate.position_limits[1].tolist() == pytest.approx([-7000 * rad_per_tick(1),
                                                                      8000 * rad_per_tick(1)])
    samples = []
    hw.activate(samples.append)
    assert emu.device(1).active and emu.device(2).active
    assert emu.device(1).watchdog == 50                       # 1 s in units of 2 cs
    assert wait_for(lambda: len(samples) > 5)
    smp = samples[-1]
    assert smp.names == ['qbmove1_shaft_joint', 'qbmove1_motor_1_joint', 'qbmove1_motor_2_joint',
                         'qbmove2_shaft_joint', 'qbmove2_motor_1_joint', 'qbmove2_motor_2_joint']
    # no command yet: the devices hold the motor positions they had at activation (no jump)
    assert emu.device(1).inputs == emu.measurement_ticks(1)[:2]
    # within half a count of the 12-bit encoders the references start from (4 ticks at res 1)
    assert abs(emu.device(1).inputs[0] - rad_to_ticks(0.2)) <= 4
    assert abs(emu.device(1).inputs[1] - rad_to_ticks(0.1)) <= 4
    q, th1, th2 = smp.position[:3]
    assert smp.effort[0] == pytest.approx(float(QbmoveSpring().torque(q - (th1 + th2) / 2,
                                                                      (th1 - th2) / 2)))
    out = hw.command(['qbmove2_shaft_joint', 'qbmove2_stiffness_virtual_joint'], [0.1, 0.05])
    assert out.ok
    assert wait_for(lambda: emu.device(2).inputs == (rad_to_ticks(0.15), rad_to_ticks(0.05)))
    assert not hw.command(['qbmove2_stiffness_virtual_joint'], [1.0]).ok       # d > d_max
    stats = hw.loop_stats()
    assert stats['running'] and stats['cycles'] > 0
    hw.close()
    assert not emu.device(1).active and not emu.device(2).active
    assert hw.bus is None and hw.devices == []
    hw.close()                                                # idempotent


def test_currents_every_n_cycles_saves_round_trips():
    """Use currents_every = 4: GET_MEASUREMENTS each cycle, GET_CURRENTS every 4th; all out."""
    emu = QbmoveEmulator(ids=(1,), plant=FirstOrderPlant(1))
    hw = QbmoveHardware(QbmoveDriverSettings(device_ids=(1,), rate=200.0, timeout=0.01,
                                             command_timeout=0.0, currents_every=4),
                        transport_factory=lambda settings: fake_link(emu))
    try:
        hw.configure()
        samples = []
        n_meas, n_cur = emu.device(1).commands.get(132, 0), emu.device(1).commands.get(133, 0)
        hw.activate(samples.append)
        assert wait_for(lambda: len(samples) >= 40)
        hw.deactivate()
        meas = emu.device(1).commands.get(132, 0) - n_meas
        cur = emu.device(1).commands.get(133, 0) - n_cur
        assert meas >= 40 and cur == pytest.approx(meas / 4, abs=1.5), (meas, cur)
        assert all(len(s.effort) == 3 and all(math.isfinite(x) for x in s.effort) for s in samples)
    finally:
        hw.close()


def test_lost_device_holds_others_and_recovers(rig):
    emu, hw, _ = rig
    hw.configure()
    hw.activate()
    hw.command(['qbmove1_shaft_joint'], [0.3])
    assert wait_for(lambda: emu.device(1).inputs == (rad_to_ticks(0.3),) * 2)
    emu.vanish(2)
    assert wait_for(lambda: hw.health[1].state == 'lost')
    levels = {d.name: d.level for d in hw.diagnostics()}
    assert levels['qbmove_driver: qbmove2'] == 2 and levels['qbmove_driver: loop'] == 2
    hw.command(['qbmove1_shaft_joint'], [-0.3])
    time.sleep(0.1)
    assert emu.device(1).inputs == (rad_to_ticks(0.3),) * 2          # held
    emu.restore(2)
    assert wait_for(lambda: hw.health[1].state == 'ok')
    assert hw.health[1].recoveries == 1 and emu.device(2).active
    time.sleep(0.05)
    # still held: the old command is stale
    assert emu.device(1).inputs == (rad_to_ticks(0.3),) * 2
    hw.command(['qbmove1_shaft_joint'], [-0.3])                      # a new command moves it again
    assert wait_for(lambda: emu.device(1).inputs == (rad_to_ticks(-0.3),) * 2)
    assert hw.counters(2)['timeouts'] >= 1


def test_port_loss_reopens_and_keeps_counters(rig):
    emu, hw, links = rig
    hw.configure()
    hw.activate()
    emu.vanish(1)
    assert wait_for(lambda: hw.counters(1)['timeouts'] >= 1)
    emu.restore(1)
    assert wait_for(lambda: hw.health[0].state == 'ok')
    before = hw.counters(1)['timeouts']
    links[-1].close()                                                # link broken under the loop
    assert wait_for(lambda: hw.port_losses == 1)
    assert wait_for(lambda: hw.port_reopens >= 1 and all(h.state == 'ok' for h in hw.health))
    # accumulated over the reopening
    assert hw.counters(1)['timeouts'] >= before
    assert hw.fatal is None and hw.active


def test_can_transport_through_python_can_virtual_bus():
    emu = QbmoveEmulator(ids=(4,), plant=FirstOrderPlant(1))
    server = serve_can(emu, interface='virtual', channel='test_qbmove_hw')
    hw = QbmoveHardware(QbmoveDriverSettings(transport='can', can_interface='virtual',
                                             can_channel='test_qbmove_hw', device_ids=(4,),
                                             timeout=0.02, command_timeout=0.0))
    try:
        hw.configure()
        hw.activate()
        assert emu.device(4).active
        assert hw.command(['qbmove4_shaft_joint'], [0.25]).ok
        assert wait_for(lambda: emu.device(4).inputs == (rad_to_ticks(0.25),) * 2)
        assert hw.info()['port'] == 'virtual:test_qbmove_hw'
    finally:
        hw.close()
        server.stop()
    assert not emu.device(4).active


def test_lost_replies_cost_a_slot_the_device_stays_with_its_last_sample():
    """A silent device: published stale, cycles keep their pace, lost after lost_after cycles."""
    emu = QbmoveEmulator(ids=(1, 2), plant=FirstOrderPlant(2))
    hw = QbmoveHardware(QbmoveDriverSettings(device_ids=(1, 2), rate=100.0, timeout=0.5,
                                             command_timeout=0.0, lost_after=1000),
                        transport_factory=lambda settings: fake_link(emu))
    samples = []
    try:
        hw.configure()
        hw.activate(samples.append)
        assert wait_for(lambda: len(samples) > 5)
        emu.vanish(2)
        assert wait_for(lambda: hw.health[1].failed_cycles > 10)
        c0, t0 = hw.cycles, time.monotonic()
        time.sleep(0.5)
        rate = (hw.cycles - c0) / (time.monotonic() - t0)
        # loose: a 0.5 s reply timeout with 3 attempts would allow < 1 cycle per second
        assert rate > 20.0, rate
        smp = samples[-1]
        assert smp.stale == ['qbmove2'] and 'qbmove2_shaft_joint' in smp.names
        assert hw.health[1].state == 'ok' and hw.health[0].failed_cycles == 0
        diag = {d.name: d for d in hw.diagnostics()}
        assert diag['qbmove_driver: qbmove2'].level == 1
        assert 'stale' in diag['qbmove_driver: qbmove2'].message
        assert diag['qbmove_driver: qbmove2'].values['stale'] == 'True'
        assert diag['qbmove_driver: qbmove1'].level == 0
        assert hw.counters(2)['retries'] == 0 and hw.counters(2)['timeouts'] > 10
        emu.restore(2)
        assert wait_for(lambda: samples[-1].stale == [] and hw.health[1].failed_cycles == 0)
        assert hw.diagnostics(prefix='/ns/drv')[2].name == '/ns/drv: qbmove2'
    finally:
        hw.close()
    hw = QbmoveHardware(QbmoveDriverSettings(device_ids=(1, 2), rate=100.0, timeout=0.5,
                                             command_timeout=0.0, lost_after=5,
                                             recovery_interval=10.0, recovery_interval_max=10.0),
                        transport_factory=lambda settings: fake_link(emu))
    try:
        hw.configure()
        hw.activate()
        emu.vanish(2)
        assert wait_for(lambda: hw.health[1].state == 'lost')
        assert hw.health[1].failed_cycles == 5
    finally:
        emu.restore(2)
        hw.close()


def test_firmware_watchdog_motors_off_found_reported_and_reactivated():
    """The firmware switches the motors off after a silence; the driver finds and re-arms them."""
    emu = QbmoveEmulator(ids=(1, 2), plant=FirstOrderPlant(2), watchdog_action='off')
    hw = QbmoveHardware(QbmoveDriverSettings(device_ids=(1, 2), rate=100.0, timeout=0.01,
                                             command_timeout=0.0, firmware_watchdog=0.1,
                                             recovery_interval=0.02, recovery_interval_max=0.05),
                        transport_factory=lambda settings: fake_link(emu))
    try:
        hw.configure()
        hw.activate()
        assert emu.device(1).watchdog == 5                          # 0.1 s in units of 2 cs
        assert hw.command(['qbmove1_shaft_joint'], [0.3]).ok
        assert wait_for(lambda: emu.device(1).inputs == (rad_to_ticks(0.3),) * 2)
        with hw.bus.lock:                        # the host stalls: no frame for 0.3 s
            time.sleep(0.3)
        # the firmware switched the motors off; the driver reports it and re-activates them
        assert wait_for(lambda: all(h.motors_found_off >= 1 for h in hw.health))
        assert wait_for(lambda: emu.device(1).active and emu.device(2).active
                        and all(h.state == 'ok' for h in hw.health))
        assert all(h.recoveries >= 1 for h in hw.health)
        values = {d.name: d.values for d in hw.diagnostics()}
        assert int(values['qbmove_driver: qbmove1']['motors_found_off']) >= 1
        assert emu.device(1).watchdog == 5                          # re-armed
        # re-activated where it is, holding until the next command
        m1, m2, _ = emu.measurement_ticks(1)
        assert abs(emu.device(1).inputs[0] - m1) <= 1 and abs(emu.device(1).inputs[1] - m2) <= 1
        assert hw.command(['qbmove1_shaft_joint'], [-0.2]).ok
        assert wait_for(lambda: emu.device(1).inputs == (rad_to_ticks(-0.2),) * 2)
        assert hw.fatal is None
    finally:
        hw.close()


def test_set_motors_off_keeps_reading_refuses_commands_and_on_holds_in_place(rig):
    """~/set_motors: limp while the loop reads on; back on where the hand left the joint."""
    emu, hw, _ = rig
    with pytest.raises(StateError, match='not active'):
        hw.set_motors(False)
    hw.configure()
    samples = []
    hw.activate(samples.append)
    assert hw.command(['qbmove1_shaft_joint'], [0.2]).ok
    assert wait_for(lambda: emu.device(1).inputs == (rad_to_ticks(0.2),) * 2)
    assert 'motors off on 2 device(s)' in hw.set_motors(False)
    assert not emu.device(1).active and not emu.device(2).active
    assert hw.set_motors(False) == 'motors already off'
    n0, inputs0 = len(samples), emu.device(1).inputs
    # a person moves the unpowered joint: the driver reports it, writes nothing, and the
    # activation check (every 0.25 s per device) does not take the motors off for a fault
    emu.place(1, 0.5, 0.4, 0.45)
    time.sleep(3 * 0.25 * 2)
    assert len(samples) > n0 + 100
    q, th1, th2 = samples[-1].position[:3]
    assert th1 == pytest.approx(0.5, abs=2e-3) and th2 == pytest.approx(0.4, abs=2e-3)
    assert emu.device(1).inputs == inputs0            # no reference written while off
    assert all(h.motors_found_off == 0 and h.state == 'ok' for h in hw.health)
    out = hw.command(['qbmove1_shaft_joint'], [0.0])
    assert not out.ok and 'motors off' in out.reason and 'set_motors true' in out.reason
    loop = hw.diagnostics()[0]
    assert loop.level == 1 and 'motors off on request' in loop.message
    assert loop.values['motors_on'] == 'False' and loop.values['active'] == 'True'
    # on again: activation path, holding the present motor positions (no jump to 0.2 rad)
    assert 'holding the present motor positions' in hw.set_motors(True)
    assert emu.device(1).active and emu.device(2).active
    m1, m2, _ = emu.measurement_ticks(1)
    assert wait_for(lambda: abs(emu.device(1).inputs[0] - m1) <= 4
                    and abs(emu.device(1).inputs[1] - m2) <= 4)
    assert hw.diagnostics()[0].values['motors_on'] == 'True'
    assert hw.command(['qbmove1_shaft_joint'], [-0.1]).ok
    assert wait_for(lambda: emu.device(1).inputs == (rad_to_ticks(-0.1),) * 2)
    assert hw.fatal is None
