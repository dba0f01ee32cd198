"""Byte-exact qbmove firmware (v6) emulator over a pseudo-terminal, python-can or an in-memory link.

Several device IDs share one link (one RS-485 chain).  Each device is backed by a :class:`Plant`
(one joint per device): :class:`SimRobotPlant` wraps the project's ``SimulatedRobot`` (one chain,
device ``ids[i]`` <-> joint ``i``); :class:`FirstOrderPlant` is a trivial per-device test double;
:class:`SteppedPlant` advances a wrapped plant in coarser steps (less CPU per received frame).
The console script ``qbmove_emulator`` (:func:`main`) serves one from the command line.

Emulated firmware behaviours (see README section of the qbmove package):

* frames ``:: ID LEN CMD payload CHK`` with XOR checksum, LEN 2..128, bad frames ignored, broadcast ID 0
  executed by every device without reply;
* ACTIVATE refused (motors stay off) when any encoder reads beyond +-26000 internal ticks; on
  activation the references are reset to the current motor positions;
* SET_INPUTS / SET_INPUTS_ACK references clamped to the position limits of the parameter table
  (when the limit flag is set); SET_POS_STIFF stiffness scaled by ``Max stiffness``;
* SET_WATCHDOG (units of 2 cs): after that long without any frame addressed to the device while
  the motors are on, ``watchdog_action='hold'`` (default) resets the references to the current
  motor positions (the device stops pushing and holds where it is), ``'off'`` switches the motors off;
* GET_CURR_AND_MEAS answers with the v6 bug (positions misplaced: rotated by one slot);
* GET_INFO answers a raw ASCII report without frame; GET_PARAM_LIST index 0 answers ``:: ID 177`` +
  the 1201-byte packet (both sent in chunks with short gaps); index k sets parameter k (ACK_ERROR while active);
* faults (seeded RNG): dropped replies, corrupted reply bytes, delayed replies, devices vanishing
  and returning (:meth:`QbmoveEmulator.vanish` / :meth:`~QbmoveEmulator.restore` or a schedule).
"""
from __future__ import annotations

import abc
import argparse
import math
import os
import random
import signal
import struct
import sys
import threading
import time
import tty
from dataclasses import dataclass, field

from soft_ilc_ros.errors import ConfigError

from . import commands as C
from .codec import BROADCAST_ID, FrameParser, encode_frame
from .commands import Command, ParamTable
from .errors import QbmoveConnectionError
from .transport import FakeTransport, FdTransport
from .units import (ACTIVATION_LIMIT_INTERNAL, DEFAULT_MAX_STIFFNESS_TICKS, INTERNAL_TICKS_PER_TURN,
                    internal_to_ticks, ticks_to_internal)

RAD_PER_INTERNAL = 2.0 * math.pi / INTERNAL_TICKS_PER_TURN


def rad_to_internal(x: float) -> int:
    return int(round(x / RAD_PER_INTERNAL))


def internal_to_rad(i: int) -> float:
    return i * RAD_PER_INTERNAL


def _sat16(v: int) -> int:
    return max(-32768, min(32767, int(v)))


# ============================================================================ plants
@dataclass
class PlantReading:
    theta1: float      # rad
    theta2: float      # rad
    q: float           # rad
    i1: float          # A
    i2: float          # A


class Plant(abc.ABC):
    """What the emulated firmware needs from the physics: one joint per device index 0..n-1."""

    n: int

    @abc.abstractmethod
    def set_references(self, index: int, theta1: float, theta2: float) -> None:
        """Motor position references (rad) of device ``index``."""

    def set_enabled(self, index: int, on: bool) -> None:
        """Motors powered (True) or off (False)."""

    @abc.abstractmethod
    def advance(self, dt: float) -> None:
        """Integrate ``dt`` seconds."""

    @abc.abstractmethod
    def read(self, index: int) -> PlantReading:
        """Motor and shaft angles (rad) and motor currents (A)."""


class FirstOrderPlant(Plant):
    """Test double: motors follow their references with a first-order lag ``tau`` (exact
    discretisation) while powered, hold while off; the shaft follows (theta1 + theta2)/2 with lag
    ``shaft_tau``; currents = ``current_gain`` * (reference - theta) A/rad."""

    def __init__(self, n: int, tau: float = 0.02, shaft_tau: float = 0.05, current_gain: float = 2.0):
        self.n = int(n)
        self.tau, self.shaft_tau, self.k = float(tau), float(shaft_tau), float(current_gain)
        self.theta = [[0.0, 0.0] for _ in range(self.n)]
        self.ref = [[0.0, 0.0] for _ in range(self.n)]
        self.q = [0.0] * self.n
        self.enabled = [False] * self.n

    def set_references(self, index, theta1, theta2):
        self.ref[index] = [float(theta1), float(theta2)]

    def set_enabled(self, index, on):
        self.enabled[index] = bool(on)

    def set_positions(self, index, theta1, theta2, q=None):
        """Place motors (and shaft) directly, e.g. to emulate a device moved by hand."""
        self.theta[index] = [float(theta1), float(theta2)]
        self.q[index] = (theta1 + theta2) / 2.0 if q is None else float(q)

    def advance(self, dt):
        if dt <= 0:
            return
        am = 1.0 - math.exp(-dt / self.tau) if self.tau > 0 else 1.0
        aq = 1.0 - math.exp(-dt / self.shaft_tau) if self.shaft_tau > 0 else 1.0
        for i in range(self.n):
            if self.enabled[i]:
                for m in (0, 1):
                    self.theta[i][m] += (self.ref[i][m] - self.theta[i][m]) * am
            target = (self.theta[i][0] + self.theta[i][1]) / 2.0
            self.q[i] += (target - self.q[i]) * aq

    def read(self, index):
        t1, t2 = self.theta[index]
        if self.enabled[index]:
            i1, i2 = self.k * (self.ref[index][0] - t1), self.k * (self.ref[index][1] - t2)
        else:
            i1 = i2 = 0.0
        return PlantReading(t1, t2, self.q[index], i1, i2)


class SimRobotPlant(Plant):
    """The project's ``SimulatedRobot`` (one chain): device index i <-> joint i.

    Motor references (theta1, theta2) become ``r = (theta1 + theta2)/2``, ``d = (theta1 - theta2)/2``
    for ``set_command``.  Unpowered motors do not follow references: while a device's motors are off
    its last command is held (the simulator has no back-drivable motor model) and references received
    meanwhile are applied when the motors are switched on.  At construction the robot rests at ``q0``
    with the motors at the static equilibrium (``SimulatedRobot.reset``), and that equilibrium is the
    held command of every joint.

    Parameters
    ----------
    robot : soft_ilc_ros.sim.robot.SimulatedRobot
    q0 : array_like (n_joints,), optional
        Initial shaft positions (rad); default 0.
    """

    def __init__(self, robot, q0=None):
        import numpy as np
        self._np = np
        self.robot = robot
        self.n = int(robot.n_joints)
        q0 = np.zeros(self.n) if q0 is None else np.asarray(q0, dtype=float)
        robot.reset(q0)
        self.enabled = [False] * self.n
        self._pending: dict[int, tuple[float, float]] = {}
        self._sync_command()
        self._meas = None

    def _sync_command(self):
        """Held command := the robot's motor positions (after ``reset`` they equal its references)."""
        th1, th2 = self._np.asarray(self.robot.theta1, dtype=float), self._np.asarray(self.robot.theta2, dtype=float)
        self.r = (th1 + th2) / 2.0
        self.d = (th1 - th2) / 2.0

    @classmethod
    def from_config(cls, n_joints: int, q0=None, **config_kw):
        from soft_ilc_ros.sim.robot import RobotConfig, SimulatedRobot
        try:
            config = RobotConfig(n_joints=n_joints, **config_kw)
        except TypeError:
            config = RobotConfig.default(n_joints) if hasattr(RobotConfig, 'default') else RobotConfig(n_joints)
        return cls(SimulatedRobot(config), q0=q0)

    def set_references(self, index, theta1, theta2):
        if not self.enabled[index]:
            self._pending[index] = (float(theta1), float(theta2))
            return
        self.r[index] = (theta1 + theta2) / 2.0
        # the simulator models d in [0, d_max] only (theta1 >= theta2): clip, keep r
        d_max = float(getattr(self.robot.config, 'd_max', abs(theta1 - theta2) / 2.0))
        self.d[index] = min(max((theta1 - theta2) / 2.0, 0.0), d_max)
        self.robot.set_command(self.r.copy(), self.d.copy())

    def set_enabled(self, index, on):
        self.enabled[index] = bool(on)
        if on and index in self._pending:
            self.set_references(index, *self._pending.pop(index))

    def set_positions(self, index, theta1, theta2, q=None):
        """Re-place joint ``index`` at ``q`` (default (theta1 + theta2)/2), motors at equilibrium."""
        q_all = self._np.array(self.robot.measure().q, dtype=float)
        q_all[index] = (theta1 + theta2) / 2.0 if q is None else q
        self.robot.reset(q_all)
        self._sync_command()
        self._meas = None

    def advance(self, dt):
        if dt > 0:
            self.robot.advance(dt)
            self._meas = None

    def read(self, index):
        if self._meas is None:
            self._meas = self.robot.measure()
        m = self._meas
        np = self._np
        cur = np.asarray(m.motor_current, dtype=float)
        if cur.ndim == 2:
            i1, i2 = float(cur[index, 0]), float(cur[index, 1])
        else:
            i1 = i2 = float(cur[index]) / 2.0
        return PlantReading(float(m.theta1[index]), float(m.theta2[index]), float(m.q[index]), i1, i2)


class SteppedPlant(Plant):
    """Advances the wrapped plant only in steps of at least ``min_step`` seconds.

    The emulator ticks its plant on every received frame; one simulator call per frame (every few
    hundred microseconds at a 200 Hz loop over 3 devices) costs more CPU than a loaded machine may
    have.  Time is accumulated and handed to the wrapped plant in one piece once it reaches
    ``min_step``, so the total simulated time is conserved; readings lag by less than ``min_step``.

    Parameters
    ----------
    plant : Plant
        The wrapped plant; ``set_references``, ``set_enabled``, ``read`` (and ``set_positions``
        when the wrapped plant has it) are forwarded unchanged.
    min_step : float
        Minimum step in seconds, >= 0 (0: every ``advance`` with ``dt > 0`` is forwarded at once).

    Raises
    ------
    ConfigError
        ``min_step`` negative or not finite.
    """

    def __init__(self, plant: Plant, min_step: float = 0.002):
        min_step = float(min_step)
        if not (math.isfinite(min_step) and min_step >= 0.0):
            raise ConfigError(f'min_step: must be a finite number of seconds >= 0, got {min_step!r}')
        self.plant = plant
        self.n = plant.n
        self.min_step = min_step
        self.pending = 0.0                   # s accumulated but not yet handed to the wrapped plant
        if hasattr(plant, 'set_positions'):
            self.set_positions = plant.set_positions

    def set_references(self, index, theta1, theta2):
        self.plant.set_references(index, theta1, theta2)

    def set_enabled(self, index, on):
        self.plant.set_enabled(index, on)

    def advance(self, dt):
        if dt <= 0:
            return
        self.pending += dt
        if self.pending >= self.min_step:
            due, self.pending = self.pending, 0.0
            self.plant.advance(due)

    def read(self, index):
        return self.plant.read(index)


def default_plant(n: int, kind: str = 'auto') -> Plant:
    """``'sim'``: SimRobotPlant (soft_ilc_ros.sim.robot); ``'first-order'``; ``'auto'``: sim if importable."""
    if kind in ('auto', 'sim'):
        try:
            return SimRobotPlant.from_config(n)
        except (ImportError, AttributeError, TypeError, ConfigError) as exc:
            if kind == 'sim':
                raise ConfigError(f'plant: sim requested but soft_ilc_ros.sim.robot is not usable: {exc}') from exc
    if kind in ('auto', 'first-order'):
        return FirstOrderPlant(n)
    raise ConfigError(f"plant: must be 'auto', 'sim' or 'first-order', got {kind!r}")


# ============================================================================ firmware state
@dataclass
class Faults:
    """Fault injection (probabilities per reply; ``schedule``: (device_id, start_s, end_s) vanish
    windows relative to the emulator's start)."""

    drop_prob: float = 0.0
    corrupt_prob: float = 0.0            # per reply byte
    delay_prob: float = 0.0
    delay: float = 0.0                   # s added to a delayed reply
    schedule: list = field(default_factory=list)

    def validate(self):
        for name in ('drop_prob', 'corrupt_prob', 'delay_prob'):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ConfigError(f'faults.{name}: must be in [0, 1], got {v!r}')
        if self.delay < 0:
            raise ConfigError(f'faults.delay: must be >= 0 s, got {self.delay!r}')


@dataclass
class EmulatedDevice:
    """Firmware state of one emulated qbmove."""

    id: int
    index: int                                   # plant joint index
    params: ParamTable
    max_stiffness: int = DEFAULT_MAX_STIFFNESS_TICKS
    active: bool = False
    inputs: tuple = (0, 0)                       # references, communication ticks
    watchdog: int = 0                            # units of 2 cs; 0 = off
    last_command_time: float = 0.0
    watchdog_fired: bool = False
    baudrate_code: int = 3
    vanished: bool = False
    scheduled_vanish: bool = False
    refused_activations: int = 0
    frames_received: int = 0
    replies_sent: int = 0
    replies_dropped: int = 0
    last_measurement: tuple = (0, 0, 0)          # ticks of the last GET_MEASUREMENTS reply
    commands: dict = field(default_factory=dict)  # cmd -> count


class QbmoveEmulator:
    """Firmware emulator for devices ``ids`` on one link.

    Parameters
    ----------
    ids : sequence of int
        Device IDs (1..127), one plant joint each, in order.
    plant : Plant, optional
        Default: ``default_plant(len(ids), plant_kind)``.
    faults : Faults, optional
    seed : int
        Seed of the fault-injection RNG.
    clock : callable
        Time source (s); pass a manual clock for deterministic tests.
    firmware : tuple
        (major, minor, patch); SET_INPUTS_ACK is answered from 6.2 on.
    watchdog_action : {'hold', 'off'}
    """

    def __init__(self, ids=(1,), plant: Plant | None = None, faults: Faults | None = None, seed: int = 0,
                 clock=time.monotonic, firmware=(6, 2, 0), watchdog_action: str = 'hold',
                 plant_kind: str = 'auto', chunk: int = 64, chunk_gap: float = 0.002, eeprom_delay: float = 0.05):
        ids = [int(i) for i in ids]
        if not ids or len(set(ids)) != len(ids) or not all(1 <= i <= 127 for i in ids):
            raise ConfigError(f'ids: must be distinct device IDs in [1, 127], got {ids!r}')
        if watchdog_action not in ('hold', 'off'):
            raise ConfigError(f"watchdog_action: must be 'hold' or 'off', got {watchdog_action!r}")
        self.plant = plant if plant is not None else default_plant(len(ids), plant_kind)
        if self.plant.n < len(ids):
            raise ConfigError(f'plant: needs >= {len(ids)} joints for ids {ids}, has {self.plant.n}')
        self.faults = faults or Faults()
        self.faults.validate()
        self.rng = random.Random(seed)
        self.clock = clock
        self.firmware = tuple(firmware)
        self.watchdog_action = watchdog_action
        self.chunk, self.chunk_gap, self.eeprom_delay = int(chunk), float(chunk_gap), float(eeprom_delay)
        self.lock = threading.RLock()
        self.devices: dict[int, EmulatedDevice] = {}
        for k, i in enumerate(ids):
            self.devices[i] = EmulatedDevice(id=i, index=k, params=ParamTable(id=i))
        self._parser = FrameParser()
        self.start_time = self._t = clock()
        for dev in self.devices.values():
            dev.last_command_time = self._t
            self._apply_references(dev)

    # ------------------------------------------------------------------ public API
    def device(self, device_id: int) -> EmulatedDevice:
        with self.lock:
            for d in self.devices.values():
                if d.id == device_id:
                    return d
        raise ConfigError(f'device_id: emulator has ids {sorted(self.devices)}, got {device_id}')

    def vanish(self, device_id: int) -> None:
        """The device stops answering (and executing) until :meth:`restore`."""
        self.device(device_id).vanished = True

    def restore(self, device_id: int) -> None:
        self.device(device_id).vanished = False

    def measurement_ticks(self, device_id: int) -> tuple[int, int, int]:
        """What GET_MEASUREMENTS would answer now (communication ticks), without advancing time."""
        with self.lock:
            return self._measure(self.device(device_id))

    def true_state(self, device_id: int) -> PlantReading:
        """Plant state (rad, A) of the device now (no quantisation)."""
        with self.lock:
            return self.plant.read(self.device(device_id).index)

    def place(self, device_id: int, theta1: float, theta2: float, q=None) -> None:
        """Move a device's motors/shaft directly (plants with ``set_positions``), e.g. 'by hand'."""
        with self.lock:
            self.plant.set_positions(self.device(device_id).index, theta1, theta2, q)

    # ------------------------------------------------------------------ time
    def tick(self) -> None:
        """Advance the plant to ``clock()`` and run the watchdogs."""
        with self.lock:
            now = self.clock()
            while True:               # advance in pieces so each watchdog fires at its expiry time
                pending = [(dev.last_command_time + dev.watchdog * 0.02, dev.id) for dev in self.devices.values()
                           if dev.active and dev.watchdog and not dev.watchdog_fired]
                expiry, dev_id = min(pending) if pending else (math.inf, None)
                target = min(now, max(expiry, self._t))
                if target > self._t:
                    self.plant.advance(min(target - self._t, 5.0))
                    self._t = target
                if expiry > now:
                    break
                dev = self.devices[dev_id]
                dev.watchdog_fired = True
                if self.watchdog_action == 'off':
                    self._set_active(dev, False)
                else:
                    m = self._measure(dev)
                    dev.inputs = (m[0], m[1])
                    self._apply_references(dev)
            if self.faults.schedule:
                rel = now - self.start_time
                for dev in self.devices.values():
                    inside = any(i == dev.id and s <= rel < e for i, s, e in self.faults.schedule)
                    if inside:
                        dev.vanished = dev.scheduled_vanish = True
                    elif dev.scheduled_vanish:
                        dev.vanished = dev.scheduled_vanish = False

    # ------------------------------------------------------------------ helpers
    def _res(self, dev, k):
        return int(dev.params.resolutions[k])

    def _measure(self, dev) -> tuple[int, int, int]:
        r = self.plant.read(dev.index)
        vals = []
        for k, x in enumerate((r.theta1, r.theta2, r.q)):
            internal = rad_to_internal(x) + ticks_to_internal(dev.params.offsets[k], self._res(dev, k))
            vals.append(_sat16(internal_to_ticks(internal, self._res(dev, k))))
        return tuple(vals)

    def _internal(self, dev):
        r = self.plant.read(dev.index)
        return [rad_to_internal(x) + ticks_to_internal(dev.params.offsets[k], self._res(dev, k))
                for k, x in enumerate((r.theta1, r.theta2, r.q))]

    def _currents(self, dev) -> tuple[int, int]:
        r = self.plant.read(dev.index)
        lim = abs(int(dev.params.current_limit)) or 32767
        return tuple(max(-lim, min(lim, _sat16(round(i * 1000.0)))) for i in (r.i1, r.i2))

    def _apply_references(self, dev):
        t = []
        for k, m in enumerate(dev.inputs):
            internal = ticks_to_internal(m, self._res(dev, k)) - ticks_to_internal(dev.params.offsets[k],
                                                                                     self._res(dev, k))
            t.append(internal_to_rad(internal))
        self.plant.set_references(dev.index, t[0], t[1])

    def _set_active(self, dev, on: bool) -> None:
        if on:
            if any(abs(i) > ACTIVATION_LIMIT_INTERNAL for i in self._internal(dev)):
                dev.refused_activations += 1
                return                                       # refused: motors stay off
            m = self._measure(dev)
            dev.inputs = (m[0], m[1])                        # references reset to current positions
            self._apply_references(dev)
        dev.active = on
        dev.watchdog_fired = False
        self.plant.set_enabled(dev.index, on)

    def _clamp_inputs(self, dev, m1, m2):
        if dev.params.pos_limit_flag:
            i1, s1, i2, s2 = dev.params.position_limits
            m1, m2 = max(i1, min(s1, m1)), max(i2, min(s2, m2))
        return int(m1), int(m2)

    def _set_inputs(self, dev, payload):
        m1, m2 = struct.unpack('>hh', payload[:4])
        dev.inputs = self._clamp_inputs(dev, m1, m2)
        if dev.active:
            self._apply_references(dev)

    def _info_text(self, dev) -> str:
        p = dev.params
        v = '.'.join(str(x) for x in self.firmware)
        lines = [
            '', f'Firmware version: QBMMP v{v}.', '', 'DEVICE INFO', f'ID: {p.id}',
            'PWM rescaling activation: 0', f'Input mode: {p.input_mode}', f'Control mode: {p.control_mode}',
            'Sensor resolution:', *[f'{k + 1} -> {r}' for k, r in enumerate(p.resolutions)],
            'Measurement Offset:', *[f'{k + 1} -> {o}' for k, o in enumerate(p.offsets)],
            'Measurement Multiplier:', *[f'{k + 1} -> {m:g}' for k, m in enumerate(p.multipliers)],
            f'Position limit active: {p.pos_limit_flag}',
            f'Position limit motor 1: inf -> {p.position_limits[0]}  sup -> {p.position_limits[1]}',
            f'Position limit motor 2: inf -> {p.position_limits[2]}  sup -> {p.position_limits[3]}',
            f'Max stiffness: {dev.max_stiffness}', f'Current limit: {p.current_limit}',
            f'Motors active: {"ON" if dev.active else "OFF"}', '',
        ]
        return '\r\n'.join(lines) + '\r\n'

    def _chunks(self, data: bytes, first_gap: float = 0.0):
        out = []
        for k in range(0, len(data), self.chunk):
            out.append((first_gap if k == 0 else self.chunk_gap, data[k:k + self.chunk]))
        return out

    def _set_param(self, dev, index, value: bytes) -> bool:
        for slot, name, code, count in C.PARAM_FIELDS:
            if slot == index:
                size = struct.calcsize('>' + code * count)
                if len(value) < size:
                    return False
                vals = struct.unpack('>' + code * count, value[:size])
                setattr(dev.params, name, vals if count > 1 else vals[0])
                if name == 'id':
                    del self.devices[dev.id]
                    dev.id = int(vals[0])
                    self.devices[dev.id] = dev
                return True
        return False

    # ------------------------------------------------------------------ frames
    def _execute(self, dev, f, broadcast: bool):
        """Run one command on ``dev``; returns the reply as [(gap_s, bytes)] (empty: no reply)."""
        dev.frames_received += 1
        dev.commands[f.cmd] = dev.commands.get(f.cmd, 0) + 1
        dev.last_command_time = self._t
        dev.watchdog_fired = False
        cmd, p, i = f.cmd, f.payload, dev.id
        reply: list = []

        def frame(c, payload=b''):
            return [(0.0, encode_frame(i, c, payload))]

        def ack(ok=True):
            return [(0.0, encode_frame(i, C.ACK_OK if ok else C.ACK_ERROR))]

        if cmd == Command.PING:
            reply = frame(Command.PING)
        elif cmd == Command.ACTIVATE and len(p) >= 1:
            self._set_active(dev, (p[0] & 0x03) == 0x03)
        elif cmd == Command.GET_ACTIVATE:
            reply = frame(cmd, bytes([C.ACTIVATE_ON if dev.active else C.ACTIVATE_OFF]))
        elif cmd == Command.SET_INPUTS and len(p) >= 4:
            self._set_inputs(dev, p)
        elif cmd == Command.SET_INPUTS_ACK and len(p) >= 4:
            if self.firmware >= (6, 2):
                self._set_inputs(dev, p)
                reply = ack()
        elif cmd == Command.SET_POS_STIFF and len(p) >= 4:
            pos, stiff = struct.unpack('>hh', p[:4])
            d = int(round(stiff / 32767.0 * dev.max_stiffness))
            d = max(-dev.max_stiffness, min(dev.max_stiffness, d))
            dev.inputs = self._clamp_inputs(dev, pos + d, pos - d)
            if dev.active:
                self._apply_references(dev)
        elif cmd == Command.GET_INPUTS:
            reply = frame(cmd, struct.pack('>hh', *dev.inputs))
        elif cmd == Command.GET_MEASUREMENTS:
            dev.last_measurement = self._measure(dev)
            reply = frame(cmd, struct.pack('>hhh', *dev.last_measurement))
        elif cmd == Command.GET_CURRENTS:
            reply = frame(cmd, struct.pack('>hh', *self._currents(dev)))
        elif cmd == Command.GET_CURR_AND_MEAS:
            m = self._measure(dev)
            misplaced = (m[2], m[0], m[1])                        # v6 bug: positions misplaced
            reply = frame(cmd, struct.pack('>hhhhh', *self._currents(dev), *misplaced))
        elif cmd == Command.SET_WATCHDOG and len(p) >= 1:
            dev.watchdog = min(int(p[0]), C.WATCHDOG_MAX)
        elif cmd == Command.SET_BAUDRATE and len(p) >= 1:
            if p[0] in C.BAUD_CODES.values():
                dev.baudrate_code = p[0]
        elif cmd == Command.GET_INFO:
            reply = self._chunks(self._info_text(dev).encode('ascii'))
        elif cmd == Command.GET_PARAM_LIST and len(p) >= 2:
            index = struct.unpack('>H', p[:2])[0]
            if index == 0:
                packet = dev.params.to_packet()
                reply = self._chunks(b'::' + bytes([i, len(packet) & 0xFF]) + packet)
            elif dev.active:
                reply = ack(False)                               # parameters only with motors off
            else:
                reply = ack(self._set_param(dev, index, p[2:]))
        elif cmd == Command.STORE_PARAMS:
            reply = [(self.eeprom_delay, encode_frame(i, C.ACK_ERROR if dev.active else C.ACK_OK))]
        elif cmd == Command.SET_ZEROS and len(p) >= 6:
            if dev.active:
                reply = ack(False)
            else:
                dev.params.offsets = struct.unpack('>hhh', p[:6])
                reply = ack()
        return [] if broadcast else reply

    def _faulty(self, dev, reply):
        """Apply fault injection to one reply [(gap, bytes)]."""
        f = self.faults
        if not reply:
            return reply
        if f.drop_prob and self.rng.random() < f.drop_prob:
            dev.replies_dropped += 1
            return []
        if f.corrupt_prob:
            out = []
            for gap, data in reply:
                b = bytearray(data)
                for k in range(len(b)):
                    if self.rng.random() < f.corrupt_prob:
                        b[k] ^= self.rng.randrange(1, 256)
                out.append((gap, bytes(b)))
            reply = out
        if f.delay_prob and self.rng.random() < f.delay_prob:
            reply = [(reply[0][0] + f.delay, reply[0][1])] + reply[1:]
        return reply

    def handle(self, data: bytes) -> list[tuple[float, bytes, int]]:
        """Feed received bytes; return replies as (gap_before_s, bytes, device_id) in sending order."""
        with self.lock:
            self.tick()
            out = []
            for f in self._parser.feed(data):
                if f.device_id == BROADCAST_ID:
                    for dev in list(self.devices.values()):
                        if not dev.vanished:
                            self._execute(dev, f, broadcast=True)
                    continue
                dev = self.devices.get(f.device_id)
                if dev is None or dev.vanished:
                    continue
                reply = self._faulty(dev, self._execute(dev, f, broadcast=False))
                if reply:
                    dev.replies_sent += 1
                out += [(gap, b, dev.id) for gap, b in reply]
            return out

    # ------------------------------------------------------------------ serving
    def serve(self, transport) -> 'EmulatorServer':
        """Serve the device end of ``transport`` in a background thread (returns the started server)."""
        server = EmulatorServer(self, transport)
        server.start()
        return server

    def serve_pty(self, link: str | None = None) -> 'PtyServer':
        """Create a pseudo-terminal, optionally symlink its slave path to ``link``, serve it."""
        server = PtyServer(self, link)
        server.start()
        return server

    def serve_can(self, bus=None, interface: str = 'virtual', channel: str = 'qbmove', base_id=None) \
            -> 'EmulatorServer':
        """Serve on python-can (device role of :class:`~.can_transport.CanTransport`)."""
        from .can_transport import DEFAULT_BASE_ID, CanTransport
        t = CanTransport(bus=bus, interface=interface, channel=channel,
                         base_id=DEFAULT_BASE_ID if base_id is None else base_id, role='device')
        server = self.serve(t)
        server.owns_transport = True
        return server


class EmulatorServer:
    """Background thread: read from a transport, run the emulator, write the replies."""

    def __init__(self, emulator: QbmoveEmulator, transport, poll: float = 0.005):
        self.emulator = emulator
        self.transport = transport
        self.poll = poll
        self.owns_transport = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='qbmove-emulator', daemon=True)
        self.error: Exception | None = None

    def start(self):
        self._thread.start()
        return self

    def _send(self, pending):
        fake = isinstance(self.transport, FakeTransport)
        addressed = getattr(self.transport, 'addressed', False)
        delay = 0.0
        for gap, data, dev_id in pending:
            if fake:
                delay += gap
                self.transport.write(data, delay=delay)
                continue
            if gap > 0:
                time.sleep(gap)
            if addressed:
                self.transport.write(data, device_id=dev_id)
            else:
                self.transport.write(data)

    def _run(self):
        while not self._stop.is_set():
            try:
                data = self.transport.read(self.poll)
                if data:
                    self._send(self.emulator.handle(data))
                else:
                    self.emulator.tick()
            except QbmoveConnectionError as exc:
                if not self._stop.is_set():
                    self.error = exc
                    time.sleep(self.poll)
            except Exception as exc:  # noqa: BLE001 - keep serving, remember the error
                self.error = exc
                time.sleep(self.poll)

    def stop(self):
        self._stop.set()
        self._thread.join(timeout=2.0)
        if self.owns_transport:
            self.transport.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


class PtyServer(EmulatorServer):
    """Emulator on a pseudo-terminal: the host opens :attr:`slave_path` (or the ``link`` symlink)."""

    def __init__(self, emulator, link: str | None = None, poll: float = 0.005):
        master, slave = os.openpty()
        tty.setraw(slave)                     # raw 8-bit, no echo, no line discipline
        tty.setraw(master)
        self.slave_fd = slave
        self.slave_path = os.ttyname(slave)
        self.link = link
        if link:
            tmp = f'{link}.tmp{os.getpid()}'
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(self.slave_path, tmp)
            os.replace(tmp, link)
        super().__init__(emulator, FdTransport(master, name=f'pty master ({self.slave_path})'), poll)
        self.owns_transport = True

    @property
    def port(self) -> str:
        return self.link or self.slave_path

    def stop(self):
        super().stop()
        try:
            os.close(self.slave_fd)
        except OSError:
            pass
        if self.link and os.path.islink(self.link) and os.readlink(self.link) == self.slave_path:
            os.unlink(self.link)


# ============================================================================ CLI
def _cli_plant(args) -> Plant | None:
    """The plant the CLI options ask for (None: the emulator's default); raises ConfigError."""
    ids = list(args.ids)
    if args.q0 is not None and args.robot is None and args.plant != 'sim':
        raise ConfigError(f'--q0: needs --robot PRESET or --plant sim, got --plant {args.plant}')
    if args.q0 is not None and len(args.q0) != len(ids):
        raise ConfigError(f'--q0: expected {len(ids)} values (one per device of --ids {ids}), got {len(args.q0)}')
    if args.q0 is not None and not all(math.isfinite(q) for q in args.q0):
        raise ConfigError(f'--q0: must be finite (rad), got {args.q0}')
    plant = None
    if args.robot is not None:
        if args.plant == 'first-order':
            raise ConfigError(f'--robot {args.robot}: simulates the robot, incompatible with --plant first-order')
        from soft_ilc_ros.sim.robot import SimulatedRobot, robot_preset
        config = robot_preset(args.robot)
        robot = SimulatedRobot(config)
        if robot.n_joints != len(ids):
            raise ConfigError(f'--ids: preset {args.robot!r} has {robot.n_joints} joint(s), one device each; '
                              f'got {len(ids)} ids {ids}')
        plant = SimRobotPlant(robot, q0=args.q0)
    elif args.q0 is not None:                                  # --plant sim
        plant = SimRobotPlant.from_config(len(ids), q0=args.q0)
    if args.min_step != 0.0:
        plant = SteppedPlant(plant if plant is not None else default_plant(len(ids), args.plant), args.min_step)
    return plant


def _write_ready_file(path: str, text: str) -> None:
    """Write ``text`` to ``path`` atomically (temporary file in the same directory + os.replace)."""
    tmp = f'{path}.tmp{os.getpid()}'
    try:
        with open(tmp, 'w') as f:
            f.write(text)
        os.replace(tmp, path)
    except OSError:
        if os.path.lexists(tmp):
            os.unlink(tmp)
        raise


def _remove_ready_file(path: str, text: str | None = None) -> None:
    """Remove ``path`` (only if it holds ``text``, when given); missing or unreadable files are left alone."""
    try:
        if text is not None:
            with open(path) as f:
                if f.read() != text:
                    return
        os.unlink(path)
    except OSError:
        pass


def main(argv=None) -> int:
    """Console script ``qbmove_emulator``: devices ``--ids`` on a pty (``--link`` symlink) or python-can.

    Usage::

        qbmove_emulator [--ids ID [ID ...]] [--link PATH | --can CHANNEL [--can-interface IF]]
                        [--plant {auto,sim,first-order}] [--robot PRESET] [--q0 Q [Q ...]] [--min-step S]
                        [--nice N] [--ready-file PATH] [--drop P] [--corrupt P] [--delay S] [--delay-prob P]
                        [--seed N] [--faults-after S] [--watchdog-action {hold,off}]

    ``--faults-after S`` starts the injected faults S seconds after serving (so a host can configure
    first: the 1201-byte parameter list rarely survives a per-byte corruption).  ``--robot PRESET`` backs the devices with ``SimRobotPlant(SimulatedRobot(robot_preset(PRESET)), q0)``
    (one device per joint, ``--q0`` the initial shaft positions in rad); ``--min-step S`` wraps the plant in
    :class:`SteppedPlant`.  Prints ``qbmove_emulator: devices ... serving on ...`` when up, then writes the
    serving path to ``--ready-file`` (a stale one is removed at start, ours at exit), and prints
    ``qbmove_emulator: stopped; active devices: [...]`` (IDs with the motors on) on SIGTERM / SIGINT.

    Returns
    -------
    int
        0 after a signal; 2 on a configuration or startup error (one ``qbmove_emulator: ...`` line on stderr).
    """
    ap = argparse.ArgumentParser(prog='qbmove_emulator', description='qbmove firmware v6 emulator (pty or python-can)')
    ap.add_argument('--ids', type=int, nargs='+', default=[1], help='device IDs on the bus (default: 1)')
    ap.add_argument('--link', default=None, help='symlink pointing to the pty slave (e.g. /tmp/qbmove_pty)')
    ap.add_argument('--can', metavar='CHANNEL', default=None, help='serve on python-can instead of a pty')
    ap.add_argument('--can-interface', default='virtual', help='python-can interface (default: virtual)')
    ap.add_argument('--plant', choices=('auto', 'sim', 'first-order'), default='auto')
    ap.add_argument('--robot', metavar='PRESET', default=None,
                    help='simulated robot preset of soft_ilc_ros.sim.robot (e.g. exp2_3dof), one device per joint')
    ap.add_argument('--q0', type=float, nargs='+', metavar='Q', default=None,
                    help='initial shaft positions (rad), one per device (with --robot or --plant sim)')
    ap.add_argument('--min-step', type=float, default=0.0, metavar='S',
                    help='advance the plant in steps of at least S seconds (SteppedPlant; default 0 = every tick)')
    ap.add_argument('--nice', type=int, default=0, metavar='N',
                    help='lower the nice value by N at start (needs privileges; a notice if refused)')
    ap.add_argument('--ready-file', default=None, metavar='PATH',
                    help='once serving, write the serving path (link, pty slave or CAN interface:channel) to PATH')
    ap.add_argument('--drop', type=float, default=0.0, help='probability of dropping a reply')
    ap.add_argument('--corrupt', type=float, default=0.0, help='probability of corrupting each reply byte')
    ap.add_argument('--delay', type=float, default=0.0, help='extra delay (s) of delayed replies')
    ap.add_argument('--delay-prob', type=float, default=0.0, help='probability of delaying a reply')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--faults-after', type=float, default=0.0, metavar='S',
                    help='inject the faults only S seconds after start (lets a host configure first)')
    ap.add_argument('--watchdog-action', choices=('hold', 'off'), default='hold')
    args = ap.parse_args(argv)
    if args.nice:
        try:
            os.nice(-args.nice)
        except OSError as exc:                      # PermissionError included: keep running at the current value
            print(f'qbmove_emulator: --nice {args.nice}: not applied ({exc}); running at nice {os.nice(0)}',
                  file=sys.stderr, flush=True)
    if args.ready_file:
        _remove_ready_file(args.ready_file)               # stale file of an earlier run: not ready yet
    try:
        plant = _cli_plant(args)
        if not (math.isfinite(args.faults_after) and args.faults_after >= 0):
            raise ConfigError(f'--faults-after: must be a number of seconds >= 0, got {args.faults_after!r}')
        faults = Faults(drop_prob=args.drop, corrupt_prob=args.corrupt, delay=args.delay,
                        delay_prob=args.delay_prob)
        faults.validate()
        emu = QbmoveEmulator(ids=args.ids, plant=plant, plant_kind=args.plant, seed=args.seed,
                             watchdog_action=args.watchdog_action,
                             faults=faults if args.faults_after == 0 else Faults())
    except (ConfigError, OSError, QbmoveConnectionError) as exc:
        print(f'qbmove_emulator: {exc}', file=sys.stderr, flush=True)
        return 2
    try:
        if args.can:
            server = emu.serve_can(interface=args.can_interface, channel=args.can)
            where = f'CAN {args.can_interface}:{args.can}'
            ready = f'{args.can_interface}:{args.can}'
        else:
            server = emu.serve_pty(args.link)
            where = server.slave_path + (f' (link {args.link})' if args.link else '')
            ready = server.port
    except (ConfigError, OSError, QbmoveConnectionError) as exc:
        print(f'qbmove_emulator: {exc}', file=sys.stderr, flush=True)
        return 2
    stop = threading.Event()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
    try:
        plant_name = type(emu.plant).__name__
        if isinstance(emu.plant, SteppedPlant):
            plant_name = f'{type(emu.plant.plant).__name__}, min step {emu.plant.min_step:g} s'
        print(f'qbmove_emulator: devices {args.ids} ({plant_name}) serving on {where}', flush=True)
        if args.ready_file:
            try:
                _write_ready_file(args.ready_file, ready)
            except OSError as exc:
                print(f'qbmove_emulator: --ready-file {args.ready_file}: {exc}', file=sys.stderr, flush=True)
                return 2
        try:
            if args.faults_after > 0 and not stop.wait(args.faults_after):
                with emu.lock:
                    emu.faults = faults
                print(f'qbmove_emulator: faults on: {faults}', flush=True)
            while not stop.wait(0.5):
                pass
        except KeyboardInterrupt:
            pass
        with emu.lock:
            active = sorted(d.id for d in emu.devices.values() if d.active)
        print(f'qbmove_emulator: stopped; active devices: {active}', flush=True)
    finally:
        server.stop()
        if args.ready_file:
            _remove_ready_file(args.ready_file, ready)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0


if __name__ == '__main__':
    sys.exit(main())
