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
Physics behind the emulated qbmove devices: one joint per device index.

:class:`SimRobotPlant` wraps a simulated robot of the project (the planar
:class:`~soft_ilc_ros.sim.robot.SimulatedRobot` or a MuJoCo robot, the qbdelta included; device
index ``i`` <-> joint ``i``); :class:`FirstOrderPlant` is a trivial per-device test
double; :class:`SteppedPlant` advances a wrapped plant in coarser steps (less CPU per received
frame).  Plants speak radians and amperes; the firmware model converts to device ticks and
applies the encoders' 12-bit resolution (:class:`~.firmware.QbmoveEmulator` ``encoder_bits``), so
any plant is read as coarsely as the hardware; a :class:`SimRobotPlant` on a lab preset
(:func:`~soft_ilc_ros.sim.presets.robot_preset`) quantizes on the same 2 pi / 4096 grid already,
and has the motors' current limit.
"""
from __future__ import annotations

import abc
from dataclasses import dataclass
import math

import numpy as np

from soft_ilc_ros.errors import ConfigError

__all__ = ['PlantReading', 'Plant', 'FirstOrderPlant', 'SimRobotPlant', 'SteppedPlant',
           'default_plant']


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
    """
    Test double: motors follow their references with a first-order lag while powered.

    The lag ``tau`` is discretised exactly; the motors hold while off; the shaft follows
    (theta1 + theta2)/2 with lag ``shaft_tau``; currents = ``current_gain`` * (reference - theta)
    A/rad.
    """

    def __init__(self, n: int, tau: float = 0.02, shaft_tau: float = 0.05,
                 current_gain: float = 2.0):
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
    """
    A simulated robot of the project: device index i <-> joint i.

    Any robot with the interface of ``SimulatedRobot`` (:class:`~soft_ilc_ros.sim.actuator.
    ActuatedRobot`): the planar chain or the MuJoCo robots of
    :mod:`soft_ilc_ros.sim.mujoco_robot`, the qbdelta's three actuators A1-A3 included
    (:func:`~soft_ilc_ros.sim.backends.make_simulated_robot` builds either from a preset).

    Motor references (theta1, theta2) become ``r = (theta1 + theta2)/2``,
    ``d = (theta1 - theta2)/2`` for ``set_command``; the motors follow any pair of references,
    also ``theta1 < theta2`` (negative stiffness, accepted by the firmware) and ``d > d_max``.
    Unpowered motors do not follow references: while a device's motors are off its last command
    is held (the simulator has no back-drivable motor model) and references received meanwhile
    are applied when the motors are switched on.  At construction the robot rests at ``q0``
    with the motors at the static equilibrium
    (``SimulatedRobot.reset``), and that equilibrium is the held command of every joint.

    Parameters
    ----------
    robot : soft_ilc_ros.sim.robot.SimulatedRobot or soft_ilc_ros.sim.mujoco_robot.MujocoRobot
    q0 : array_like (n_joints,), optional
        Initial shaft positions (rad); default where the robot is (a fresh ``SimulatedRobot``: 0;
        a fresh qbdelta: the arms horizontal, q = ``joint_offset``).

    """

    def __init__(self, robot, q0=None):
        self.robot = robot
        self.n = int(robot.n_joints)
        q0 = np.asarray(robot.q if q0 is None else q0, dtype=float)
        robot.reset(q0)
        self.enabled = [False] * self.n
        self._pending: dict[int, tuple[float, float]] = {}
        self._direct: dict[int, tuple[float, float]] = {}   # references outside d in [0, d_max]
        self._sync_command()
        self._meas = None

    def _sync_command(self):
        """Set the held command to the robot's motor positions (after ``reset``: references)."""
        th1, th2 = np.asarray(self.robot.theta1, dtype=float), np.asarray(self.robot.theta2,
                                                                          dtype=float)
        self.r = (th1 + th2) / 2.0
        self.d = (th1 - th2) / 2.0

    @classmethod
    def from_config(cls, n_joints: int, q0=None, **config_kw):
        """Build a plant on ``SimulatedRobot(RobotConfig(n_joints, **config_kw))`` at ``q0``."""
        from soft_ilc_ros.sim.config import RobotConfig
        from soft_ilc_ros.sim.robot import SimulatedRobot
        return cls(SimulatedRobot(RobotConfig(n_joints=n_joints, **config_kw)), q0=q0)

    def set_references(self, index, theta1, theta2):
        if not self.enabled[index]:
            self._pending[index] = (float(theta1), float(theta2))
            return
        theta1, theta2 = float(theta1), float(theta2)
        self.r[index] = (theta1 + theta2) / 2.0
        d = (theta1 - theta2) / 2.0
        d_max = float(getattr(self.robot.config, 'd_max', abs(d)))
        # SimulatedRobot.set_command takes d in [0, d_max]; the firmware takes any pair of motor
        # references (cmd_set_inputs), including theta1 < theta2 (cmd_set_pos_stiff with a
        # negative stiffness).  The springs act on the actual motor positions, and the qbmove
        # spring's tau = 2 k cosh(a d) sinh(a phi) + m phi is even in d (model/spring.py), so a
        # pair outside [0, d_max] is commanded as its nearest valid d, then its motor references
        # are written as given (clamped to the position limits like set_command does).
        self.d[index] = min(max(d, 0.0), d_max)
        if (d < 0.0 or d > d_max) and hasattr(self.robot, '_ref1'):
            self._direct[index] = (theta1, theta2)
        else:
            self._direct.pop(index, None)
        self._send_command()

    def _send_command(self):
        robot = self.robot
        robot.set_command(self.r.copy(), self.d.copy())
        if not self._direct:
            return
        lo, hi = robot.config.position_limits
        ideal = (robot.config.servo_time_constant == 0.0
                 and robot.config.servo_velocity_limit == 0.0
                 and not math.isfinite(robot.motor_torque_limit()))
        for k, (th1, th2) in self._direct.items():
            robot._ref1[k] = min(hi, max(lo, th1))
            robot._ref2[k] = min(hi, max(lo, th2))
            if ideal:                     # set_command moves ideal motors at once: so here
                robot._th1[k], robot._th2[k] = robot._ref1[k], robot._ref2[k]

    def set_enabled(self, index, on):
        self.enabled[index] = bool(on)
        if on and index in self._pending:
            self.set_references(index, *self._pending.pop(index))

    def set_positions(self, index, theta1, theta2, q=None):
        """Re-place joint ``index`` at ``q`` (default (theta1 + theta2)/2), motors balanced."""
        q_all = np.array(self.robot.measure().q, dtype=float)
        q_all[index] = (theta1 + theta2) / 2.0 if q is None else q
        self.robot.reset(q_all)
        self._direct.clear()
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
        cur = np.asarray(m.motor_current, dtype=float)
        if cur.ndim == 2:
            i1, i2 = float(cur[index, 0]), float(cur[index, 1])
        else:
            i1 = i2 = float(cur[index]) / 2.0
        return PlantReading(float(m.theta1[index]), float(m.theta2[index]), float(m.q[index]), i1,
                            i2)


class SteppedPlant(Plant):
    """
    Advances the wrapped plant only in steps of at least ``min_step`` seconds.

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
            raise ConfigError('min_step: must be a finite number of seconds >= 0, got '
                              f'{min_step!r}')
        self.plant = plant
        self.n = plant.n
        self.min_step = min_step
        # s accumulated but not yet handed to the wrapped plant
        self.pending = 0.0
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
    """Build a plant: ``'sim'`` SimRobotPlant, ``'first-order'``, ``'auto'`` sim if importable."""
    if kind in ('auto', 'sim'):
        try:
            return SimRobotPlant.from_config(n)
        except (ImportError, AttributeError, TypeError, ConfigError) as exc:
            if kind == 'sim':
                raise ConfigError('plant: sim requested but soft_ilc_ros.sim.robot is not '
                                  f'usable: {exc}') from exc
    if kind in ('auto', 'first-order'):
        return FirstOrderPlant(n)
    raise ConfigError(f"plant: must be 'auto', 'sim' or 'first-order', got {kind!r}")
