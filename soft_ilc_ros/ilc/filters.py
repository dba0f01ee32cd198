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
Signal filters of the learning controller (pure numpy/scipy, no ROS).

* :class:`VelocityFilter` -- causal "dirty derivative" that estimates joint velocities from
  position-only measurements, as the paper does ("estimated through an high-pass filtering of
  the measured position", Sec. IV).  Used on-line, sample by sample.
* :func:`zero_phase_lowpass` -- non-causal Butterworth low-pass run forwards and backwards
  (filtfilt).  Used off-line as the ILC "Q-filter" on the learned update and to compute a
  zero-phase derivative of a recorded trial.
"""
from __future__ import annotations

import copy

import numpy as np
from scipy import signal

from soft_ilc_ros.errors import ConfigError

#: Longest state prediction (grid samples) of the delay-compensated law: extrapolating further
#: amplifies measurement noise.
MAX_PREDICTION = 1

__all__ = ['VelocityFilter', 'zero_phase_lowpass', 'zero_phase_derivative']


def _check_positive(name: str, value: float) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'{name}: must be a number > 0, got {value!r}') from exc
    if not np.isfinite(value) or value <= 0.0:
        raise ConfigError(f'{name}: must be a finite number > 0, got {value!r}')
    return value


class VelocityFilter:
    """
    Causal first-order filtered derivative ``v = s*wc/(s + wc) q`` per joint.

    Discretised with the backward-Euler rule, which is stable and free of ringing for every
    cutoff (``cutoff -> inf`` gives the plain backward difference)::

        v_k = (v_{k-1} + wc (q_k - q_{k-1})) / (1 + wc dt)

    Parameters
    ----------
    n_joints : int
        Number of joints (columns) filtered independently.
    dt : float
        Sample period in s (1 / control_rate).
    cutoff_hz : float
        -3 dB corner of the high-pass in Hz (``velocity_filter_cutoff``, default 15 Hz).

    """

    def __init__(self, n_joints: int, dt: float, cutoff_hz: float = 15.0):
        if int(n_joints) != n_joints or n_joints < 1:
            raise ConfigError(f'n_joints: must be an integer >= 1, got {n_joints!r}')
        self.n_joints = int(n_joints)
        self.dt = _check_positive('dt', dt)
        self.cutoff_hz = _check_positive('velocity_filter_cutoff', cutoff_hz)
        wc_dt = 2.0 * np.pi * self.cutoff_hz * self.dt
        self._a = 1.0 / (1.0 + wc_dt)                 # pole of the discrete filter
        self._b = (2.0 * np.pi * self.cutoff_hz) / (1.0 + wc_dt)
        self._q_prev = np.zeros(self.n_joints)
        self._v = np.zeros(self.n_joints)

    def reset(self, q0, qd0=None) -> None:
        """Start a new trial at rest at position ``q0`` (or with velocity ``qd0``)."""
        self._q_prev = self._vector('q0', q0)
        self._v = np.zeros(self.n_joints) if qd0 is None else self._vector('qd0', qd0)

    @property
    def q_prev(self) -> np.ndarray:
        """Return the last position sample fed (J,) (a copy)."""
        return self._q_prev.copy()

    def step(self, q) -> np.ndarray:
        """Feed one position sample (J,) and return the velocity estimate (J,)."""
        q = self._vector('q', q)
        self._v = self._a * self._v + self._b * (q - self._q_prev)
        self._q_prev = q
        return self._v.copy()

    def step_unchecked(self, q: np.ndarray) -> np.ndarray:
        """
        :meth:`step` for a position the caller has checked: a finite float array (J,).

        The control step's path (no conversion, shape or finiteness check); returns the
        filter's own state array, which the next step replaces (rebinds) but never changes.
        """
        self._v = self._a * self._v + self._b * (q - self._q_prev)
        self._q_prev = q
        return self._v

    def predict(self, dq: np.ndarray, horizon: int) -> np.ndarray:
        """
        Velocity estimate after ``horizon`` more samples, each moving the position by ``dq``.

        The closed form of ``horizon`` steps from the present state (fed ``q_prev + i dq``):
        ``v_h = a^h v + b dq (1 - a^h) / (1 - a)``, the filter left unchanged.
        """
        if horizon <= 0:
            return self._v.copy()
        ah = self._a ** int(horizon)
        return ah * self._v + (self._b * (1.0 - ah) / (1.0 - self._a)) * dq

    def filter(self, q, qd0=None) -> np.ndarray:  # noqa: A003 (the filter's own verb)
        """Run the causal filter over a record ``q`` (N, J) from ``q[0]`` (velocity ``qd0``: 0)."""
        q = np.asarray(q, dtype=float)
        if q.ndim != 2 or q.shape[1] != self.n_joints:
            raise ConfigError(f'q: expected shape (N, {self.n_joints}), got {q.shape}')
        out = np.empty_like(q)
        self.reset(q[0], qd0)
        for i in range(q.shape[0]):
            out[i] = self.step(q[i])
        return out

    def _vector(self, name, x) -> np.ndarray:
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.shape != (self.n_joints,):
            raise ConfigError(f'{name}: expected {self.n_joints} values, got shape {x.shape}')
        if not np.all(np.isfinite(x)):
            raise ConfigError(f'{name}: must be finite, got {x.tolist()}')
        return x.copy()


def zero_phase_lowpass(x, dt: float, cutoff_hz: float | None, order: int = 2) -> np.ndarray:
    """
    Zero-phase Butterworth low-pass (forward-backward, the ILC "Q-filter").

    Parameters
    ----------
    x : array_like, shape (N,) or (N, J)
        Signal(s), time-major; columns are filtered independently.
    dt : float
        Sample period in s.
    cutoff_hz : float or None
        Cutoff in Hz.  ``None`` or a cutoff at/above Nyquist returns an unfiltered copy.
    order : int
        Order of the single-pass filter (the zero-phase magnitude is its square).

    Returns
    -------
    numpy.ndarray
        Filtered copy, same shape as ``x``.  Signals shorter than 2 samples are returned as is;
        short signals use a padding shortened to fit (robust, never raises on length).

    """
    x = np.asarray(x, dtype=float)
    dt = _check_positive('dt', dt)
    if cutoff_hz is None:
        return x.copy()
    cutoff_hz = _check_positive('q_filter_cutoff', cutoff_hz)
    nyquist = 0.5 / dt
    n = x.shape[0] if x.ndim else 0
    if cutoff_hz >= nyquist or n < 2:
        return x.copy()
    sos = signal.butter(int(order), cutoff_hz / nyquist, output='sos')
    # odd padding keeps value and slope at the ends; pad about one filter time constant
    padlen = min(n - 1, max(3 * (2 * len(sos) + 1), int(np.ceil(1.0 / (cutoff_hz * dt)))))
    return signal.sosfiltfilt(sos, x, axis=0, padtype='odd', padlen=padlen)


def zero_phase_derivative(x, dt: float, cutoff_hz: float | None = None) -> np.ndarray:
    """
    Time derivative of a recorded signal without phase lag.

    Low-passes ``x`` with :func:`zero_phase_lowpass` (if ``cutoff_hz`` is given), then takes
    second-order central differences (``numpy.gradient``).
    """
    x = zero_phase_lowpass(x, dt, cutoff_hz)
    if x.shape[0] < 2:
        return np.zeros_like(x)
    return np.gradient(x, _check_positive('dt', dt), axis=0, edge_order=2 if x.shape[0] > 2 else 1)


def predict_state(velocity_filter, q, q_prev, qd, horizon: int):
    """
    State ``horizon`` samples ahead, for a law whose command acts ``horizon`` samples late.

    Constant-velocity extrapolation of the position (q + h (q - q_prev)) fed through a COPY of
    the causal velocity filter (whose last output is ``qd``), so the predicted velocity is what
    the filter will output then (the same filtered quantity the law uses without delay).
    ``horizon = 0`` returns ``(q, qd)``.

    Returns
    -------
    q_pred, qd_pred : ndarray (J,)

    """
    q = np.asarray(q, float)
    dq = q - np.asarray(q_prev, float)
    if horizon <= 0:
        return q, np.asarray(qd, float)
    if isinstance(velocity_filter, VelocityFilter) and np.array_equal(velocity_filter._q_prev, q):
        return q + horizon * dq, velocity_filter.predict(dq, horizon)     # closed form
    f = copy.copy(velocity_filter)      # step() rebinds its state arrays: a shallow copy is safe
    for i in range(1, horizon + 1):
        qd = f.step(q + i * dq)
    return q + horizon * dq, qd
