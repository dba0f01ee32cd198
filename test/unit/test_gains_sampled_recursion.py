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

"""The fast sampled synthesis against plain, sequential evaluations of the same formulas."""
import numpy as np
import pytest
from scipy.linalg import expm

from soft_ilc_ros.ilc.gains import JointModel, synthesize
from soft_ilc_ros.ilc.gains_sampled import (delayed_law, fold_servo, riccati_discrete,
                                            riccati_discrete_n, servo_discretize, solve_sampled,
                                            zoh_discretize)
from soft_ilc_ros.ilc.trajectory import PaperExp2Cosine, PaperExp2Stiffness
from soft_ilc_ros.model import QbmoveSpring

I, BETA = 0.005, 0.02
Q = np.diag([1.0, 0.01])
RTOL = 1e-9


def plain_riccati(Ad, Bd, Qd, Nd, Rd):
    """Return P (n+1, k, k), K (n+1, k): the backward recursion, one stage after the other."""
    n, k = Bd.shape
    P = np.zeros((n + 1, k, k))
    K = np.zeros((n + 1, k))
    for i in range(n - 1, -1, -1):
        a, b, q, nn, r = Ad[i], Bd[i], Qd[i], Nd[i], Rd[i]
        Pn = P[i + 1]
        g = a.T @ Pn @ b + nn                          # Ad^T P Bd + Nd
        den = r + b @ Pn @ b
        K[i] = g / den                                  # (18) sampled
        P[i] = q + a.T @ Pn @ a - np.outer(g, g) / den  # (19) sampled
    return P, K


def random_joints(rng, M, n, coarse=False):
    """Return time-varying joint models (15) of M systems over n stages (random stiffness)."""
    sig = rng.uniform(0.3, 4.0, size=(M, 1)) * (1.0 + 0.4 * np.sin(
        np.linspace(0.0, rng.uniform(5.0, 40.0), n)[None, :] + rng.uniform(0, 6, (M, 1))))
    inertia = rng.uniform(5e-4, 0.04, size=(M, 1))
    if coarse:                                   # a very stiff, light joint: omega h ~ 3
        sig[0] = 900.0
        inertia[0] = 5e-4
    A = np.zeros((M, n, 2, 2))
    A[..., 0, 1] = 1.0
    A[..., 1, 0] = -sig / inertia
    A[..., 1, 1] = -rng.uniform(0.005, 0.05, size=(M, 1)) / inertia
    B = np.zeros((M, n, 2))
    B[..., 1] = sig / inertia
    return A, B


def rel(x, y):
    return float(np.max(np.abs(x - y)) / np.max(np.abs(y)))


@pytest.mark.parametrize('n', [1, 2, 5, 37, 5003])
@pytest.mark.parametrize('T', [0.0, 0.01])
def test_fast_recursion_is_the_plain_recursion(n, T):
    """Chunked composition, multi-level chunk ends, padding: the plain recursion to 1e-9."""
    rng = np.random.default_rng(n + int(1e3 * T))
    M = 2
    A, B = random_joints(rng, M, n)
    R = np.array([[0.3], [5.0]])
    h = 1e-3 * (1.0 + 0.01 * rng.standard_normal(n))[None, :]      # a non-uniform grid too
    if T > 0.0:
        model = servo_discretize(A, B, Q, R, h, T)
        P, K = riccati_discrete_n(*model)
    else:
        model = zoh_discretize(A, B, Q, R, h)
        P, K = riccati_discrete(*model)
    k = model[0].shape[-1]
    assert P.shape == (M, n + 1, k, k) and K.shape == (M, n + 1, k)
    for m in range(M):
        Pr, Kr = plain_riccati(*(x[m] for x in model))
        assert rel(P[m], Pr) <= RTOL and rel(K[m], Kr) <= RTOL
        assert np.all(P[m, -1] == 0.0) and np.all(K[m, -1] == 0.0)
    # the one-pass path of the synthesis: same model, same recursion, gain folded on the error
    Ad, Bd, P2, K2 = solve_sampled(A, B, Q, R, h, T)
    for m in range(M):
        Pr, Kr = plain_riccati(*(x[m] for x in model))
        assert rel(P2[m], Pr[:, :2, :2]) <= RTOL
        assert rel(K2[m], fold_servo(Kr) if T > 0.0 else Kr) <= RTOL
    if T > 0.0:
        np.testing.assert_allclose(Ad, model[0][..., :2, :2], rtol=1e-14, atol=0.0)
        np.testing.assert_allclose(Bd, model[1][..., :2] + model[0][..., :2, 2], rtol=1e-14)
    else:
        np.testing.assert_array_equal(Ad, model[0])
        np.testing.assert_array_equal(Bd, model[1])


@pytest.mark.parametrize('chunk', [1, 3, 64])
def test_recursion_does_not_depend_on_the_chunk_length(chunk):
    rng = np.random.default_rng(7)
    A, B = random_joints(rng, 1, 700)
    model = servo_discretize(A, B, Q, 2.0, 5e-3, 0.01)
    Pr, Kr = plain_riccati(*(x[0] for x in model))
    P, K = riccati_discrete_n(*model, chunk=chunk)
    assert rel(P[0], Pr) <= RTOL and rel(K[0], Kr) <= RTOL


def van_loan_servo(A, B, Qw, R, h, T):
    """Return the servo-lag model ``x = [e; m]`` and its exact sampled cost by one dense expm."""
    F = np.zeros((4, 4))
    F[:2, :2], F[:2, 2] = A, B
    F[2, 2], F[2, 3] = -1.0 / T, 1.0 / T
    W = np.zeros((4, 4))
    W[:2, :2], W[3, 3] = Qw, R
    X = np.zeros((8, 8))
    X[:4, :4], X[:4, 4:], X[4:, 4:] = -F.T, W, F
    E = expm(X * h)
    Phi = E[4:, 4:]
    Wd = Phi.T @ E[:4, 4:]
    return Phi[:3, :3], Phi[:3, 3], Wd[:3, :3], Wd[:3, 3], Wd[3, 3]


def test_discretisation_is_elementwise_and_exact_on_coarse_steps():
    """
    Series, closed forms and the group property: each stage is the dense expm, whatever its mix.

    One batch mixes fine steps (series, group property at the Gauss-Legendre nodes) with a coarse
    stiff joint (``omega h ~ 3``: trigonometric form, closed form at every node) and a servo much
    faster than the period; every stage equals its own one-stage evaluation bit for bit and the
    Van Loan exponential to the quadrature's accuracy.
    """
    rng = np.random.default_rng(3)
    A, B = random_joints(rng, 3, 40, coarse=True)
    h = np.r_[np.full(20, 2e-3), np.full(20, 5e-3)][None, :]
    for T in (0.01, 1e-4):
        got = servo_discretize(A, B, Q, 1.5, h, T)
        for m, k in ((0, 3), (0, 33), (1, 5), (2, 39)):
            one = servo_discretize(A[m, k][None], B[m, k][None], Q, 1.5, h[0, k], T)
            for x, y in zip(got, one):
                np.testing.assert_array_equal(x[m, k], y[0])
            if T == 0.01 and m > 0:              # GL error (h/T)^10 negligible on fine joints
                ref = van_loan_servo(A[m, k], B[m, k], Q, 1.5, h[0, k], T)
                for x, y in zip(got, ref):
                    np.testing.assert_allclose(x[m, k], y, rtol=1e-9,
                                               atol=1e-12 * np.abs(y).max())
    got = zoh_discretize(A, B, Q, 1.5, h)
    for m, k in ((0, 3), (0, 33), (1, 5)):
        one = zoh_discretize(A[m, k][None], B[m, k][None], Q, 1.5, h[0, k])
        for x, y in zip(got, one):
            np.testing.assert_array_equal(x[m, k], y[0])


def test_synthesis_delay_law_is_the_plain_prediction_with_the_servo_model():
    """
    K_delay of the servo-lag synthesis: the delay-free gain times the model prediction.

    ``[K_e | K_u,0 .. K_u,L-1]`` with ``K_e(k) = K_k+L Phi(k+L, k)``,
    ``K_u,j(k) = K_k+L Phi(k+L, k+j+1) Bd_k+j`` evaluated one sample after the other, and K_on
    (the gain on the error of the servo-state optimum) from the plain 3-state recursion.
    """
    model = JointModel(I, BETA, 0.0, QbmoveSpring())
    ref = PaperExp2Cosine(2, duration=3.0).sample(500.0)
    d = PaperExp2Stiffness(2).evaluate(ref.t)
    L = 2
    gains = synthesize([model] * 2, ref, d, Q, R=[3.0, 1.0], synthesis='sampled',
                       loop_delay_samples=L, servo_time_constant=0.01)
    for g in gains:
        Am, Bm = 0.5 * (g.A[:-1] + g.A[1:]), 0.5 * (g.B[:-1] + g.B[1:])
        servo = servo_discretize(Am[None], Bm[None], Q, g.R, np.diff(ref.t)[None], 0.01)
        Pr, Kr = plain_riccati(*(x[0] for x in servo))
        assert rel(g.K_on, fold_servo(Kr)) <= RTOL
        assert rel(g.S, Pr[:, :2, :2]) <= RTOL
        N = ref.n_samples
        want = np.zeros((N, 2 + L))
        for k in range(N - L):
            v = g.K_on[k + L].copy()
            for j in range(L - 1, -1, -1):
                want[k, 2 + j] = v @ g.Bd[k + j]
                v = v @ g.Ad[k + j]
            want[k, :2] = v
        np.testing.assert_allclose(g.K_delay, want, rtol=1e-12, atol=1e-14)
        np.testing.assert_array_equal(delayed_law(g.Ad, g.Bd, g.K_on, L), g.K_delay)
