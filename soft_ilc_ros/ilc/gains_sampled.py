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
Sampled-data gain synthesis: the discrete-time counterpart of (17)-(19) for the real loop.

The controller measures ``e_k = e(t_k)`` at the grid instants and its command is held (zero-order
hold) on ``[t_k, t_k+1)``; a real loop applies it ``L`` samples late (``loop_delay_samples``,
L = 1 over ROS and on the bus).  Per joint (index dropped) the synthesis uses the same linearised
model (15) as the continuous one -- ``A(t), B(t)`` from ``sigma(t)``, same ``Q``, ``R``::

    e_k+1 = Ad_k e_k + Bd_k u_k,  Ad_k = exp(A h_k),  Bd_k = int_0^h_k exp(A s) ds B    ZOH
    W_k   = int_0^h_k M(s)^T blkdiag(Q, R) M(s) ds = [[Qd, Nd], [Nd^T, Rd]]        (17) sampled
    P_k   = Qd + Ad^T P Ad - (Ad^T P Bd + Nd) (Rd + Bd^T P Bd)^-1 (.)^T          (19) sampled
    K_k   = (Rd + Bd^T P Bd)^-1 (Bd^T P Ad + Nd^T),   P = P_k+1,  P_N-1 = 0       (18) sampled

with ``M(s) = [[exp(A s), int_0^s exp(A t) dt B], [0, 1]]`` (the exact cost (17) of a held input,
Van Loan), ``A, B`` frozen at the midpoint of each interval, ``u = r0 - r`` as in (14), and
``P_k -> S(t_k)``, ``K_k -> K_on(t_k)`` of (18)-(19) as ``h -> 0``, to first order in h (the
gain of a held input is smaller: on Exp 1, 13 % at 5 ms, 0.3 % at 0.1 ms; P and S agree within
0.05 %).

One-sample (L-sample) command delay.  The input acting on ``[t_k, t_k+1)`` was decided at
``t_k-L``; the delayed loop is the augmented system ``z_k = [e_k; u_k, ..., u_k+L-1]`` whose
decision is ``u_k+L``.  Its stage cost does not depend on the decision, and ``e_k+L`` is fixed by
``z_k`` (the model prediction ``e_k+L|k = Phi(k+L, k) e_k + sum_j Phi(k+L, k+j+1) Bd_k+j u_k+j``),
so the backward Riccati recursion of the augmented problem has the closed-form solution::

    u_k+L  =  -K_k+L e_k+L|k                                                 (augmented optimum)
           =  -K_e(k) e_k - sum_j K_u,j(k) u_k+j,   K_e(k) = K_k+L Phi(k+L, k),
                                                    K_u,j(k) = K_k+L Phi(k+L, k+j+1) Bd_k+j

i.e. the delay-free sampled gain applied to the state predicted for the sample where the command
acts; the closed loop of the frozen coefficients has the spectrum of ``Ad - Bd K`` plus L zeros.

Design of the on-line law (24).  ``JointGains.K_on`` of the sampled synthesis is ``K_k``, indexed
by the sample where the command acts: the law stays ``r(t_a) = r_ff(t_a) + K_on(t_a) e(t_a)`` with
``e(t_a)`` the error predicted ``lead = L`` samples ahead, which is how the trial engine already
runs a delayed loop, so no extra gain enters (24) and the same ``K_on`` serves every delay.  The
prediction is the engine's: it runs the causal velocity filter forward, consistent with the
filtered velocity the law sees, whereas the model prediction above assumes the true velocity;
with it the law is the exact optimum of the delayed sampled problem.  For an engine that measures
the velocity and does not predict, ``JointGains.K_delay`` holds that optimum in measured form
``[K_e | K_u,0 .. K_u,L-1]``, indexed by the measurement sample:
``r_fb(t_k+L) = K_e(k) e_k - sum_j K_u,j(k) r_fb(t_k+j)`` with ``r_fb = r - r_ff`` the feedback
part of the commands already sent (``u = -r_fb`` once the learned feedforward absorbs ``r0``).

Derived quantities.  ``K_doff`` is (22) and (16), (21) are evaluated with the continuous
``B(t)`` of (15), as in the paper.  ``K_poff`` is the free element ``Gamma`` of ``ker B^T`` in
(22) (Proposition 4 holds for any): a slowly varying error follows the input one to one at rest
(``e_p = u``), so the update ``r_ff^k+1 = r^k + K_off e^k`` scales it per trial by
``(1 - K_poff) / (1 + K_pon)``; the paper's design keeps this below 1 through ``K_pon > 0``,
which the sampled optimum loses for light, stiff joints at coarse periods (``sigma h / I``
large: ``K_pon <= 0``, the learning then diverges slowly at low frequency).  The sampled
synthesis therefore picks ``K_poff`` so that this static factor equals that of (23) on the
cost-to-go ``P`` (``P -> S``, with ``K_pon* = sigma P21 / (I R)`` the limit of ``K_pon``),
clipped to ``[0, 1 + eps]``; as ``h -> 0`` it tends to (23).  ``delta`` is
``max_k sigma_k |K_pon,k|`` (9)/(10): a constant measured error is predicted as itself, so the
static position gain of the law is ``K_pon``.  :func:`loop_spectral_radius` gives the
frozen-coefficient spectral radius of the sampled loop with its delay.

Motor servo lag (``servo_time_constant`` T > 0).  The command reaches the spring through the
motor's first-order position servo ``m' = (u - m) / T`` (the simulators' servo,
:mod:`soft_ilc_ros.sim.actuator`; 10 ms on the qbmove), ~30 deg of phase at 10 Hz, more than the
delay itself.  :func:`servo_discretize` gives the exact ZOH model of ``x = [e; m]`` with the cost
of (17) on e and R on the command; :func:`riccati_discrete_n` solves its recursion (P_N-1 = 0), and
as the law (24) measures e but not m, :func:`fold_servo` maps the full-state optimum
``u = -K_e e - K_m m`` onto the error, ``K_on = K_e / (1 + K_m)`` (the motor follows its command,
``m = u``, at the frequencies the learning acts on).  T = 0 is the delay-only design exactly; as
T -> 0 the gains tend to it at first order in T.  ``K_poff`` keeps the static factor of (23) with
the stationary ``K_pon*`` of (19), ``P`` of the servo model having no such limit, and ``delta``
uses the folded stationary gain of the servo model.  :func:`servo_loop_spectral_radius` is the
frozen loop of the servo model under ``K_on``.

Numerics.  ``exp(A s)`` of (15) (``A = [[0, 1], [a21, a22]]``, ``B = [0, b]``) in closed form
(:func:`_phi`: ``sin(y)/y``, ``cos(y) - 1`` and their hyperbolic forms as the series in
``x2 = (mu^2 + a21) s^2`` they are, summed to rounding for ``|x2| <= 0.1``) and the cost integrals
by Gauss-Legendre, 3 points (relative error ~(2 |lambda| h)^6 / 10^6) and 5 for the servo model;
the nodes other than ``h/2`` and the offsets ``h|x|/2`` follow from the group property
``Phi(a + d) = Phi(a) Phi(d)`` (:func:`_phi_gl`).  All samples and joints are evaluated as arrays,
in blocks that stay in the cache, element by element (a value never depends on the other
samples, joints or the blocking).  The recursion (:func:`_riccati_layout`) composes the stage maps
exactly inside chunks of ~sqrt(N)/4 stages, all chunks at once, one array operation per matrix
entry; the P at the chunk ends follows from the chunk maps, composed in groups of ~L^(1/3) and
recursively (:func:`_chunk_ends`); the recursion then runs inside all chunks at once
(:func:`_sweep`).  The synthesis evaluates the model directly in that chunk layout
(:func:`solve_sampled`).  Checked against the plain sequential recursion and the dense Van Loan
exponential (test/unit/test_gains_sampled_recursion.py); 3 joints x 20 s x 1 kHz take a few tens
of ms with or without the servo model (bench/bench_gains.py).
"""
from __future__ import annotations

import math

import numpy as np

from soft_ilc_ros.errors import ConfigError

__all__ = ['zoh_discretize', 'riccati_discrete', 'stationary_gain', 'delayed_law',
           'solve_sampled', 'delayed_loop_matrix', 'loop_spectral_radius', 'validate_delay',
           'MAX_LOOP_DELAY',
           'servo_discretize', 'riccati_discrete_n', 'stationary_gain_n', 'fold_servo',
           'servo_loop_spectral_radius', 'validate_servo_time_constant']

#: largest loop delay (samples) accepted by the sampled synthesis
MAX_LOOP_DELAY = 50

_GL_X, _GL_W = np.polynomial.legendre.leggauss(3)


def validate_delay(loop_delay_samples, name: str = 'loop_delay_samples') -> int:
    """Return ``loop_delay_samples`` as an int in [0, MAX_LOOP_DELAY]."""
    try:
        ok = (int(loop_delay_samples) == loop_delay_samples
              and not isinstance(loop_delay_samples, bool))
    except (TypeError, ValueError):
        ok = False
    if not ok or not 0 <= int(loop_delay_samples) <= MAX_LOOP_DELAY:
        raise ConfigError(f'{name}: must be an integer in [0, {MAX_LOOP_DELAY}] (samples), '
                          f'got {loop_delay_samples!r}')
    return int(loop_delay_samples)


def validate_servo_time_constant(T, name: str = 'servo_time_constant') -> float:
    """Return ``T`` (s) as a float in [0, 1] (0 = no servo lag in the model)."""
    try:
        x = float(T)
    except (TypeError, ValueError):
        x = float('nan')
    if isinstance(T, bool) or not 0.0 <= x <= 1.0:
        raise ConfigError(f'{name}: must be a number in [0, 1] (s), got {T!r}')
    return x


def _phi(a21, a22, s):
    """
    Return ``exp(A s)`` and ``int_0^s exp(A t) dt [0, 1]^T`` for ``A = [[0, 1], [a21, a22]]``.

    The entries ``p11, p12, p21, p22, g1, g2`` (arrays broadcast from the inputs).  With
    ``mu = a22 / 2``, ``x2 = (mu^2 + a21) s^2`` and ``y = sqrt|x2|``,
    ``exp(A s) = exp(mu s) [(1 + cm1) I + s shc (A - mu I)]`` where ``shc = sinh(y) / y`` or
    ``sin(y) / y`` and ``cm1 = cosh(y) - 1`` or ``cos(y) - 1`` (sign of x2).  Both are entire in
    x2, ``shc = sum x2^j / (2j+1)!``, ``cm1 = sum_(j>0) x2^j / (2j)!``: summed to rounding where
    ``|x2| <= 0.1`` (the usual case, ``|x2| ~ (omega s)^2``), from the trigonometric forms
    elsewhere (element by element, so a value never depends on the other elements).
    """
    mu = 0.5 * a22                              # trace / 2
    x2 = (mu * mu + a21) * s * s                # (discriminant) s^2, sign decides cosh / cos
    small = np.abs(x2) <= _SERIES_X2
    if small.all():
        shc, cm1 = _shc_cm1_series(x2)
    else:
        y = np.sqrt(np.abs(x2))
        ys = np.where(y < 1e-4, 1.0, y)
        pos = x2 >= 0.0
        shc = np.where(pos, np.sinh(ys), np.sin(ys)) / ys
        cm1 = np.where(pos, 2.0 * np.sinh(0.5 * y) ** 2, -2.0 * np.sin(0.5 * y) ** 2)
        if small.any():
            s_shc, s_cm1 = _shc_cm1_series(x2)
            shc, cm1 = np.where(small, s_shc, shc), np.where(small, s_cm1, cm1)
    f = s * shc
    em1 = np.expm1(mu * s)
    ex = 1.0 + em1
    mf = mu * f
    p12 = ex * f
    # int_0^s p12 = (p22 - 1 - a22 p12) / a21, written without the O(1) cancellation
    g1 = (ex * (cm1 - mf) + em1) / a21
    return ex * (1.0 + cm1 - mf), p12, a21 * p12, ex * (1.0 + cm1 + mf), g1, p12


#: |x2| up to which :func:`_phi` sums the series (6 terms after the first: error < 1e-19)
_SERIES_X2 = 0.1
_SERIES_TERMS = 6


def _shc_cm1_series(x2):
    """Return ``sum_j x2^j / (2j+1)!`` and ``sum_(j>0) x2^j / (2j)!`` (Horner, |x2| <= 0.1)."""
    J = _SERIES_TERMS
    shc = 1.0 / math.factorial(2 * J + 1)
    cm1 = 1.0 / math.factorial(2 * J + 2)
    for j in range(J - 1, -1, -1):
        shc = shc * x2 + 1.0 / math.factorial(2 * j + 1)
        cm1 = cm1 * x2 + 1.0 / math.factorial(2 * j + 2)
    return shc, cm1 * x2


def _phi_gl(a21, a22, h, xs):
    """
    Return :func:`_phi` at ``s = h`` and at the nodes ``s = h (1 + x) / 2`` of a symmetric rule.

    Closed forms only at ``h / 2`` and at the offsets ``h |x| / 2``; the rest by the group
    property ``Phi(a + d) = Phi(a) Phi(d)``, ``Gam(a + d) = Gam(a) + Phi(a) Gam(d)`` with
    ``Phi(-d) = Phi(d)^-1``, ``Gam(-d) = -Phi(-d) Gam(d)``.  Returns ``(at_h, [at_node, ...])``,
    each the 6 entries of :func:`_phi`.  Coarse steps (``|lambda| h > 2`` for an eigenvalue of
    A, where ``Phi(-d)`` would mix growing and decaying modes) take the closed form at every
    node (element by element).
    """
    half = _phi(a21, a22, 0.5 * h)

    def compose(a, d):
        e11, e12, e21, e22, eg1, eg2 = a
        d11, d12, d21, d22, dg1, dg2 = d
        return (e11 * d11 + e12 * d21, e11 * d12 + e12 * d22, e21 * d11 + e22 * d21,
                e21 * d12 + e22 * d22, eg1 + e11 * dg1 + e12 * dg2, eg2 + e21 * dg1 + e22 * dg2)

    offsets = {}
    nodes = []
    for x in xs:
        if x == 0.0:
            nodes.append(half)
            continue
        if abs(x) not in offsets:
            d11, d12, d21, d22, g1, g2 = d = _phi(a21, a22, 0.5 * h * abs(x))
            det = d11 * d22 - d12 * d21
            i11, i12, i21, i22 = d22 / det, -d12 / det, -d21 / det, d11 / det    # Phi(-d)
            offsets[abs(x)] = (d, (i11, i12, i21, i22, -(i11 * g1 + i12 * g2),
                                   -(i21 * g1 + i22 * g2)))
        nodes.append(compose(half, offsets[abs(x)][0 if x > 0 else 1]))
    at_h = compose(half, half)
    coarse = np.maximum(np.abs(a22), np.sqrt(np.abs(a21))) * h > 2.0
    if coarse.any():
        def pick(direct, grouped):
            return tuple(np.where(coarse, u, v) for u, v in zip(direct, grouped))
        at_h = pick(_phi(a21, a22, h), at_h)
        nodes = [pick(_phi(a21, a22, 0.5 * h * (1.0 + x)), nd) for x, nd in zip(xs, nodes)]
    return at_h, nodes


#: samples per block of the discretisation (arrays that stay in the cache)
_BLOCK = 16384


def _discretize(A, B, Q, R, h, T, n_gl, name, layout=None):
    """
    Return the entries of the ZOH model and cost (T = 0) or of the servo-lag model (T > 0).

    Checks the structure of (15), then evaluates :func:`_zoh_block` / :func:`_servo_block` on
    blocks of ``_BLOCK`` samples (element by element: the blocks do not change any value).
    Returns ``(shape, Ad, Bd, Qd, Nd, Rd)`` with the matrices as nested lists of arrays of
    ``shape`` (``Ad``, ``Qd`` k x k, ``Bd``, ``Nd`` k).  ``layout`` (optional) maps every input
    array of ``A.shape[:-2]`` to another arrangement of its samples (:func:`_layout`); the
    entries are then returned in it.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    if A.shape[-2:] != (2, 2) or B.shape[-1:] != (2,) or A.shape[:-2] != B.shape[:-1]:
        raise ValueError(f'{name}: shapes A {A.shape}, B {B.shape} do not match '
                         f'(..., 2, 2), (..., 2)')
    if (np.any(A[..., 0, 0] != 0.0) or np.any(A[..., 0, 1] != 1.0) or np.any(B[..., 0] != 0.0)
            or not np.all(A[..., 1, 0] < 0.0)):
        raise ValueError(f'{name}: A must be [[0, 1], [a21 < 0, a22]] and B [0, b] (15)')
    shape = A.shape[:-2]
    h = np.broadcast_to(np.asarray(h, dtype=float), shape)
    R = np.broadcast_to(np.asarray(R, dtype=float), shape)
    if not np.all(h > 0):
        raise ValueError(f'{name}: hold intervals must be > 0')
    ins = (A[..., 1, 0], A[..., 1, 1], B[..., 1], h, R)
    if layout is not None:
        fills = (-1.0, 0.0, 0.0, float(h.flat[0]) if h.size else 1.0, 1.0)   # valid stages
        ins = [layout(x, fill) for x, fill in zip(ins, fills)]
        shape = ins[0].shape
    flat = [np.ascontiguousarray(x).reshape(-1) for x in ins]
    q = (float(Q[0, 0]), float(Q[0, 1]), float(Q[1, 1]))
    xg, wg = np.polynomial.legendre.leggauss(int(n_gl))
    if T > 0.0:
        c = 1.0 / T
        a21, a22 = flat[0], flat[1]
        det = c * (a22 + c) - a21               # det(A + I/T) > 0 unless -1/T is a pole of (15)
        if not np.all(np.abs(det) > 1e-9 * (c * c - a21)):
            raise ConfigError('servo_time_constant: -1/T is (nearly) a pole of the joint model '
                              '(15); the servo-lag synthesis needs a different time constant')

        def block(a21, a22, b, h, R):
            return _servo_block(a21, a22, b, h, R, q, c, xg, wg)
    else:
        def block(a21, a22, b, h, R):
            return _zoh_block(a21, a22, b, h, R, q, xg, wg)
    size = flat[0].size
    out = None
    for i0 in range(0, size, _BLOCK):
        res = block(*(x[i0:i0 + _BLOCK] for x in flat))
        if out is None:
            out = [np.empty(size) for _ in res]
        for o, r in zip(out, res):
            o[i0:i0 + _BLOCK] = r
    if out is None:                             # no samples
        out = [np.empty(0) for _ in block(*(np.ones(1) for _ in flat))]
    out = [x.reshape(shape) for x in out]
    k = 3 if T > 0.0 else 2
    it = iter(out)
    Ad = [[next(it) for _ in range(k)] for _ in range(k)]
    Bd = [next(it) for _ in range(k)]
    Qd = [[None] * k for _ in range(k)]
    for i in range(k):
        for j in range(i, k):
            Qd[i][j] = Qd[j][i] = next(it)
    Nd = [next(it) for _ in range(k)]
    return shape, Ad, Bd, Qd, Nd, next(it)


def _stack(shape, X):
    """Return the nested list of arrays ``X`` (k x k or k) as one array ``shape + (k, k)``."""
    if isinstance(X[0], list):
        out = np.empty(shape + (len(X), len(X[0])))
        for i, row in enumerate(X):
            for j, x in enumerate(row):
                out[..., i, j] = x
        return out
    out = np.empty(shape + (len(X),))
    for i, x in enumerate(X):
        out[..., i] = x
    return out


def _zoh_block(a21, a22, b, h, R, q, xg, wg):
    """Entries of :func:`zoh_discretize` on one block (1-D arrays): Ad, Bd, Qd (upper), Nd, Rd."""
    (p11, p12, p21, p22, g1, g2), at_nodes = _phi_gl(a21, a22, h, xg)
    q11, q12, q22 = q
    Qd11 = Qd12 = Qd22 = Nd1 = Nd2 = 0.0
    Rd = R * h
    for node, wi in zip(at_nodes, wg):          # Gauss-Legendre on [0, h]
        w = 0.5 * h * wi
        f11, f12, f21, f22, c1, c2 = node
        c1, c2 = b * c1, b * c2
        # Q M: rows of Q times the columns [Phi | Gamma]
        t11, t12 = q11 * f11 + q12 * f21, q11 * f12 + q12 * f22
        t21, t22 = q12 * f11 + q22 * f21, q12 * f12 + q22 * f22
        u1, u2 = q11 * c1 + q12 * c2, q12 * c1 + q22 * c2
        Qd11 = Qd11 + w * (f11 * t11 + f21 * t21)
        Qd12 = Qd12 + w * (f11 * t12 + f21 * t22)
        Qd22 = Qd22 + w * (f12 * t12 + f22 * t22)
        Nd1 = Nd1 + w * (f11 * u1 + f21 * u2)
        Nd2 = Nd2 + w * (f12 * u1 + f22 * u2)
        Rd = Rd + w * (c1 * u1 + c2 * u2)
    return p11, p12, p21, p22, b * g1, b * g2, Qd11, Qd12, Qd22, Nd1, Nd2, Rd


def _servo_block(a21, a22, b, h, R, q, c, xg, wg):
    """Entries of :func:`servo_discretize` on one block: Ad, Bd, Qd (upper), Nd, Rd."""
    at_h, at_nodes = _phi_gl(a21, a22, h, xg)
    fast = c * h > 2.0                           # a fast servo: no division by a tiny exp
    hs = np.where(fast, 0.0, h) if fast.any() else h
    a_half = np.exp(-0.5 * c * hs)               # exp(-s / T) by the same group property
    a_off = {abs(x): np.exp(-0.5 * c * hs * abs(x)) for x in xg if x != 0.0}
    a_nodes = [a_half if x == 0.0 else (a_half * a_off[x] if x > 0 else a_half / a_off[-x])
               for x in xg]
    if fast.any():
        a_half = np.where(fast, np.exp(-0.5 * c * h), a_half)
        a_nodes = [np.where(fast, np.exp(-0.5 * c * h * (1.0 + x)), al)
                   for x, al in zip(xg, a_nodes)]
    bd = b / (c * (a22 + c) - a21)              # b / det(A + I/T)
    ac = a22 + c

    def parts(phi, al):
        p11, p12, p21, p22, g1, g2 = phi
        pa = p22 - al
        lam1 = bd * (ac * p12 - pa)             # (A + I/T)^-1 (Phi - a I) B
        lam2 = bd * (c * pa - a21 * p12)
        return p11, p12, p21, p22, b * g1, b * g2, lam1, lam2

    al = a_half * a_half
    p11, p12, p21, p22, g1, g2, l1, l2 = parts(at_h, al)
    q11, q12, q22 = q
    W = {}                                      # upper triangle of the 4 x 4 cost, elementwise
    for phi, a_s, wi in zip(at_nodes, a_nodes, wg):
        f11, f12, f21, f22, c1, c2, m1, m2 = parts(phi, a_s)
        r1 = (f11, f12, m1, c1 - m1)            # e(s) = [r1; r2] [e0; m0; u]
        r2 = (f21, f22, m2, c2 - m2)
        w = 0.5 * h * wi
        if q12 == 0.0:                          # w Q [r1; r2]
            w1, w2 = w * q11, w * q22
            u1, u2 = [w1 * x for x in r1], [w2 * y for y in r2]
        else:
            u1 = [w * (q11 * x + q12 * y) for x, y in zip(r1, r2)]
            u2 = [w * (q12 * x + q22 * y) for x, y in zip(r1, r2)]
        for i in range(4):
            for j in range(i, 4):
                term = r1[i] * u1[j] + r2[i] * u2[j]
                W[i, j] = W[i, j] + term if (i, j) in W else term
    z = np.zeros_like(h)
    return (p11, p12, l1, p21, p22, l2, z, z, al, g1 - l1, g2 - l2, 1.0 - al,
            W[0, 0], W[0, 1], W[0, 2], W[1, 1], W[1, 2], W[2, 2], W[0, 3], W[1, 3], W[2, 3],
            W[3, 3] + R * h)


def zoh_discretize(A, B, Q, R, h):
    """
    Discretise (15) with a zero-order hold and the exact sampled cost of (17).

    Parameters
    ----------
    A : (..., 2, 2) array
        ``[[0, 1], [a21, a22]]`` with ``a21 < 0`` (the structure of (15)).
    B : (..., 2) array
        ``[0, b]``.
    Q : (2, 2) array
        State weight of (17).
    R : float or array broadcasting to ``A.shape[:-2]``
        Input weight of (17).
    h : float or array broadcasting to ``A.shape[:-2]``
        Hold intervals (s), > 0.

    Returns
    -------
    Ad : (..., 2, 2) ; Bd : (..., 2) ; Qd : (..., 2, 2) ; Nd : (..., 2) ; Rd : (...)
        ``e_k+1 = Ad e_k + Bd u_k`` and the stage cost
        ``e^T Qd e + 2 e^T Nd u + Rd u^2 = int (e^T Q e + R u^2) dt`` over the interval.

    """
    shape, Ad, Bd, Qd, Nd, Rd = _discretize(A, B, Q, R, h, 0.0, len(_GL_X), 'zoh_discretize')
    return _stack(shape, Ad), _stack(shape, Bd), _stack(shape, Qd), _stack(shape, Nd), Rd


def riccati_discrete(Ad, Bd, Qd, Nd, Rd):
    """
    Solve the backward discrete Riccati recursion (19, sampled) from ``P_N-1 = 0``.

    Stage ``k`` maps ``t_k`` to ``t_k+1``, for ``M`` independent systems (joints).

    Parameters
    ----------
    Ad : (M, N-1, 2, 2) array
        State transition of each stage.
    Bd : (M, N-1, 2) array
        Input matrix of each stage.
    Qd : (M, N-1, 2, 2) array
        State weight of each stage.
    Nd : (M, N-1, 2) array
        State-input weight of each stage.
    Rd : (M, N-1) array
        Input weight of each stage (> 0).

    Returns
    -------
    P : (M, N, 2, 2)
        Cost-to-go matrices on the grid, ``P[:, -1] = 0``.
    K : (M, N, 2)
        Optimal feedback ``u_k = -K_k e_k``; ``K[:, -1] = 0`` (no stage left at ``t_f``).

    Notes
    -----
    Solved by :func:`_riccati` (stage maps composed chunk by chunk, then the recursion inside
    all chunks at once).

    """
    return _riccati(Ad, Bd, Qd, Nd, Rd, None, 'riccati_discrete')


def stationary_gain(Ad, Bd, Qd, Nd, Rd, max_doublings: int = 64):
    """
    Return the stationary gain ``K_inf`` (..., n) of the sampled problem with frozen coefficients.

    Each stage ``(Ad, Bd, Qd, Nd, Rd)`` is treated as a time-invariant problem and its algebraic
    Riccati equation ``P = Qbar + Abar^T P (I + b b^T P)^-1 Abar`` (notation of
    :func:`riccati_discrete`) is solved by the doubling algorithm: with ``W = I + G H``::

        A' = A W^-1 A,   G' = G + A W^-1 G A^T,   H' = H + A^T H W^-1 A

    from ``A = Abar, G = b b^T, H = Qbar``; ``H`` after ``m`` doublings is the cost-to-go of
    ``2^m`` stages, so it converges quadratically to ``P``.  ``K_inf`` is the limit of the gain
    ``K_k`` of :func:`riccati_discrete` far from ``t_f`` (no terminal layer of ``P_N-1 = 0``).
    """
    Ad, Bd, Qd, Nd = (np.asarray(x, dtype=float) for x in (Ad, Bd, Qd, Nd))
    Rd = np.asarray(Rd, dtype=float)
    A = Ad - np.einsum('...i,...j->...ij', Bd, Nd) / Rd[..., None, None]
    H = Qd - np.einsum('...i,...j->...ij', Nd, Nd) / Rd[..., None, None]
    b = Bd / np.sqrt(Rd)[..., None]
    G = np.einsum('...i,...j->...ij', b, b)
    eye = np.eye(A.shape[-1])
    for _ in range(max_doublings):
        Wi = _inv(eye + G @ H)
        WA = Wi @ A                                        # W^-1 A
        H_next = H + np.swapaxes(A, -1, -2) @ H @ WA
        G = G + A @ (Wi @ G) @ np.swapaxes(A, -1, -2)
        A = A @ WA
        step = np.abs(H_next - H).max(axis=(-1, -2)) / np.abs(H_next).max(axis=(-1, -2))
        H = 0.5 * (H_next + np.swapaxes(H_next, -1, -2))
        if np.all(step <= 1e-12):                          # quadratic convergence: done
            break
    PB = np.einsum('...ij,...j->...i', H, Bd)
    den = Rd + np.einsum('...i,...i->...', Bd, PB)
    return (np.einsum('...i,...ij->...j', PB, Ad) + Nd) / den[..., None]


def delayed_law(Ad, Bd, K, L: int):
    """
    Return the measured-form gains of the L-sample-delay optimum (module notes).

    Parameters
    ----------
    Ad : (N-1, 2, 2) array
        ZOH state transition of one joint.
    Bd : (N-1, 2) array
        ZOH input matrix of one joint.
    K : (N, 2)
        Delay-free sampled gains ``K_k``.
    L : int
        Delay in samples (>= 0).

    Returns
    -------
    numpy.ndarray
        (N, 2 + L): ``[K_e(k) | K_u,0(k) .. K_u,L-1(k)]``, the law
        ``u_k+L = -K_e e_k - sum_j K_u,j u_k+j``; rows whose command would act after ``t_f``
        are 0.  ``L = 0`` gives ``K``.

    """
    L = validate_delay(L)
    Ad = np.asarray(Ad, dtype=float)
    Bd = np.asarray(Bd, dtype=float)
    K = np.asarray(K, dtype=float)
    N = K.shape[0]
    out = np.zeros((N, 2 + L))
    if L == 0:
        out[:] = K
        return out
    n = N - L                                   # rows k = 0 .. N-1-L have a command inside
    if n <= 0:
        return out
    # row vector v = K_k+L Phi(k+L, k+j+1), built backwards over j = L-1 .. 0
    v = [K[L:, 0], K[L:, 1]]                    # K_k+L
    for j in range(L - 1, -1, -1):
        a, b = Ad[j:j + n], Bd[j:j + n]         # stage k + j
        out[:n, 2 + j] = v[0] * b[:, 0] + v[1] * b[:, 1]
        v = [v[0] * a[:, 0, 0] + v[1] * a[:, 1, 0], v[0] * a[:, 0, 1] + v[1] * a[:, 1, 1]]
    out[:n, 0], out[:n, 1] = v
    return out


def delayed_loop_matrix(Ad, Bd, K_e, K_u=None):
    """
    Return the closed-loop matrices of the frozen-coefficient sampled loop with its delay.

    ``z_k = [e_k; u_k .. u_k+L-1]`` with ``u_k+L = -K_e e_k - sum_j K_u,j u_k+j``; ``L`` is the
    number of columns of ``K_u``; ``L = 0`` gives ``Ad - Bd K_e``.

    Parameters
    ----------
    Ad : (n, 2, 2) array
        ZOH state transitions.
    Bd : (n, 2) array
        ZOH input matrices.
    K_e : (n, 2) array
        Gains on the error.
    K_u : (n, L) array or None
        Gains on the inputs already decided (``None``: L = 0).

    Returns
    -------
    numpy.ndarray
        (n, 2 + L, 2 + L).

    """
    Ad = np.asarray(Ad, dtype=float)
    Bd = np.asarray(Bd, dtype=float)
    K_e = np.asarray(K_e, dtype=float)
    n = Ad.shape[0]
    K_u = np.zeros((n, 0)) if K_u is None else np.asarray(K_u, dtype=float).reshape(n, -1)
    L = K_u.shape[1]
    if L == 0:
        return Ad - np.einsum('ni,nj->nij', Bd, K_e)
    Z = np.zeros((n, 2 + L, 2 + L))
    Z[:, :2, :2] = Ad
    Z[:, :2, 2] = Bd                            # u_k acts now
    for j in range(L - 1):
        Z[:, 2 + j, 3 + j] = 1.0                # the queue shifts by one sample
    Z[:, 1 + L, :2] = -K_e                      # the new decision enters last
    Z[:, 1 + L, 2:] -= K_u
    return Z


def loop_spectral_radius(Ad, Bd, K_e, K_u=None) -> np.ndarray:
    """Spectral radius (n,) of :func:`delayed_loop_matrix` (< 1: the frozen loop is stable)."""
    return np.max(np.abs(np.linalg.eigvals(delayed_loop_matrix(Ad, Bd, K_e, K_u))), axis=-1)


# ------------------------------------------------------------------------ motor servo lag
def servo_discretize(A, B, Q, R, h, T, n_gl: int = 5):
    """
    Discretise (15) driven through the first-order motor servo, with the exact sampled cost.

    The command ``u`` (held on the interval) reaches the spring through the motor position
    ``m``, ``m' = (u - m) / T`` (the servo of the simulators and the qbmove,
    :mod:`soft_ilc_ros.sim.actuator`), and ``e' = A e + B m``; the state is ``x = [e; m]``::

        m(s) = u + (m_0 - u) a(s),   a(s) = exp(-s / T)
        e(s) = Phi(s) e_0 + Lam(s) m_0 + (Gam(s) - Lam(s)) u
        Lam(s) = int_0^s Phi(s - t) B a(t) dt = (A + I/T)^-1 (Phi(s) - a(s) I) B

    so ``Ad = [[Phi(h), Lam(h)], [0, a(h)]]``, ``Bd = [Gam(h) - Lam(h); 1 - a(h)]`` (exact), and
    the cost of (17) over the interval, ``int (e^T Q e + R u^2) dt`` (R on the command, as in
    (17) without lag), by ``n_gl``-point Gauss-Legendre (relative error ~(h / T)^(2 n_gl)).

    Parameters
    ----------
    A, B, Q, R, h
        As in :func:`zoh_discretize`.
    T : float
        Servo time constant (s), > 0.
    n_gl : int
        Gauss-Legendre points of the cost integrals.

    Returns
    -------
    Ad : (..., 3, 3) ; Bd : (..., 3) ; Qd : (..., 3, 3) ; Nd : (..., 3) ; Rd : (...)
        ``x_k+1 = Ad x_k + Bd u_k`` and the stage cost ``x^T Qd x + 2 x^T Nd u + Rd u^2``.

    """
    T = float(T)
    if not T > 0.0:
        raise ValueError(f'servo_discretize: T must be > 0, got {T!r}')
    shape, Ad, Bd, Qd, Nd, Rd = _discretize(A, B, Q, R, h, T, n_gl, 'servo_discretize')
    return _stack(shape, Ad), _stack(shape, Bd), _stack(shape, Qd), _stack(shape, Nd), Rd


def riccati_discrete_n(Ad, Bd, Qd, Nd, Rd, chunk: int | None = None):
    """
    Solve the backward discrete Riccati recursion of an n-state, single-input model.

    The n-state form of :func:`riccati_discrete` (same conventions, ``P_N-1 = 0``, same solver
    :func:`_riccati`); ``chunk`` sets the chunk length (default ``~sqrt(N) / 4``).

    Returns
    -------
    P : (M, N, n, n) ; K : (M, N, n)

    """
    return _riccati(Ad, Bd, Qd, Nd, Rd, chunk, 'riccati_discrete_n')


def _riccati(Ad, Bd, Qd, Nd, Rd, chunk, name):
    """Solve the recursion of :func:`riccati_discrete` / :func:`riccati_discrete_n` (arrays)."""
    Ad, Bd, Qd, Nd = (np.asarray(x, dtype=float) for x in (Ad, Bd, Qd, Nd))
    Rd = np.asarray(Rd, dtype=float)
    k = Ad.shape[2]
    return _riccati_entries([[Ad[..., i, j] for j in range(k)] for i in range(k)],
                            [Bd[..., i] for i in range(k)],
                            [[Qd[..., i, j] for j in range(k)] for i in range(k)],
                            [Nd[..., i] for i in range(k)], Rd, chunk, name)


def _layout(M, n, chunk=None):
    """
    Return the chunk length ``m``, the number of chunks ``C`` and the chunk layout of (M, n).

    ``lay(x, fill)`` maps (M, n) to (m, M, C), ``[p, j, c] = x[j, c m + p]`` (step p of every
    chunk contiguous; the ``C m - n`` places after ``t_f`` hold ``fill``).
    """
    m = min(n, chunk or max(4, min(64, int(round(math.sqrt(n) / 4.0)))))
    C = -(-n // m)

    def lay(x, fill):
        buf = np.empty((M, C * m))
        buf[:, :n] = x
        buf[:, n:] = fill
        return np.ascontiguousarray(buf.reshape(M, C, m).transpose(2, 0, 1))

    return m, C, lay


def _unlay(x, n):
    """Inverse of the chunk layout of :func:`_layout`: (m, M, C) -> (M, n)."""
    m, M, C = x.shape
    return x.transpose(1, 2, 0).reshape(M, C * m)[:, :n]


def _riccati_entries(Ad, Bd, Qd, Nd, Rd, chunk, name, keep=None):
    """
    Solve the recursion of :func:`riccati_discrete` for k states given as entries.

    ``Ad, Qd`` are k x k and ``Bd, Nd`` k nested lists of (M, n) arrays, ``Rd`` (M, n); moved to
    the chunk layout (:func:`_layout`) and solved by :func:`_riccati_layout`.  Returns ``P``
    (M, n+1, keep, keep) (``keep`` leading states, default all) and ``K`` (M, n+1, k).
    """
    Rd = np.asarray(Rd, dtype=float)
    if not np.all(Rd > 0):
        raise ValueError(f'{name}: Rd must be > 0')
    M, n = Rd.shape
    k = len(Bd)
    m, C, lay = _layout(M, n, chunk)
    Pl, Kl = _riccati_layout([[lay(x, 0.0) for x in row] for row in Ad],
                             [lay(x, 0.0) for x in Bd],
                             [[lay(x, 0.0) for x in row] for row in Qd],
                             [lay(x, 0.0) for x in Nd], lay(Rd, 1.0), n)
    return _assemble(Pl, Kl, n, k if keep is None else keep)


def _assemble(Pl, Kl, n, keep):
    """P (M, n+1, keep, keep) and K (M, n+1, k) from the layout entries, ``P_N-1 = K_N-1 = 0``."""
    m, M, C = Kl[0].shape
    P = np.zeros((M, n + 1, keep, keep))
    for i in range(keep):
        for j in range(i, keep):
            P[:, :n, i, j] = P[:, :n, j, i] = _unlay(Pl[i][j], n)
    K = np.zeros((M, n + 1, len(Kl)))
    for j, x in enumerate(Kl):
        K[:, :n, j] = _unlay(x, n)
    return P, K


def _riccati_layout(Ad, Bd, Qd, Nd, Rd, n):
    """
    Return the entries of ``P_k`` and ``K_k`` in the chunk layout (m, M, C) of :func:`_layout`.

    The cross term is eliminated and the input scaled to unit weight (``Abar = Ad - Bd Nd^T / Rd``,
    ``Qbar = Qd - Nd Nd^T / Rd``, ``b = Bd / sqrt(Rd)``), so that stage ``k`` is the map
    ``P_k = F_k(P_k+1) = Qbar + Abar^T (P - P b b^T P / (1 + b^T P b)) Abar`` of ``P = P_k+1``;
    the places after ``t_f`` are identity stages (``Abar = I``, ``b = 0``, ``Qbar = 0``).  The
    maps of all chunks are composed (:func:`_chunk_maps`), the P at every chunk end follows from
    the chunk maps (:func:`_chunk_ends`), and the recursion itself then runs inside all chunks at
    once (:func:`_sweep`); every step is one array operation per matrix entry over all chunks and
    systems.  ``K_k = (Rd + Bd^T P Bd)^-1 (Bd^T P Ad + Nd^T)`` with ``P = P_k+1`` on all samples
    at once.
    """
    k = len(Bd)
    m, M, C = Rd.shape
    p0 = n - (C - 1) * m                        # first place after t_f in the last chunk
    sq = np.sqrt(Rd)
    nr = [x / Rd for x in Nd]
    Ab = [[Ad[i][j] - Bd[i] * nr[j] for j in range(k)] for i in range(k)]          # Abar
    Qb = [[None] * k for _ in range(k)]
    for i in range(k):
        for j in range(i, k):
            Qb[i][j] = Qb[j][i] = Qd[i][j] - Nd[i] * nr[j]
    fb = [x / sq for x in Bd]                                                       # b
    for i in range(k):
        fb[i][p0:, :, C - 1] = 0.0
        for j in range(k):
            Ab[i][j][p0:, :, C - 1] = float(i == j)
            if j >= i:
                Qb[i][j][p0:, :, C - 1] = 0.0

    def stage(p):
        return ([[x[p] for x in row] for row in Ab], [x[p] for x in fb],
                [[x[p] for x in row] for row in Qb])

    maps = _chunk_maps(stage, m, k)
    ends = _chunk_ends(*(np.stack([np.stack(r, -1) for r in X], -2) for X in maps))
    P = _sweep(stage, m, k, [[ends[..., i, j] for j in range(k)] for i in range(k)])

    def after(x):                                # P_k+1 at the place of stage k
        y = np.empty_like(x)
        y[:-1] = x[1:]
        y[-1, :, :-1] = x[0, :, 1:]
        y[-1, :, -1] = 0.0                       # P_N-1 = 0 (or an identity stage after t_f)
        return y

    Pn = [[None] * k for _ in range(k)]
    for i in range(k):
        for j in range(i, k):
            Pn[i][j] = Pn[j][i] = after(P[i][j])
    PB = [_dot(Pn[i], Bd) for i in range(k)]
    den = Rd + _dot(Bd, PB)
    K = [(_dot(PB, [Ad[i][j] for i in range(k)]) + Nd[j]) / den for j in range(k)]
    return P, K


def solve_sampled(A, B, Q, R, h, T: float = 0.0):
    """
    Return the joint ZOH model, the cost-to-go and the gain of the sampled synthesis.

    :func:`zoh_discretize` (``T = 0``) or :func:`servo_discretize` (``T > 0``) and the recursion
    (:func:`riccati_discrete`, :func:`riccati_discrete_n`) in one pass on the matrix entries,
    evaluated directly in the chunk layout of the recursion (:func:`_layout`).  With the servo
    lag, ``Ad, Bd`` are still the joint's ZOH model (``Phi(h)``, ``Gam(h) = (Gam - Lam) + Lam``),
    ``P`` the error block of the cost-to-go and ``K`` the gain on the error (:func:`fold_servo`).

    Parameters
    ----------
    A : (M, N-1, 2, 2) array
        Joint models (15) of the stages.
    B : (M, N-1, 2) array
        Their input matrices.
    Q, R, h, T
        As in :func:`servo_discretize` (``T = 0``: no servo lag).

    Returns
    -------
    Ad : (M, N-1, 2, 2) ; Bd : (M, N-1, 2) ; P : (M, N, 2, 2) ; K : (M, N, 2)

    """
    T = float(T)
    A = np.asarray(A, dtype=float)
    M, n = A.shape[:2]
    m, C, lay = _layout(M, n)
    name = 'servo_discretize' if T > 0.0 else 'zoh_discretize'
    shape, Ad, Bd, Qd, Nd, Rd = _discretize(A, B, Q, R, h, T, 5 if T > 0.0 else len(_GL_X), name,
                                            layout=lay)
    if not np.all(Rd > 0):
        raise ValueError(f'riccati_discrete{"_n" if T > 0.0 else ""}: Rd must be > 0')
    Pl, Kl = _riccati_layout(Ad, Bd, Qd, Nd, Rd, n)
    P, K = _assemble(Pl, Kl, n, 2)
    if T > 0.0:
        Bd = [Bd[i] + Ad[i][2] for i in range(2)]
        K = fold_servo(K)
    Ad2 = np.empty((M, n, 2, 2))
    Bd2 = np.empty((M, n, 2))
    for i in range(2):
        Bd2[..., i] = _unlay(Bd[i], n)
        for j in range(2):
            Ad2[..., i, j] = _unlay(Ad[i][j], n)
    return Ad2, Bd2, P, K


def _dot(x, y):
    """Return ``sum_i x_i y_i`` of two lists of arrays."""
    acc = x[0] * y[0]
    for a, b in zip(x[1:], y[1:]):
        acc += a * b
    return acc


def _step(J, E, f, Q):
    """
    Return ``w = J b``, ``s = 1 / (1 + b^T w)`` and ``Qbar + Abar^T (J - s w w^T) Abar``.

    One stage map applied to ``J`` (entries as lists of arrays, elementwise); ``E, f, Q`` are
    the stage's ``Abar, b, Qbar``.
    """
    k = len(f)
    w = [_dot(J[i], f) for i in range(k)]
    s = 1.0 / (1.0 + _dot(f, w))
    sw = [s * x for x in w]
    Y = [[None] * k for _ in range(k)]
    for i in range(k):
        for j in range(i, k):
            Y[i][j] = Y[j][i] = J[i][j] - sw[i] * w[j]
    cols = [[E[r][j] for r in range(k)] for j in range(k)]
    Z = [[_dot(Y[i], cols[j]) for j in range(k)] for i in range(k)]            # Y Abar
    out = [[None] * k for _ in range(k)]
    for i in range(k):
        for j in range(i, k):
            out[i][j] = out[j][i] = _dot(cols[i], [Z[r][j] for r in range(k)]) + Q[i][j]
    return w, s, out


def _chunk_maps(stage, m, k):
    """
    Return the map ``F(P) = J + A^T P (I + C P)^-1 A`` of every chunk (entries ``A, C, J``).

    A composition of stage maps is again one; prepending a stage ``(Abar, b b^T, Qbar)`` to
    ``(A, C, J)`` gives, with ``w = J b``, ``s = 1 / (1 + b^T w)``::

        A' = A (Abar - s b (Abar^T w)^T),   C' = C + s (A b)(A b)^T,
        J' = Qbar + Abar^T (J - s w w^T) Abar

    All chunks (and systems) are swept backwards together, starting from the last stage's map
    ``(Abar, b b^T, Qbar)``.
    """
    E, f, J = stage(m - 1)
    A = [row[:] for row in E]
    C = [[f[i] * f[j] for j in range(k)] for i in range(k)]
    for p in range(m - 2, -1, -1):
        E, f, Q = stage(p)
        w, s, J_next = _step(J, E, f, Q)
        v = [_dot([E[r][j] for r in range(k)], w) for j in range(k)]            # Abar^T w
        sf = [s * x for x in f]
        X = [[E[i][j] - sf[i] * v[j] for j in range(k)] for i in range(k)]
        u = [_dot(A[i], f) for i in range(k)]                                   # A b
        A = [[_dot(A[i], [X[r][j] for r in range(k)]) for j in range(k)] for i in range(k)]
        su = [s * x for x in u]
        C_next = [[None] * k for _ in range(k)]
        for i in range(k):
            for j in range(i, k):
                C_next[i][j] = C_next[j][i] = C[i][j] + su[i] * u[j]
        C, J = C_next, J_next
    return A, C, J


def _sweep(stage, m, k, P):
    """Run the recursion inside all chunks from ``P`` at their ends; returns P (m, ...) entries."""
    out = [[None] * k for _ in range(k)]
    for i in range(k):
        for j in range(i, k):
            out[i][j] = out[j][i] = np.empty((m,) + np.shape(P[0][0]))
    for p in range(m - 1, -1, -1):
        P = _step(P, *stage(p))[2]
        for i in range(k):
            for j in range(i, k):
                out[i][j][p] = P[i][j]
    return out


def _chunk_ends(A, C, J, direct: int = 8):
    """
    Return the P after each of ``L`` chunk maps (S, L, k, k), with ``P = 0`` after the last.

    Composes the maps in groups of ``~L^(1/3)`` (general composition, :func:`_compose`), takes
    the group ends recursively, then applies the maps inside the groups; ``L <= direct``: applies
    them one after the other.
    """
    S, L, k = A.shape[:3]
    if L <= direct:
        out = np.zeros((S, L, k, k))
        P = out[:, L - 1]
        for c in range(L - 1, 0, -1):
            P = _apply_map(P, A[:, c], C[:, c], J[:, c])
            out[:, c - 1] = P
        return out
    g = max(2, int(math.ceil(L ** (1.0 / 3.0))))
    G = -(-L // g)
    pad = G * g - L                                     # identity maps after the last chunk
    A = np.concatenate([A, np.broadcast_to(np.eye(k), (S, pad, k, k))], 1).reshape(S, G, g, k, k)
    C = np.concatenate([C, np.zeros((S, pad, k, k))], 1).reshape(S, G, g, k, k)
    J = np.concatenate([J, np.zeros((S, pad, k, k))], 1).reshape(S, G, g, k, k)
    gA, gC, gJ = A[:, :, g - 1], C[:, :, g - 1], J[:, :, g - 1]
    for p in range(g - 2, -1, -1):
        gA, gC, gJ = _compose(A[:, :, p], C[:, :, p], J[:, :, p], gA, gC, gJ)
    P = _chunk_ends(gA, gC, gJ, direct)                 # P after each group
    out = np.empty((S, G, g, k, k))
    for p in range(g - 1, -1, -1):
        out[:, :, p] = P
        P = _apply_map(P, A[:, :, p], C[:, :, p], J[:, :, p])
    return out.reshape(S, G * g, k, k)[:, :L]


def _sym(X):
    """Return the symmetric part of a batch of square matrices."""
    return 0.5 * (X + np.swapaxes(X, -1, -2))


def _apply_map(P, A, C, J):
    """Apply a composed map ``F(P) = J + A^T P (I + C P)^-1 A`` (batched, n x n)."""
    Y = P @ _inv(np.eye(P.shape[-1]) + C @ P)
    return _sym(J + np.swapaxes(A, -1, -2) @ Y @ A)


def _compose(A1, C1, J1, A2, C2, J2):
    """
    Return the map of ``F1(F2(P))``: ``(A1, C1, J1)`` the earlier stages, ``(A2, C2, J2)`` later.

    With ``W = (I + C1 J2)^-1``: ``A = A2 W A1``, ``C = A2 W C1 A2^T + C2``,
    ``J = A1^T J2 W A1 + J1`` (batched, n x n).
    """
    W = _inv(np.eye(A1.shape[-1]) + C1 @ J2)
    A2W = A2 @ W
    return (A2W @ A1, _sym(A2W @ C1 @ np.swapaxes(A2, -1, -2) + C2),
            _sym(np.swapaxes(A1, -1, -2) @ (J2 @ W) @ A1 + J1))


def _inv(G):
    """Batched inverse; 2 x 2 and 3 x 3 in closed form (3 x 3: cross products of the rows)."""
    if G.shape[-1] == 2:
        det = G[..., 0, 0] * G[..., 1, 1] - G[..., 0, 1] * G[..., 1, 0]
        out = np.empty(G.shape)
        out[..., 0, 0], out[..., 1, 1] = G[..., 1, 1], G[..., 0, 0]
        out[..., 0, 1], out[..., 1, 0] = -G[..., 0, 1], -G[..., 1, 0]
        return out / det[..., None, None]
    if G.shape[-1] != 3:
        return np.linalg.inv(G)
    U, V = G[..., [1, 2, 0], :], G[..., [2, 0, 1], :]            # rows (b, c, a), (c, a, b)
    X = U[..., [1, 2, 0]] * V[..., [2, 0, 1]] - U[..., [2, 0, 1]] * V[..., [1, 2, 0]]
    det = np.einsum('...j,...j->...', G[..., 0, :], X[..., 0, :])  # rows b x c, c x a, a x b
    return np.swapaxes(X, -1, -2) / det[..., None, None]


def stationary_gain_n(Ad, Bd, Qd, Nd, Rd, max_doublings: int = 64):
    """Return the stationary gain (..., n) of frozen n-state stages (:func:`stationary_gain`)."""
    return stationary_gain(Ad, Bd, Qd, Nd, Rd, max_doublings)


def fold_servo(K):
    """
    Return the gain on the error ``[K_pon, K_don]`` (..., 2) of a servo-state gain ``K`` (..., 3).

    The law (24) measures the error, not the motor state ``m``; at the frequencies the learning
    acts on the motor follows its command (``m = u``), so ``u = -K_e e - K_m m`` becomes
    ``u = -K_e e / (1 + K_m)``.  ``T -> 0`` gives ``K_m -> 0`` and the delay-free sampled gain.
    """
    K = np.asarray(K, dtype=float)
    return K[..., :2] / (1.0 + K[..., 2:3])


def servo_loop_spectral_radius(Ad, Bd, K_on) -> np.ndarray:
    """
    Spectral radius (...,) of the frozen servo-lag model (:func:`servo_discretize`) under ``K_on``.

    ``u_k = -K_on e_k`` on the error only (the law (24) with the error of the sample where the
    command acts, the engine's prediction); < 1: the frozen loop is stable.
    """
    Ad = np.asarray(Ad, dtype=float)
    K = np.concatenate([np.asarray(K_on, dtype=float), np.zeros(Ad.shape[:-2] + (1,))], -1)
    Z = Ad - np.einsum('...i,...j->...ij', np.asarray(Bd, dtype=float), K)
    return np.max(np.abs(np.linalg.eigvals(Z)), axis=-1)
