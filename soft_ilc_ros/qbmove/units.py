"""Unit conversions and conventions of the official qbmove driver.

* position: ``ticks * pi / 2**(15 - res)`` rad (res from the parameter table; default 1 -> pi/16384);
  the firmware counts 65536 internal ticks per turn and reports ``internal >> res``;
* currents: mA on the wire, A in the API;
* motor references: ``theta1 = r + d``, ``theta2 = r - d``; stiffness preset ``|theta1 - theta2| / 2 <= d_max``;
* velocity: finite difference + exponential smoothing ``v = (1 - a) v_old + a (dx/dt)``, a = 0.2.
"""
from __future__ import annotations

import math

import numpy as np

DEFAULT_RESOLUTION = 1
DEFAULT_POSITION_LIMIT_TICKS = 15000            # +-15000 communication ticks (res 1: +-2.876 rad)
DEFAULT_MAX_STIFFNESS_TICKS = 3000              # communication ticks (res 1: 0.575 rad)
ACTIVATION_LIMIT_INTERNAL = 26000               # firmware refuses ACTIVATE beyond this (internal ticks)
INTERNAL_TICKS_PER_TURN = 65536
DEFAULT_VELOCITY_SMOOTHING = 0.2


def rad_per_tick(resolution: int = DEFAULT_RESOLUTION) -> float:
    """Radians per communication tick for sensor resolution ``resolution`` (0..15)."""
    return math.pi / 2 ** (15 - int(resolution))


def ticks_to_rad(ticks, resolution: int = DEFAULT_RESOLUTION):
    """Communication ticks -> rad (scalar or array)."""
    return np.asarray(ticks, dtype=float) * rad_per_tick(resolution) if np.ndim(ticks) else \
        float(ticks) * rad_per_tick(resolution)


def rad_to_ticks(rad, resolution: int = DEFAULT_RESOLUTION):
    """rad -> nearest communication tick, saturated to int16 (scalar int or int array)."""
    t = np.clip(np.rint(np.asarray(rad, dtype=float) / rad_per_tick(resolution)), -32768, 32767)
    return t.astype(int) if np.ndim(rad) else int(t)


def internal_to_ticks(internal: int, resolution: int = DEFAULT_RESOLUTION) -> int:
    """Firmware internal count (65536/turn) -> communication ticks (arithmetic right shift by res)."""
    return int(internal) >> int(resolution)


def ticks_to_internal(ticks: int, resolution: int = DEFAULT_RESOLUTION) -> int:
    """Communication ticks -> firmware internal count."""
    return int(ticks) << int(resolution)


def ma_to_a(ma):
    """Milliampere -> ampere."""
    return np.asarray(ma, dtype=float) / 1000.0 if np.ndim(ma) else float(ma) / 1000.0


def motor_references(r: float, d: float) -> tuple[float, float]:
    """theta1 = r + d, theta2 = r - d."""
    return r + d, r - d


def clamp_command(r: float, d: float, d_max: float, limits) -> tuple[float, float]:
    """Clamp (r, d) so that |d| <= d_max and both motor references lie in their limits.

    ``limits`` = ((lo1, hi1), (lo2, hi2)) in rad.  The stiffness preset ``d`` is kept (up to d_max)
    and ``r`` is moved: theta1 = r + d in [lo1, hi1] and theta2 = r - d in [lo2, hi2].  If the
    limits cannot hold both at this d, d is reduced to the largest feasible value.
    """
    (lo1, hi1), (lo2, hi2) = limits
    d = max(-d_max, min(d_max, float(d)))
    r_lo, r_hi = max(lo1 - d, lo2 + d), min(hi1 - d, hi2 + d)
    if r_lo > r_hi:                      # limits too narrow for this d: shrink it
        half = max(0.0, min(hi1 - lo2, hi2 - lo1) / 2.0)
        d = math.copysign(min(abs(d), half), d)
        r_lo, r_hi = max(lo1 - d, lo2 + d), min(hi1 - d, hi2 + d)
    return min(max(float(r), r_lo), r_hi), d


def stiffness_preset(theta1: float, theta2: float, max_stiffness: float) -> float:
    """Normalised stiffness preset |theta1 - theta2| / (2 max_stiffness) of the official driver."""
    return abs(theta1 - theta2) / (2.0 * max_stiffness) if max_stiffness > 0 else 0.0


class VelocityEstimator:
    """Finite difference + exponential smoothing, like the official qb_device driver.

    ``v_k = (1 - a) v_{k-1} + a (x_k - x_{k-1}) / (t_k - t_{k-1})`` with smoothing factor ``a``
    (default 0.2); the first sample yields zero velocity.
    """

    def __init__(self, n: int, smoothing: float = DEFAULT_VELOCITY_SMOOTHING):
        if not 0.0 < smoothing <= 1.0:
            from soft_ilc_ros.errors import ConfigError
            raise ConfigError(f'velocity_smoothing: must be in (0, 1], got {smoothing!r}')
        self.a = float(smoothing)
        self.n = n
        self.reset()

    def reset(self) -> None:
        self._x = None
        self._t = None
        self.v = np.zeros(self.n)

    def update(self, x, t: float) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if self._x is not None and t > self._t:
            self.v = (1.0 - self.a) * self.v + self.a * (x - self._x) / (t - self._t)
        self._x, self._t = x.copy(), t
        return self.v.copy()
