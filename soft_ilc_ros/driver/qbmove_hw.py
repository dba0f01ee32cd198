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
qbmove hardware driver logic (no rclpy): settings, the real-time loop, fault handling, recovery.

The ROS node :mod:`soft_ilc_ros.nodes.qbmove_driver_node` maps its lifecycle transitions onto
:class:`QbmoveHardware` and converts messages; everything that decides lives here.

Lifecycle mapping
-----------------
* :meth:`QbmoveHardware.configure` -- open the port, PING every device, read resolutions and
  position limits (GET_PARAM_LIST) and the max stiffness (GET_INFO);
* :meth:`QbmoveHardware.activate` -- motors on (verified with GET_ACTIVATE), optional firmware
  watchdog, start the loop thread;
* :meth:`QbmoveHardware.deactivate` -- stop the loop, motors off (verified, best effort);
* :meth:`QbmoveHardware.close` -- motors off if still on, port closed.  Idempotent.

Motors off while active (``limp``)
----------------------------------
:meth:`QbmoveHardware.set_motors` (the node's ``~/set_motors``, std_srvs/SetBool) switches the
motors off on every device while the loop keeps reading and publishing (teaching by hand with the
motors unpowered, ``soft-ilc teach --mode off``): no references are written, commands are refused
as a whole (``motors off``), the activation check does not treat the motors found off as a fault,
a device recovered meanwhile is switched off again, and the loop status says so (WARN).  Switching
them on again goes through the activation path: ACTIVATE verified, watchdog re-armed, each device
holding its present motor positions until the next command (no jump).

Loop: one deadline-based bus cycle per period
---------------------------------------------
A dedicated thread runs at ``rate`` Hz on absolute deadlines of the monotonic clock; a cycle that
starts late runs at once (the schedule is kept), while more than ``MAX_LATE_PERIODS`` periods
behind the missed deadlines are dropped and counted as overruns.  Each cycle has a budget: its
read phase must end ``READ_BUDGET`` periods after the cycle started
(:meth:`~soft_ilc_ros.qbmove.bus.QbmoveBus.cycle_budget`).  Within it every healthy device is
read (GET_MEASUREMENTS; GET_CURRENTS every ``currents_every`` cycles), one attempt per request
with a timeout of at most its share of the time left, so a missing or corrupted reply costs its
own slot, never a full ``timeout`` plus retries.  A device whose measurement failed gets one
retry in the same cycle while the budget lasts; otherwise it keeps its last sample (published
again, marked *stale* in the diagnostics) and is read again in the next cycle.  Then the sample
is published (stamped with the mid-point of the read phase) and every healthy device's motor
references are written (SET_INPUTS, or SET_INPUTS_ACK with ``use_ack``).  The one lock per port
lives in the bus layer (:class:`~soft_ilc_ros.qbmove.bus.QbmoveBus`), so get_info and the loop
never interleave frames.

Hold
----
Before its first command, after activation or recovery, and on a command timeout a device holds
its motor-side equilibrium r = (theta1 + theta2) / 2 as measured
(:func:`~soft_ilc_ros.driver.core.hold_position`): the motors stay where they are, so a joint
deflected by gravity or a contact does not move.

Faults and recovery (automatic)
-------------------------------
* ``lost_after`` consecutive cycles without a fresh measurement declare a device LOST
  (diagnostics ERROR, log).
* While any device is LOST every healthy device is held: its motors keep the last references that
  were sent (no new motion), commands are accepted by the gate but not applied.
* A LOST device is probed with one short PING, with exponential backoff from
  ``recovery_interval`` up to ``recovery_interval_max``.  When it answers it is re-activated
  (ACTIVATE verified with GET_ACTIVATE -- the firmware resets its references to the current motor
  positions), its velocity estimate is reset and it rejoins the loop.
* If the port itself breaks (USB adapter unplugged: read/write raise
  :class:`~soft_ilc_ros.qbmove.errors.QbmoveConnectionError`) every device is LOST and the port is
  closed; the loop keeps running (publishing nothing) and tries to reopen the port with the same
  backoff; after reopening, every device goes through the probe + re-activation above.
* After a recovery, and after activation, each device holds its present motor positions until
  the first command that arrives afterwards (no jump to a stale command).

Firmware watchdog and a host that dies
--------------------------------------
With ``firmware_watchdog`` = T > 0 the firmware switches its motors OFF when no frame has
reached it for T seconds (qbmove firmware ``main.c``).  When the host dies (process killed,
machine hung, cable pulled) the user sees the arm go **limp** T seconds later: unpowered motors
hold no position, so a joint loaded by gravity falls.  With ``firmware_watchdog`` = 0 the motors
stay on at the last references: the arm stays stiff where it was last commanded.  A host that
only stalls longer than T (and comes back) finds motors off that it expects on: the loop reads
one device's GET_ACTIVATE every ``ACTIVATION_CHECK_PERIOD`` / n_devices seconds and, on finding
the motors off, reports it (log error, ``motors_found_off`` in the device's diagnostics) and puts
the device through the recovery above: re-activated at its present position (no jump), the
watchdog re-armed, the others held meanwhile, then holding until the next command.

Counters (retries, timeouts, lost/corrupted replies, skipped requests) come from the bus and are
accumulated over port re-openings.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
import json
import logging
import math
import threading
import time
from typing import Callable, Sequence

import numpy as np

from soft_ilc_ros.errors import ConfigError, StateError
from soft_ilc_ros.model.spring import QbmoveSpring
from soft_ilc_ros.params.schema import (check_value, driver_executor_spec, ParamSpec,
                                        realtime_priority_spec)
from soft_ilc_ros.qbmove.bus import DeviceCounters, QbmoveBus
from soft_ilc_ros.qbmove.device import QbmoveDevice
from soft_ilc_ros.qbmove.errors import QbmoveConnectionError, QbmoveError
from soft_ilc_ros.qbmove.links import open_transport
from soft_ilc_ros.qbmove.units import ma_to_a
from soft_ilc_ros.realtime import make_realtime, RealtimeResult

from .core import CommandOutcome, default_device_name, DriverCore, hold_position, joint_names

_log = logging.getLogger(__name__)
#: what a broken link raises (the transports wrap OSError / termios.error / SerialException)
PORT_ERRORS = (QbmoveConnectionError,)

BAUD_RATES = (2_000_000, 460_800)
TRANSPORTS = ('serial', 'can')
WATCHDOG_MAX_S = 5.0           # firmware: 250 units of 2 cs
#: s per attempt while configuring (GET_PARAM_LIST / GET_INFO are long replies)
CONFIGURE_TIMEOUT = 0.5
#: s per attempt while switching the motors on (qbrobotics' API default)
ACTIVATE_TIMEOUT = 0.2
#: End of a cycle's read phase, in periods after the cycle started.
READ_BUDGET = 0.8
#: End of a cycle's acknowledged writes (``use_ack``), in periods after the cycle started.
WRITE_BUDGET = 0.95
#: A cycle starting later than this many periods after its deadline drops the missed ones.
MAX_LATE_PERIODS = 5
#: Every device's activation state (GET_ACTIVATE) is read once per this many seconds.
ACTIVATION_CHECK_PERIOD = 0.25
#: Prefix of the diagnostics status names when the caller gives none.
DEFAULT_DIAG_PREFIX = 'qbmove_driver'

#: SCHED_FIFO priority of the bus loop by default: 0 (normal scheduling; opt-in, e.g. 50 as
#: ros2_control's ``thread_priority`` in config/hardware/qbmove_hardware.yaml).  A granted
#: priority makes the whole process real time (the loop at N, every other thread at 1: see
#: soft_ilc_ros.realtime); several such processes on a shared machine reached the kernel's
#: real-time throttling (95 % of a CPU), which stopped every real-time thread for ~50 ms each
#: second -- a default for a robot PC, not for a test or development machine.
DEFAULT_REALTIME_PRIORITY = 0

#: Parameters of the qbmove_driver node; :class:`QbmoveDriverSettings` validates with them.
QBMOVE_DRIVER_SCHEMA: tuple[ParamSpec, ...] = (
    ParamSpec('transport', 'string', 'serial',
              "Link to the devices: 'serial' (RS-485 via USB) or 'can'", choices=TRANSPORTS),
    ParamSpec('serial_port', 'string', '/dev/ttyUSB0', 'Serial device path (or pty / symlink)'),
    ParamSpec('baud_rate', 'integer', 2_000_000, 'Serial baud rate: 2000000 or 460800',
              choices=BAUD_RATES),
    ParamSpec('can_interface', 'string', 'socketcan',
              "python-can interface, e.g. 'socketcan', 'virtual'"),
    ParamSpec('can_channel', 'string', 'can0', 'python-can channel'),
    ParamSpec('device_ids', 'integer_array', [1], 'qbmove IDs on the chain (unique)',
              min=1, max=127),
    ParamSpec('device_names', 'string_array', None,
              "Joint-name prefixes per device ('' entries or unset -> qbmove<ID>)",
              optional=True),
    ParamSpec('rate', 'double', 200.0, 'Loop rate in Hz (read all, then write all)',
              min=1.0, max=1000.0),
    ParamSpec('currents_every', 'integer', 1,
              'Read the motor currents (GET_CURRENTS, one more round trip per device) every N-th '
              'cycle; in between the last currents are published (1 = every cycle)',
              min=1, max=1000),
    ParamSpec('max_repeats', 'integer', 2,
              'Extra attempts per request outside the loop (configure, activate); in the loop a '
              'failed request is retried in the cycle budget or the next cycle', min=0, max=10),
    ParamSpec('timeout', 'double', 0.01,
              'Seconds to wait for one reply attempt (in the loop: at most, the slot of the '
              'cycle budget can be shorter)', min=0.001, max=1.0),
    ParamSpec('command_timeout', 'double', 0.5,
              'Seconds without command after which a device holds its motor-side equilibrium '
              '(theta1 + theta2) / 2 (0 = never)', min=0.0, max=3600.0),
    ParamSpec('use_ack', 'bool', False, 'Send references with SET_INPUTS_ACK (firmware >= 6.2)'),
    ParamSpec('firmware_watchdog', 'double', 0.0,
              'Firmware watchdog in s (0 = off): the firmware switches the motors OFF after this '
              'long without a frame, so a dead host leaves a limp arm; the driver re-activates '
              'motors it finds off', min=0.0, max=WATCHDOG_MAX_S),
    ParamSpec('autostart', 'bool', False, 'Configure and activate on start-up'),
    ParamSpec('lost_after', 'integer', 20,
              'Consecutive cycles without a fresh measurement (its last sample is published '
              'meanwhile, marked stale) before a device is declared lost (20 = 0.1 s at 200 Hz)',
              min=1, max=1000),
    ParamSpec('recovery_interval', 'double', 0.2,
              'First retry delay (s) of automatic recovery', min=0.01, max=60.0),
    ParamSpec('recovery_interval_max', 'double', 2.0,
              'Largest retry delay (s) of the recovery backoff (>= recovery_interval)',
              min=0.01, max=600.0),
    realtime_priority_spec(DEFAULT_REALTIME_PRIORITY, 'bus loop thread'),
    driver_executor_spec(),
)
_SPECS = {spec.name: spec for spec in QBMOVE_DRIVER_SCHEMA}


@dataclass(frozen=True)
class QbmoveDriverSettings:
    """
    Validated parameters of the qbmove driver.

    Every field is checked against its :data:`QBMOVE_DRIVER_SCHEMA` entry (type, range,
    choices), then the checks across fields: unique device IDs, one name per device,
    ``serial_port`` given for the serial transport, ``recovery_interval_max >=
    recovery_interval``.  Unset ``device_names`` (or ``''`` entries) become ``qbmove<ID>``.
    """

    device_ids: tuple = (1,)
    device_names: tuple = ()
    transport: str = 'serial'
    serial_port: str = '/dev/ttyUSB0'
    baud_rate: int = 2_000_000
    can_interface: str = 'socketcan'
    can_channel: str = 'can0'
    rate: float = 200.0
    max_repeats: int = 2
    timeout: float = 0.01
    command_timeout: float = 0.5
    use_ack: bool = False
    firmware_watchdog: float = 0.0
    currents_every: int = 1
    autostart: bool = False
    lost_after: int = 20
    recovery_interval: float = 0.2
    recovery_interval_max: float = 2.0
    realtime_priority: int = DEFAULT_REALTIME_PRIORITY
    executor: str = 'single_threaded'

    def __post_init__(self):
        set_ = object.__setattr__
        if not len(self.device_ids):
            raise ConfigError('device_ids: at least one device ID in [1, 127] is required, got []')
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, (tuple, list, np.ndarray)):
                value = list(value)
                if not value:           # device_names unset
                    set_(self, f.name, ())
                    continue
            value = check_value(_SPECS[f.name], value)
            set_(self, f.name, tuple(value) if isinstance(value, list) else value)
        ids = self.device_ids
        if len(set(ids)) != len(ids):
            raise ConfigError(f'device_ids: IDs must be unique, got {list(ids)}')
        names = self.device_names
        if names in ((), ('',)):
            names = ('',) * len(ids)
        if len(names) != len(ids):
            raise ConfigError(f'device_names: expected {len(ids)} names (one per device_ids '
                              f'entry) or [], got {list(names)}')
        names = tuple(n if n else default_device_name(i) for n, i in zip(names, ids))
        for n in names:
            joint_names(n)          # raises ConfigError on spaces / empty
        if len(set(names)) != len(names):
            raise ConfigError(f'device_names: names must be unique, got {list(names)}')
        set_(self, 'device_names', names)
        if self.transport == 'serial' and not self.serial_port:
            raise ConfigError("serial_port: required with transport 'serial', got ''")
        if self.recovery_interval_max < self.recovery_interval:
            raise ConfigError(f'recovery_interval_max: must be >= recovery_interval = '
                              f'{self.recovery_interval!r}, got {self.recovery_interval_max!r}')

    @classmethod
    def from_params(cls, params: dict) -> 'QbmoveDriverSettings':
        """Build from a flat ``{name: value}`` dict (ROS parameters); reject unknown names."""
        unknown = sorted(set(params) - set(_SPECS))
        if unknown:
            raise ConfigError(f'qbmove_driver: unknown parameter(s) {unknown}; '
                              f'known: {sorted(_SPECS)}')
        kw = dict(params)
        for k in ('device_ids', 'device_names'):
            if k in kw:
                kw[k] = tuple(kw[k])
        return cls(**kw)

    @property
    def port_name(self) -> str:
        """Name of the link: the serial port path or ``interface:channel``."""
        if self.transport == 'serial':
            return self.serial_port
        return f'{self.can_interface}:{self.can_channel}'


# ------------------------------------------------------------------------------------ health
OK, LOST = 'ok', 'lost'


@dataclass
class DeviceHealth:
    """Fault bookkeeping of one device."""

    name: str
    device_id: int
    state: str = OK
    failed_cycles: int = 0          # consecutive cycles without a fresh measurement
    failed_cycles_total: int = 0    # = stale cycles (the last sample was published again)
    cycles_ok: int = 0
    losses: int = 0
    recoveries: int = 0
    motors_found_off: int = 0
    last_error: str = ''
    lost_since: float | None = None
    next_probe: float = 0.0
    backoff: float = 0.0
    last_warning: float = -math.inf


@dataclass
class Sample:
    """
    One cycle's measurements (joint order as published).

    Devices not measured in this cycle appear with their last sample and are listed in
    ``stale``; a device never measured since (re)activation is left out.
    """

    stamp: float                    # monotonic s (mid-point of the read phase)
    names: list = field(default_factory=list)
    position: list = field(default_factory=list)
    velocity: list = field(default_factory=list)
    effort: list = field(default_factory=list)
    stale: list = field(default_factory=list)


@dataclass
class DiagStatus:
    """Diagnostics of one item (level 0 OK, 1 WARN, 2 ERROR), values as strings."""

    name: str
    level: int
    message: str
    hardware_id: str = ''
    values: dict = field(default_factory=dict)


class QbmoveHardware:
    """
    The qbmove devices of one port, driven in a loop thread.

    Parameters
    ----------
    settings : QbmoveDriverSettings
    spring : ElasticTransmission, optional
        Model of the elastic transmission for the published effort (default
        :class:`QbmoveSpring`).
    transport_factory : callable, optional
        ``f(settings) -> Transport``; default opens ``settings.transport`` with
        :func:`~soft_ilc_ros.qbmove.links.open_transport`.
    logger : object with ``info/warning/error`` methods, optional
    clock : callable, optional
        Monotonic clock (s).

    """

    def __init__(self, settings: QbmoveDriverSettings, spring=None, transport_factory=None,
                 logger=None, clock=time.monotonic):
        self.settings = settings
        self.spring = spring if spring is not None else QbmoveSpring()
        self._factory = transport_factory or self._open_transport
        self.log = logger or _log
        self.clock = clock
        self.devices: list[QbmoveDevice] = []
        self.health = [DeviceHealth(n, i)
                       for n, i in zip(settings.device_names, settings.device_ids)]
        self.core: DriverCore | None = None
        self.bus: QbmoveBus | None = None
        self.port_ok = False
        self.port_losses = 0
        self.port_reopens = 0
        self.active = False
        #: motors switched off on request while the loop runs (:meth:`set_motors`)
        self.limp = False
        self.fatal: BaseException | None = None
        self._cmd_lock = threading.Lock()      # core + hold state (command callback vs loop)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        #: what ``realtime_priority`` obtained for the loop thread (set by the thread itself)
        self.realtime: RealtimeResult | None = None
        self._publish: Callable[[Sample], None] | None = None
        n = len(settings.device_ids)
        self._hold = np.ones(n, dtype=bool)    # hold present motor refs until a new command
        self._hold_rd = np.zeros((n, 2))       # (r, d) held while _hold / held mode
        self._sent_rd = np.full((n, 2), np.nan)
        self._currents: list = [None] * n      # last (i1, i2) A read per device
        self._measured = np.zeros(n, dtype=bool)   # a sample since the last (re)activation
        self._counter_base = {i: DeviceCounters() for i in settings.device_ids}
        self._port_next_probe = 0.0
        self._port_backoff = settings.recovery_interval
        self._port_error = ''
        self._check_every = max(1, round(settings.rate * ACTIVATION_CHECK_PERIOD / n))
        # loop statistics
        self.cycles = 0
        self.overruns = 0
        self.max_cycle_time = 0.0
        self.max_period = 0.0           # longest time between two cycle starts
        self._win_max_period = 0.0      # the same since the previous loop_stats()
        self._win_t0 = None
        self._win_cycles = 0
        self.achieved_rate = 0.0

    # ------------------------------------------------------------------ port
    def _open_transport(self, s: QbmoveDriverSettings):
        if s.transport == 'serial':
            return open_transport('serial', port=s.serial_port, baud=s.baud_rate)
        return open_transport('can', can_interface=s.can_interface, can_channel=s.can_channel)

    def _open_bus(self) -> QbmoveBus:
        transport = self._factory(self.settings)
        return QbmoveBus(transport, timeout=self.settings.timeout,
                         max_repeats=self.settings.max_repeats)

    def _drop_bus(self) -> None:
        bus, self.bus = self.bus, None
        self.port_ok = False
        if bus is None:
            return
        for i in self.settings.device_ids:          # keep the counters across re-openings
            base, live = self._counter_base[i], bus.counters(i)
            for k, v in live.as_dict().items():
                setattr(base, k, getattr(base, k) + v)
        try:
            bus.close()
        except Exception as exc:  # noqa: BLE001 - closing a broken port is best effort
            self.log.warning(f'closing {self.settings.port_name} failed: {exc}')

    def counters(self, device_id: int) -> dict:
        """Accumulated bus counters of ``device_id`` (over every port opening)."""
        out = self._counter_base[device_id].as_dict()
        if self.bus is not None:
            for k, v in self.bus.counters(device_id).as_dict().items():
                out[k] += v
        return out

    # ------------------------------------------------------------------ lifecycle
    def configure(self) -> None:
        """Open the port, PING every device, read its parameters and info; raise QbmoveError."""
        s = self.settings
        self.bus = self._open_bus()
        self.port_ok = True
        # long raw replies (1205-byte table, info text)
        self.bus.timeout = max(s.timeout, CONFIGURE_TIMEOUT)
        try:
            self.devices = []
            for name, dev_id in zip(s.device_names, s.device_ids):
                dev = QbmoveDevice(self.bus, dev_id, use_ack=s.use_ack, clock=self.clock)
                try:
                    dev.ping()
                    dev.configure()
                except QbmoveError as exc:
                    raise type(exc)(f'{name} (ID {dev_id}) on {s.port_name}: {exc}') from exc
                self.devices.append(dev)
            d_max = [dev.d_max for dev in self.devices]
            r_limits = [(max(dev.limits[0][0], dev.limits[1][0]),
                         min(dev.limits[0][1], dev.limits[1][1])) for dev in self.devices]
            self.core = DriverCore(list(s.device_names), d_max, r_limits, s.command_timeout)
            self.bus.timeout = s.timeout
        except BaseException:
            self._drop_bus()
            self.devices = []
            raise
        for h in self.health:
            h.state, h.failed_cycles, h.last_error = OK, 0, ''

    def activate(self, publish: Callable[[Sample], None] | None = None) -> None:
        """Switch the motors on (verified), arm the watchdog, start the loop; raise QbmoveError."""
        if not self.devices or self.bus is None:
            raise StateError('activate: configure() first (no devices open)')
        if self._thread is not None:
            raise StateError('activate: the loop is already running')
        done = []
        try:
            for dev in self.devices:
                self._switch_on(dev, patient=True)
                done.append(dev)
        except QbmoveError:
            for dev in done:
                self._switch_off(dev)
            raise
        self.active = True
        self.limp = False
        self.fatal = None
        self._publish = publish
        self._stop.clear()
        self._win_t0, self._win_cycles = self.clock(), 0
        self._thread = threading.Thread(target=self._run, name='qbmove_loop', daemon=True)
        self._thread.start()

    def _switch_on(self, dev: QbmoveDevice, patient: bool = False) -> None:
        """
        Motors on (verified), watchdog armed, hold the present motor positions.

        ``patient`` (activation, not time critical): the official API's reply timeout instead of
        the loop's (a recovery inside the loop keeps the loop's).
        """
        bus = dev.bus
        if patient:
            bus.timeout = max(self.settings.timeout, ACTIVATE_TIMEOUT)
        try:
            dev.activate(True)
            if self.settings.firmware_watchdog > 0:
                bus.set_watchdog(dev.id, max(1, round(self.settings.firmware_watchdog / 0.02)))
            dev.reset_velocity()
            st = dev.read_state()
        finally:
            bus.timeout = self.settings.timeout
        i = self.devices.index(dev)
        # the firmware resets its references to the present motor positions: hold them
        r = float(hold_position(st.theta1, st.theta2))
        with self._cmd_lock:
            self._hold[i] = True
            self._hold_rd[i] = (r, (st.theta1 - st.theta2) / 2.0)
            self._sent_rd[i] = self._hold_rd[i]
            self._currents[i] = st.currents
            self._measured[i] = True

    def _switch_off(self, dev: QbmoveDevice) -> bool:
        try:
            dev.activate(False)
            return True
        except QbmoveError as exc:
            self.log.error(f'{self.health[self.devices.index(dev)].name}: motors off failed: '
                           f'{exc}')
            return False

    def set_motors(self, on: bool) -> str:
        """
        Motors on or off on every device while the loop keeps running (see ``limp`` above).

        Returns what was done (one line); raises :class:`StateError` when the loop is not
        running and :class:`QbmoveError` when a device refused (the ones already switched stay
        switched: off is verified per device, on goes through the activation path).
        """
        if not self.active or self._thread is None or self.bus is None:
            raise StateError('set_motors: the driver is not active (activate it first: lifecycle '
                             'activate, or autostart)')
        on = bool(on)
        if on == (not self.limp):
            return f'motors already {"on" if on else "off"}'
        if not on:
            self.limp = True                  # first: the loop stops writing references
            failed = []
            for dev, h in zip(self.devices, self.health):
                if h.state == OK and not self._switch_off(dev):
                    failed.append(h.name)
            if failed:
                raise QbmoveError(f'set_motors false: motors off failed on {", ".join(failed)} '
                                  '(see the log); the loop writes no references meanwhile')
            return (f'motors off on {len(self.devices)} device(s): limp, joint_states go on, '
                    'commands refused until set_motors true')
        for dev, h in zip(self.devices, self.health):
            if h.state == OK:
                self._switch_on(dev)                   # holds the present motor positions
        self.limp = False                     # last: the loop writes the hold references
        return (f'motors on on {len(self.devices)} device(s), holding the present motor '
                'positions until the next command')

    def stop_loop(self) -> None:
        """Stop the loop thread (no motor change)."""
        t, self._thread = self._thread, None
        if t is not None:
            self._stop.set()
            if t is not threading.current_thread():
                t.join(timeout=5.0)

    def deactivate(self) -> bool:
        """Stop the loop, motors off on every reachable device; True if all are verified off."""
        self.stop_loop()
        self.active = False
        self.limp = False
        if self.bus is None:
            if self.devices:
                self.log.error(f'{self.settings.port_name}: port lost, cannot switch the motors '
                               'off (firmware_watchdog > 0 makes the devices stop by themselves)')
            return False
        ok = True
        for dev, h in zip(self.devices, self.health):
            try:
                dev.activate(False)
            except PORT_ERRORS as exc:
                self.log.error(f'{h.name}: motors off failed, port broken: {exc}')
                self._drop_bus()
                return False
            except QbmoveError as exc:
                self.log.error(f'{h.name}: motors off failed: {exc}')
                ok = False
        return ok

    def close(self) -> None:
        """Motors off (if active) and port closed.  Safe to call in any state, more than once."""
        if self.active or self._thread is not None:
            self.deactivate()
        self._drop_bus()
        self.devices = []
        self.core = None

    # ------------------------------------------------------------------ commands
    def command(self, names: Sequence[str], positions: Sequence[float]) -> CommandOutcome:
        """Feed one command message through the gate (all or nothing); end the device holds."""
        if self.core is None:
            return CommandOutcome(False, 'driver not configured')
        if self.limp:
            return CommandOutcome(False, 'motors off (~/set_motors false): command not applied; '
                                  'call ~/set_motors true first')
        with self._cmd_lock:
            out = self.core.on_command(names, positions, self.clock())
            if out.ok:
                for dev in out.devices:
                    self._hold[self.settings.device_names.index(dev)] = False
        return out

    # ------------------------------------------------------------------ loop
    def _run(self) -> None:
        self.realtime = rt = make_realtime(self.settings.realtime_priority)
        if rt.requested:
            (self.log.info if rt.ok else self.log.warning)(rt.text())
        period = 1.0 / self.settings.rate
        deadline = self.clock()
        t_prev = None
        while not self._stop.is_set():
            t0 = self.clock()
            if t_prev is not None:
                self.max_period = max(self.max_period, t0 - t_prev)
                self._win_max_period = max(self._win_max_period, t0 - t_prev)
            t_prev = t0
            try:
                self._cycle(t0)
            except Exception as exc:  # noqa: BLE001 - a bug must not leave the motors on
                self.fatal = exc
                self.log.error(f'qbmove loop crashed: {exc!r}; switching the motors off')
                for dev in self.devices:
                    if self.bus is not None:
                        self._switch_off(dev)
                self.active = False
                return
            now = self.clock()
            self.max_cycle_time = max(self.max_cycle_time, now - t0)
            self.cycles += 1
            self._win_cycles += 1
            deadline += period
            if now - deadline > MAX_LATE_PERIODS * period:   # far behind: drop missed cycles
                missed = math.floor((now - deadline) / period)
                self.overruns += missed
                deadline += missed * period
            self._stop.wait(deadline - now)     # late: returns at once (schedule kept)

    def _port_lost(self, exc: BaseException, now: float) -> None:
        self.port_losses += 1
        self._port_error = str(exc)
        self.log.error(f'{self.settings.port_name}: port lost ({exc}); holding, will try to '
                       'reopen')
        self._drop_bus()
        for h in self.health:
            if h.state == OK:
                self._mark_lost(h, f'port lost: {exc}', now)
        self._port_backoff = self.settings.recovery_interval
        self._port_next_probe = now + self._port_backoff

    def _mark_lost(self, h: DeviceHealth, why: str, now: float) -> None:
        h.state = LOST
        h.losses += 1
        h.last_error = why
        h.lost_since = now
        h.backoff = self.settings.recovery_interval
        h.next_probe = now + h.backoff
        self.log.error(f'{h.name} (ID {h.device_id}): lost ({why}); holding the other devices')

    def _probe_port(self, now: float) -> None:
        if now < self._port_next_probe:
            return
        try:
            bus = self._open_bus()
        except (QbmoveError, ConfigError, OSError) as exc:
            self._port_error = str(exc)
            self._port_backoff = min(2 * self._port_backoff, self.settings.recovery_interval_max)
            self._port_next_probe = now + self._port_backoff
            return
        self.bus, self.port_ok = bus, True
        self.port_reopens += 1
        for dev, h in zip(self.devices, self.health):
            dev.bus = bus
            h.next_probe = now
        self.log.info(f'{self.settings.port_name}: port reopened; probing devices')

    def _probe_device(self, i: int, now: float) -> None:
        dev, h = self.devices[i], self.health[i]
        try:
            alive = self.bus.is_alive(dev.id, timeout=max(self.settings.timeout, 0.005))
            if alive and self.limp:
                dev.activate(False)               # motors off on request: it stays off
            elif alive:
                self._switch_on(dev)
        except PORT_ERRORS:
            raise
        except QbmoveError as exc:
            alive = False
            h.last_error = f'recovery failed: {exc}'
        if not alive:
            h.backoff = min(2 * h.backoff, self.settings.recovery_interval_max)
            h.next_probe = now + h.backoff
            return
        h.state, h.failed_cycles, h.lost_since = OK, 0, None
        h.recoveries += 1
        self.log.info(f'{h.name} (ID {h.device_id}): back, re-activated; holding until the next '
                      'command')

    def _read(self, i: int) -> bool:
        """Read device ``i``'s measurements (one budgeted request); False if it failed."""
        try:
            self.devices[i].read_state(read_currents=False)
        except PORT_ERRORS:
            raise
        except QbmoveError as exc:
            self.health[i].last_error = str(exc)
            return False
        return True

    def _read_currents(self, i: int) -> None:
        dev = self.devices[i]
        try:
            cur = self.bus.get_currents(dev.id)
        except PORT_ERRORS:
            raise
        except QbmoveError:
            return                              # keep the last currents
        self._currents[i] = (ma_to_a(cur[0]), ma_to_a(cur[1]))

    def _motors_off(self, i: int) -> bool:
        """One GET_ACTIVATE of device ``i``: True if its motors are found off."""
        try:
            return (self.bus.get_activate(self.devices[i].id) & 0x03) == 0
        except PORT_ERRORS:
            raise
        except QbmoveError:
            return False                        # unknown: checked again later

    def _read_phase(self, now: float, healthy: list) -> tuple[list, int | None]:
        """Budgeted reads of one cycle; return (fresh flags, device found with motors off)."""
        s = self.settings
        read_currents = self.cycles % s.currents_every == 0
        check = None
        if self.cycles % self._check_every == 0:
            k = (self.cycles // self._check_every) % len(self.devices)
            check = k if k in healthy else None
        k0 = self.cycles % len(healthy)
        order = healthy[k0:] + healthy[:k0]      # the budget's last slots rotate over devices
        fresh = [False] * len(self.devices)
        off = None
        requests = len(order) * (1 + read_currents) + (check is not None)
        with self.bus.cycle_budget(now + READ_BUDGET / s.rate, requests) as budget:
            for i in order:
                fresh[i] = self._read(i)
            for i in order:
                if not fresh[i]:                 # one retry while the budget lasts
                    budget.plan(1)
                    fresh[i] = self._read(i)
            if read_currents:
                for i in order:
                    self._read_currents(i)
            if check is not None and self._motors_off(check):
                off = check
        return fresh, off

    def _cycle(self, now: float) -> None:
        if self.bus is None:
            self._probe_port(now)
            return
        s = self.settings
        try:
            healthy = [i for i, h in enumerate(self.health) if h.state == OK]
            fresh, off = self._read_phase(now, healthy) if healthy else ([], None)
            for i in healthy:
                h = self.health[i]
                if fresh[i]:
                    h.failed_cycles = 0
                    h.cycles_ok += 1
                    self._measured[i] = True
                    continue
                h.failed_cycles += 1
                h.failed_cycles_total += 1
                if h.failed_cycles >= s.lost_after:
                    self._mark_lost(h, h.last_error, now)
                elif now - h.last_warning >= 1.0:     # throttled: one per second and device
                    h.last_warning = now
                    self.log.warning(f'{h.name} (ID {h.device_id}): no fresh measurement, last '
                                     f'sample kept ({h.failed_cycles_total} stale cycle(s) so '
                                     f'far): {h.last_error}')
            healthy = [i for i in healthy if self.health[i].state == OK]
            t_read = (now + self.clock()) / 2.0          # mid-point of the read phase
            if self._publish is not None and any(self._measured[i] for i in healthy):
                self._publish(self._sample(t_read, healthy, fresh))   # before writing
            if not self.limp:
                self._write_phase(now, healthy)
            if off is not None and self.health[off].state == OK and not self.limp:
                self._found_off(off, now)
            for i, h in enumerate(self.health):          # at most one recovery per cycle
                if h.state == LOST and now >= h.next_probe:
                    self._probe_device(i, now)
                    break
        except PORT_ERRORS as exc:
            self._port_lost(exc, now)

    def _write_phase(self, now: float, healthy: list) -> None:
        r_meas = [math.nan] * len(self.devices)
        for i in healthy:
            st = self.devices[i].last_state
            if st is not None and self._measured[i]:
                r_meas[i] = float(hold_position(st.theta1, st.theta2))
        held = any(h.state == LOST for h in self.health)
        with self._cmd_lock:
            targets = self.core.step(self.clock(), r_meas)
            rd = np.column_stack([targets.r, targets.d])
            if held:
                # freeze every healthy device at the references it has now
                use = np.where(np.isfinite(self._sent_rd), self._sent_rd, self._hold_rd)
                self._hold_rd[:] = use
                self._hold[:] = True
            rd = np.where(self._hold[:, None], self._hold_rd, rd)
        for ev in targets.events:
            self.log.info(ev)
        acked = sum(1 for i in healthy if self.devices[i].use_ack)    # SET_INPUTS_ACK replies
        with self.bus.cycle_budget(now + WRITE_BUDGET / self.settings.rate, acked):
            for i in healthy:
                if self.health[i].state != OK:
                    continue
                try:
                    r, d = self.devices[i].command(float(rd[i, 0]), float(rd[i, 1]))
                    self._sent_rd[i] = (r, d)
                except PORT_ERRORS:
                    raise
                except QbmoveError as exc:        # SET_INPUTS_ACK not acknowledged
                    self.health[i].last_error = str(exc)

    def _found_off(self, i: int, now: float) -> None:
        """Motors found off that the driver expects on (watchdog expired / power cycle)."""
        h = self.health[i]
        h.motors_found_off += 1
        why = ('motors found off (firmware watchdog expired: no frame for more than '
               f'{self.settings.firmware_watchdog:g} s, or the device was power cycled)'
               if self.settings.firmware_watchdog > 0 else
               'motors found off (device power cycled or switched off by another host)')
        self._mark_lost(h, why, now)
        h.next_probe = now                           # re-activate at once (holding in place)
        self._measured[i] = False

    def _sample(self, now: float, healthy: list, fresh: list) -> Sample:
        smp = Sample(stamp=now)
        for i in healthy:
            dev, h, st = self.devices[i], self.health[i], self.devices[i].last_state
            if st is None or not self._measured[i]:
                continue
            j = joint_names(h.name)
            r = float(hold_position(st.theta1, st.theta2))
            d = (st.theta1 - st.theta2) / 2.0
            tau = float(self.spring.torque(st.q - r, d))     # (25) elastic torque tau(q - r, d)
            qd, th1d, th2d = dev.velocities
            cur = self._currents[i] if self._currents[i] is not None else st.currents
            smp.names += [j.shaft, j.motor_1, j.motor_2]
            smp.position += [st.q, st.theta1, st.theta2]
            smp.velocity += [qd, th1d, th2d]
            smp.effort += [tau, cur[0], cur[1]]
            if not fresh[i]:
                smp.stale.append(h.name)
        return smp

    # ------------------------------------------------------------------ reporting
    def loop_stats(self) -> dict:
        """
        Loop figures; the achieved rate and ``window_max_period`` cover the time since the call.

        ``max_cycle_time`` / ``max_period`` (longest time between two cycle starts) cover the
        time since the start.
        """
        now = self.clock()
        if self._win_t0 is not None and now > self._win_t0:
            self.achieved_rate = self._win_cycles / (now - self._win_t0)
        self._win_t0, self._win_cycles = now, 0
        window_max, self._win_max_period = self._win_max_period, 0.0
        return {'rate': self.settings.rate, 'achieved_rate': self.achieved_rate,
                'cycles': self.cycles, 'overruns': self.overruns,
                'max_cycle_time': self.max_cycle_time, 'max_period': self.max_period,
                'window_max_period': window_max,
                'running': self._thread is not None and self._thread.is_alive()}

    def diagnostics(self, prefix: str = DEFAULT_DIAG_PREFIX) -> list[DiagStatus]:
        """
        One status for the loop/port and one per device, named ``'<prefix>: loop'`` etc.

        A node passes its fully qualified name as ``prefix`` so two drivers never collide.
        """
        s = self.settings
        stats = self.loop_stats()
        if self.fatal is not None:
            lvl, msg = 2, f'loop crashed: {self.fatal!r}'
        elif self.bus is None and self.devices:
            lvl, msg = 2, f'port lost, reopening: {self._port_error}'
        elif any(h.state == LOST for h in self.health) and self.active:
            lvl, msg = 2, 'device(s) lost: holding all devices'
        elif not self.active:
            lvl, msg = 0, 'configured, motors off' if self.devices else 'not configured'
        elif self.limp:
            lvl, msg = 1, 'motors off on request (~/set_motors): reading only, commands refused'
        elif stats['achieved_rate'] < 0.8 * s.rate:
            lvl, msg = 1, f'loop below rate: {stats["achieved_rate"]:.1f} of {s.rate:g} Hz'
        else:
            lvl, msg = 0, f'running at {stats["achieved_rate"]:.1f} Hz'
        out = [DiagStatus(f'{prefix}: loop', lvl, msg, s.port_name, {
            'rate': f'{s.rate:g}', 'achieved_rate': f'{stats["achieved_rate"]:.2f}',
            'cycles': str(stats['cycles']), 'overruns': str(stats['overruns']),
            'max_cycle_time': f'{stats["max_cycle_time"]:.6f}',
            'max_period': f'{stats["max_period"]:.6f}',
            'window_max_period': f'{stats["window_max_period"]:.6f}',
            'port_ok': str(self.bus is not None), 'port_losses': str(self.port_losses),
            'port_reopens': str(self.port_reopens), 'active': str(self.active),
            'motors_on': str(self.active and not self.limp),
            **self._realtime_values()})]
        for h in self.health:
            c = self.counters(h.device_id)
            if h.state == LOST:
                lvl, msg = 2, f'lost: {h.last_error}'
            elif h.failed_cycles:
                lvl, msg = 1, (f'stale: {h.failed_cycles} cycle(s) without a fresh measurement, '
                               f'last sample kept: {h.last_error}')
            else:
                lvl, msg = 0, 'ok'
            values = {'id': str(h.device_id), 'state': h.state,
                      **{k: str(v) for k, v in c.items()},
                      'stale': str(bool(h.failed_cycles)),
                      'failed_cycles': str(h.failed_cycles_total),
                      'stale_cycles': str(h.failed_cycles_total), 'cycles_ok': str(h.cycles_ok),
                      'losses': str(h.losses), 'recoveries': str(h.recoveries),
                      'motors_found_off': str(h.motors_found_off), 'last_error': h.last_error}
            out.append(DiagStatus(f'{prefix}: {h.name}', lvl, msg,
                                  f'qbmove ID {h.device_id} on {s.port_name}', values))
        return out

    def _realtime_values(self) -> dict:
        """``realtime_*`` values of the loop status (what the loop thread obtained)."""
        rt = self.realtime
        if rt is None:
            return {'realtime_requested': str(self.settings.realtime_priority)}
        return {k: str(v) for k, v in rt.as_dict().items()}

    def info(self) -> dict:
        """Devices' identity, firmware info, resolutions, limits and d_max (for ~/get_info)."""
        devs = []
        for dev, h in zip(self.devices, self.health):
            table = dev.param_table
            params = None if table is None else \
                {k: v for k, v in vars(table).items() if k != 'menu_text'}
            devs.append({
                'name': h.name, 'id': dev.id, 'state': h.state,
                'firmware': getattr(dev.info, 'firmware', None),
                'resolution': list(dev.resolution),
                'position_limits_rad': [list(lim) for lim in dev.limits],
                'd_max_rad': dev.d_max, 'max_stiffness_ticks': dev.max_stiffness_ticks,
                'current_limit': getattr(dev.info, 'current_limit', None),
                'params': params,
                'info_text': getattr(dev.info, 'text', ''),
            })
        return {'port': self.settings.port_name, 'transport': self.settings.transport,
                'active': self.active, 'devices': devs}

    def info_json(self) -> str:
        """Return :meth:`info` as JSON text."""
        return json.dumps(self.info(),
                          default=lambda o: list(o) if isinstance(o, tuple) else str(o))
