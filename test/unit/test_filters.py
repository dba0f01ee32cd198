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

"""Velocity filter (causal dirty derivative) and zero-phase Q-filter against analytic truth."""
import numpy as np
import pytest

from soft_ilc_ros.errors import ConfigError
from soft_ilc_ros.ilc.filters import VelocityFilter, zero_phase_derivative, zero_phase_lowpass


def test_velocity_filter_tracks_ramp_exactly_after_transient():
    dt, v = 0.005, np.array([0.3, -1.2])
    f = VelocityFilter(2, dt, cutoff_hz=15.0)
    t = np.arange(400) * dt
    q = t[:, None] * v
    qd = f.filter(q)
    # backward-Euler dirty derivative has zero steady-state error on a ramp
    np.testing.assert_allclose(qd[-1], v, rtol=1e-9)
    assert abs(qd[1, 0]) < abs(v[0])          # starts from rest: first sample is a lagged estimate


def test_velocity_filter_frequency_response_matches_discrete_transfer_function():
    dt, fc, f_sig = 0.001, 10.0, 3.0
    filt = VelocityFilter(1, dt, cutoff_hz=fc)
    t = np.arange(int(4.0 / dt)) * dt
    q = np.sin(2 * np.pi * f_sig * t)[:, None]
    qd = filt.filter(q)[:, 0]
    wc = 2 * np.pi * fc
    z = np.exp(1j * 2 * np.pi * f_sig * dt)
    # v_k (1 + wc dt) = v_{k-1} + wc (q_k - q_{k-1})
    H = wc * (1 - 1 / z) / (1 + wc * dt - 1 / z)
    expected = np.abs(H) * np.sin(2 * np.pi * f_sig * t + np.angle(H))
    tail = t > 1.0
    np.testing.assert_allclose(qd[tail], expected[tail], atol=1e-6)


def test_velocity_filter_is_per_joint_and_validates():
    f = VelocityFilter(2, 0.01, 20.0)
    f.reset([0.0, 0.0])
    a = f.step([0.1, 0.0])
    assert a[1] == 0.0 and a[0] > 0
    with pytest.raises(ConfigError, match='expected 2 values'):
        f.step([0.1])
    with pytest.raises(ConfigError, match='finite'):
        f.step([np.nan, 0.0])
    with pytest.raises(ConfigError, match='velocity_filter_cutoff'):
        VelocityFilter(1, 0.01, cutoff_hz=-1)


def test_zero_phase_lowpass_has_no_lag_and_attenuates_high_frequency():
    dt = 0.005
    t = np.arange(0, 4, dt)
    slow = np.sin(2 * np.pi * 0.5 * t)
    fast = 0.2 * np.sin(2 * np.pi * 30 * t)
    y = zero_phase_lowpass(np.c_[slow + fast, slow], dt, cutoff_hz=4.0)
    mid = (t > 0.5) & (t < 3.5)
    # low frequency passes with (almost) unit gain and no phase lag, 30 Hz is removed
    assert np.max(np.abs(y[mid, 0] - slow[mid])) < 0.01
    assert np.max(np.abs(y[mid, 1] - slow[mid])) < 0.01
    # endpoints keep value (odd padding)
    assert abs(y[0, 1] - slow[0]) < 0.01


def test_zero_phase_lowpass_edge_cases():
    x = np.arange(5.0)[:, None]
    np.testing.assert_array_equal(zero_phase_lowpass(x, 0.01, None), x)
    np.testing.assert_array_equal(zero_phase_lowpass(x, 0.01, 100.0), x)      # >= Nyquist
    y = zero_phase_lowpass(x, 0.01, 2.0)                                        # short signal ok
    assert y.shape == x.shape and np.all(np.isfinite(y))
    assert zero_phase_lowpass(np.ones((1, 2)), 0.01, 2.0).shape == (1, 2)
    with pytest.raises(ConfigError, match='q_filter_cutoff'):
        zero_phase_lowpass(x, 0.01, 0.0)


def test_zero_phase_derivative_of_polynomial():
    dt = 0.005
    t = np.arange(0, 2 + dt / 2, dt)
    q = 0.074 * t**5 - 0.393 * t**4 + 0.589 * t**3                     # (27)
    qd = 5 * 0.074 * t**4 - 4 * 0.393 * t**3 + 3 * 0.589 * t**2
    est = zero_phase_derivative(q[:, None], dt, cutoff_hz=15.0)[:, 0]
    assert np.max(np.abs(est - qd)) < 5e-3


@pytest.mark.parametrize('horizon', [0, 1, 2, 5, 12])
def test_velocity_filter_prediction_closed_form_equals_stepping(horizon):
    """predict(dq, h): the filter stepped h times on q + i dq, in closed form, state unchanged."""
    from soft_ilc_ros.ilc.filters import predict_state
    rng = np.random.default_rng(horizon)
    vf = VelocityFilter(3, 0.002, 15.0)
    vf.reset(np.zeros(3))
    for q in np.cumsum(rng.normal(0.0, 1e-3, (40, 3)), axis=0):
        qd = vf.step_unchecked(np.array(q))
    q_now, dq = vf.q_prev, rng.normal(0.0, 1e-3, 3)
    stepped = VelocityFilter(3, 0.002, 15.0)
    stepped.reset(q_now, qd)
    truth = qd.copy()
    for i in range(1, horizon + 1):
        truth = stepped.step(q_now + i * dq)
    np.testing.assert_allclose(vf.predict(dq, horizon), truth, rtol=1e-12, atol=1e-15)
    q_pred, qd_pred = predict_state(vf, q_now, q_now - dq, qd, horizon)
    np.testing.assert_allclose(q_pred, q_now + horizon * dq, rtol=0, atol=1e-15)
    np.testing.assert_allclose(qd_pred, truth, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(vf.q_prev, q_now)          # the filter itself untouched
    fresh = VelocityFilter(3, 0.002, 15.0)
    fresh.reset(q_now, qd)
    np.testing.assert_array_equal(vf.step(q_now + dq), fresh.step(q_now + dq))


def test_step_unchecked_is_step_for_checked_input():
    a, b = VelocityFilter(2, 0.005, 10.0), VelocityFilter(2, 0.005, 10.0)
    for q in np.linspace([0.0, 1.0], [0.3, -0.2], 30):
        np.testing.assert_array_equal(a.step(q), b.step_unchecked(np.array(q)))
