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
Transport-independent driver logic shared by the simulated and the qbmove hardware driver.

Nothing here imports rclpy: a node converts ``sensor_msgs/JointState`` messages into the plain
``names``/``positions`` lists this module works on, and the motor targets it returns back into
device calls (simulator ``set_command`` or qbmove packets).

Joint naming (ROS interface contract), for a device ``D`` (default ``qbmove<ID>``):

* ``D_shaft_joint``            -- output shaft: state (q, q', tau) and command position r
* ``D_motor_1_joint``          -- motor 1: state (theta1, current)
* ``D_motor_2_joint``          -- motor 2: state (theta2, current)
* ``D_stiffness_virtual_joint`` -- command only: stiffness preset d

The motor references follow the qbmove co-contraction convention theta1 = r + d, theta2 = r - d.

Command gate
------------
A command message is applied **all or nothing**: if any entry is invalid (unknown joint name, a
state-only joint, a duplicate name, NaN/inf, d outside [0, d_max], names/positions length
mismatch) the whole message is rejected and nothing of it reaches the motors; the returned reason
string is meant for a throttled warning.  Positions r outside the device's position limits are
clamped (and reported, not rejected).  A message may carry any subset of the devices, so several
controllers can share one driver; within a device, a message that carries only ``r`` (or only
``d``) keeps the held other value.

Hold and timeout
----------------
The last accepted command is held (zero-order hold).  When a device has received no command for
``command_timeout`` seconds (and before its first command) the driver holds the device's CURRENT
position, latched once at the moment of the timeout, with the last valid stiffness; the event is
reported exactly once per timeout.  "Current position" is the current motor-side equilibrium
r = (theta1 + theta2) / 2 as measured (:func:`hold_position`): keeping the motors where they are
stops the robot where it is (commanding r = q instead would move a loaded, deflected joint by its
spring deflection).  Every driver, and a controller that holds the robot on an abort, uses
:func:`hold_position` as the one definition of "hold".

"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Iterable, Sequence

import numpy as np

from soft_ilc_ros.errors import ConfigError

SHAFT_SUFFIX = '_shaft_joint'
MOTOR_1_SUFFIX = '_motor_1_joint'
MOTOR_2_SUFFIX = '_motor_2_joint'
STIFFNESS_SUFFIX = '_stiffness_virtual_joint'

#: Joint roles accepted in a command message.
COMMAND_ROLES = ('shaft', 'stiffness')


def hold_position(theta1, theta2) -> np.ndarray:
    """
    Motor-side equilibrium r = (theta1 + theta2) / 2 of the measured motor positions.

    This is the position a driver holds (at activation and on a command timeout) and a
    controller holds on an abort: references r equal to it, with any stiffness preset d, keep
    both motor means where they are, so a joint deflected by a load (gravity, contact) stays
    where it is.  Commanding the shaft position q instead would move a deflected joint by its
    spring deflection q - r.

    Parameters
    ----------
    theta1, theta2 : float or array_like
        Measured motor positions [rad] (one per device).

    Returns
    -------
    numpy.ndarray
        r [rad], the broadcast shape of the inputs.

    """
    return 0.5 * (np.asarray(theta1, dtype=float) + np.asarray(theta2, dtype=float))


def default_device_name(device_id: int) -> str:
    """Return the default device name ``qbmove<ID>`` of the qbmove with bus id ``device_id``."""
    return f'qbmove{int(device_id)}'


@dataclass(frozen=True)
class DeviceJoints:
    """Joint names of one device."""

    device: str
    shaft: str
    motor_1: str
    motor_2: str
    stiffness: str


def joint_names(device: str) -> DeviceJoints:
    """Joint names of device ``device`` (see module docstring)."""
    if not isinstance(device, str) or not device or any(c.isspace() for c in device):
        raise ConfigError('joints: device names must be non-empty strings without spaces, got '
                          f'{device!r}')
    return DeviceJoints(device, device + SHAFT_SUFFIX, device + MOTOR_1_SUFFIX,
                        device + MOTOR_2_SUFFIX, device + STIFFNESS_SUFFIX)


def state_joint_names(devices: Sequence[str]) -> list[str]:
    """Names published in ``joint_states``: per device shaft, motor 1, motor 2 (device order)."""
    out: list[str] = []
    for dev in devices:
        j = joint_names(dev)
        out += [j.shaft, j.motor_1, j.motor_2]
    return out


def command_joint_names(devices: Sequence[str]) -> list[str]:
    """Names of a full ``command`` message: per device shaft, stiffness (in device order)."""
    out: list[str] = []
    for dev in devices:
        j = joint_names(dev)
        out += [j.shaft, j.stiffness]
    return out


def _check_devices(devices: Sequence[str]) -> list[str]:
    devices = list(devices)
    if not devices:
        raise ConfigError('joints: at least one device is required, got []')
    for dev in devices:
        joint_names(dev)
    if len(set(devices)) != len(devices):
        raise ConfigError(f'joints: device names must be unique, got {devices}')
    return devices


def _per_device(value, n: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ConfigError(f'{name}: expected a scalar or {n} values (one per device), got shape '
                          f'{arr.shape}')
    return arr


@dataclass(frozen=True)
class CommandOutcome:
    """
    Result of feeding one command message through the gate.

    Attributes
    ----------
    ok : bool
        True if the message was applied.
    reason : str
        Why it was rejected ('' if accepted).
    devices : tuple of str
        Devices whose command the message updated.
    clamped : tuple of str
        Shaft joints whose r was clamped to the position limits.

    """

    ok: bool
    reason: str = ''
    devices: tuple = ()
    clamped: tuple = ()


@dataclass(frozen=True)
class MotorTargets:
    """
    What the driver sends to the motors this cycle (arrays of shape (J,), device order).

    ``events`` holds human-readable one-shot messages (timeout entered), to be logged once.
    """

    r: np.ndarray
    d: np.ndarray
    theta1: np.ndarray
    theta2: np.ndarray
    # bool (J,): True where the device holds its position (timeout / no command yet)
    holding: np.ndarray
    events: list = field(default_factory=list)


class CommandGate:
    """
    Validate and convert command messages into per-device (r, d) updates.

    Parameters
    ----------
    devices : sequence of str
        Device names handled by this driver.
    d_max : float or sequence of float
        Largest admissible stiffness preset d per device [rad], d in [0, d_max].
    position_limits : (2,) or (J, 2) array_like
        Lower and upper shaft position limits [rad]; r is clamped into them.

    """

    def __init__(self, devices: Sequence[str], d_max, position_limits):
        self.devices = _check_devices(devices)
        n = len(self.devices)
        self.d_max = _per_device(d_max, n, 'd_max')
        if np.any(~np.isfinite(self.d_max)) or np.any(self.d_max < 0):
            raise ConfigError(f'd_max: must be finite and >= 0, got {self.d_max.tolist()}')
        lim = np.asarray(position_limits, dtype=float)
        if lim.shape == (2,):
            lim = np.tile(lim, (n, 1))
        if lim.shape != (n, 2) or np.any(np.isnan(lim)) or np.any(lim[:, 0] > lim[:, 1]):
            raise ConfigError('position_limits: expected [lower, upper] with lower <= upper (or '
                              f'one pair per device, {n} devices), got '
                              f'{np.asarray(position_limits).tolist()}')
        self.position_limits = lim
        self._lookup: dict[str, tuple[int, str]] = {}
        for i, dev in enumerate(self.devices):
            j = joint_names(dev)
            self._lookup[j.shaft] = (i, 'shaft')
            self._lookup[j.stiffness] = (i, 'stiffness')
        self._state_only = {n_ for dev in self.devices
                            for n_ in (joint_names(dev).motor_1, joint_names(dev).motor_2)}

    def parse(self, names: Sequence[str], positions: Sequence[float]):
        """
        Check one message.

        Returns
        -------
        updates : dict[int, dict[str, float]] or None
            Per device index the new values ``{'r': ..., 'd': ...}`` (subset), None if rejected.
        outcome : CommandOutcome

        """
        names = list(names)
        positions = list(positions)
        if len(names) != len(positions):
            why = f'command has {len(names)} names but {len(positions)} positions'
            return None, CommandOutcome(False, why)
        if not names:
            return None, CommandOutcome(False, 'command carries no joints')
        updates: dict[int, dict[str, float]] = {}
        clamped: list[str] = []
        seen: set[str] = set()
        for name, value in zip(names, positions):
            if name in seen:
                return None, CommandOutcome(False, f'joint {name!r} appears twice in the command')
            seen.add(name)
            if name not in self._lookup:
                if name in self._state_only:
                    why = (f'joint {name!r} is a state-only motor joint; '
                           f'command {COMMAND_ROLES} joints')
                else:
                    why = (f'unknown joint {name!r}; this driver accepts '
                           f'{sorted(self._lookup)}')
                return None, CommandOutcome(False, why)
            try:
                value = float(value)
            except (TypeError, ValueError):
                return None, CommandOutcome(False,
                                            f'joint {name!r}: position {value!r} is not a number')
            if not math.isfinite(value):
                why = f'joint {name!r}: position must be finite, got {value}'
                return None, CommandOutcome(False, why)
            idx, role = self._lookup[name]
            if role == 'stiffness':
                dmax = float(self.d_max[idx])
                if not 0.0 <= value <= dmax:
                    return None, CommandOutcome(
                        False,
                        f'joint {name!r}: stiffness preset d must be in [0, {dmax:g}] rad, got '
                        f'{value:g}')
                updates.setdefault(idx, {})['d'] = value
            else:
                lo, hi = self.position_limits[idx]
                r = min(max(value, lo), hi)
                if r != value:
                    clamped.append(name)
                updates.setdefault(idx, {})['r'] = r
        devs = tuple(self.devices[i] for i in sorted(updates))
        return updates, CommandOutcome(True, '', devs, tuple(clamped))


class DriverCore:
    """
    Command gate + hold-last-command + command timeout for one driver.

    Parameters
    ----------
    devices, d_max, position_limits :
        See :class:`CommandGate`.
    command_timeout : float
        Seconds without a command after which a device holds its current position; 0 disables
        the timeout (the last command is held forever).
    initial_d : float or sequence, optional
        Stiffness preset held before the first command (default 0).

    Notes
    -----
    ``now`` arguments are seconds on one monotonic clock chosen by the caller.  Not thread-safe:
    a node calling :meth:`on_command` and :meth:`step` from different threads must hold a lock.

    """

    def __init__(self, devices: Sequence[str], d_max, position_limits, command_timeout: float,
                 initial_d=0.0):
        self.gate = CommandGate(devices, d_max, position_limits)
        self.devices = self.gate.devices
        n = len(self.devices)
        command_timeout = float(command_timeout)
        if not math.isfinite(command_timeout) or command_timeout < 0:
            raise ConfigError('command_timeout: must be >= 0 s (0 = never), '
                              f'got {command_timeout}')
        self.command_timeout = command_timeout
        self._r = np.zeros(n)
        self._d = _per_device(initial_d, n, 'initial_d').copy()
        if np.any(self._d < 0) or np.any(self._d > self.gate.d_max):
            raise ConfigError(f'initial_d: must be in [0, d_max={self.gate.d_max.tolist()}], got '
                              f'{self._d.tolist()}')
        self._last_cmd = np.full(n, -math.inf)     # time of the last accepted command per device
        # holding the latched position (no command yet / timeout)
        self._holding = np.ones(n, dtype=bool)
        # hold position latched for the current hold episode
        self._latched = np.zeros(n, dtype=bool)
        self._ever = np.zeros(n, dtype=bool)
        self.accepted_count = 0
        self.rejected_count = 0

    def on_command(self, names: Sequence[str], positions: Sequence[float],
                   now: float) -> CommandOutcome:
        """Feed one command message (all-or-nothing, see module docstring)."""
        updates, outcome = self.gate.parse(names, positions)
        if updates is None:
            self.rejected_count += 1
            return outcome
        for idx, vals in updates.items():
            if 'r' in vals:
                self._r[idx] = vals['r']
            if 'd' in vals:
                self._d[idx] = vals['d']
            # an explicit r ends a hold; so does a d-only command once the hold position is latched
            # (the latched position then is the commanded r).  A d-only command before anything was
            # latched keeps holding, and step() latches the current position.
            if 'r' in vals or self._latched[idx]:
                self._holding[idx] = False
                self._latched[idx] = False
            self._last_cmd[idx] = now
            self._ever[idx] = True
        self.accepted_count += 1
        return outcome

    def step(self, now: float, r_current: Sequence[float]) -> MotorTargets:
        """
        Motor targets for this cycle.

        Parameters
        ----------
        now : float
            Monotonic time [s].
        r_current : (J,) array_like
            Current measured motor-side equilibrium :func:`hold_position` per device [rad]
            (NaN where no measurement is available: the last r is held); latched as the hold
            position when a device times out (or before its first command).

        """
        r_meas = np.asarray(r_current, dtype=float)
        events: list[str] = []
        lim = self.gate.position_limits
        for i, dev in enumerate(self.devices):
            timed_out = (self.command_timeout > 0 and self._ever[i] and not self._holding[i]
                         and now - self._last_cmd[i] >= self.command_timeout)
            if timed_out:
                self._holding[i] = True
                self._latched[i] = False
                events.append(f'{dev}: no command for {now - self._last_cmd[i]:.3f} s '
                              f'(command_timeout {self.command_timeout:g} s): holding current '
                              'position')
            if self._holding[i] and not self._latched[i]:
                ri = float(r_meas[i]) if math.isfinite(r_meas[i]) else float(self._r[i])
                self._r[i] = min(max(ri, lim[i, 0]), lim[i, 1])
                self._latched[i] = True
        r = self._r.copy()
        d = self._d.copy()
        return MotorTargets(r=r, d=d, theta1=r + d, theta2=r - d, holding=self._holding.copy(),
                            events=events)

    def hold_present(self) -> None:
        """Hold every device where it is from the next :meth:`step` on (until its next command)."""
        self._holding[:] = True
        self._latched[:] = False

    @property
    def held_command(self) -> tuple[np.ndarray, np.ndarray]:
        """Return copies of the (r, d) currently held."""
        return self._r.copy(), self._d.copy()


def motor_positions(r: Iterable[float], d: Iterable[float]) -> tuple[np.ndarray, np.ndarray]:
    """theta1 = r + d, theta2 = r - d (qbmove co-contraction convention)."""
    r = np.asarray(r, dtype=float)
    d = np.asarray(d, dtype=float)
    return r + d, r - d
