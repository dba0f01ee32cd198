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
Gain synthesis of the decentralized ILC (paper Sec. III-B/C).

r0 (11), linearisation (14)-(15), Riccati (19), K_on (18), K_off (22)-(24), convergence
conditions (16)/(21), stiffness bound (9)/(10).  Per joint i (index dropped)::

    r0      :  -tau(q_hat - r0, d) = I q_hat'' + beta q_hat' + Delta                (11)
    sigma   =  dtau/dq (q_hat - r0, d)
    A       =  [[0, 1], [-sigma/I, -beta/I]],   B = [0, sigma/I]^T                 (15)
    S'      =  -S A - A^T S + S B R^-1 B^T S - Q,   S(t_f) = 0                     (19)
    K_on    =  B^T S / R = sigma/(I R) [S21, S22]                                  (18)
    K_off   =  (1 + eps) I/sigma [|S21|/|S22|, 1]                                  (22)-(24)
    delta_i =  max_t |K_pon,i^inf(t)| ||Sigma*(t)||,  Sigma* = diag sigma_j(0, d_j)   (9)/(10)

How (5), (9), (10) are read.  (5) compares, at an equilibrium ``q*`` of the feedback law
(``psi(q*) = q*``: the springs are *not* deflected, ``q = r``), the open-loop stiffness
``dT(q - r, d)/dq |_(q=r) = diag sigma_j(0, d_j) = Sigma*`` with the closed-loop one
``Sigma* (1 - dpsi/dq)``; for the decentralized law ``dpsi_i/dq_i = -K_pon,i`` (24), so the
left side of (5) is ``||Sigma* diag K_pon,i|| = max_i sigma*_i |K_pon,i|``.  Lemma 1 (10)
bounds it by ``max_i |K_pon,i| ||Sigma*||`` with the Euclidean (spectral) norm of the whole
stiffness matrix, ``||Sigma*|| = max_j sigma*_j``; ``delta`` of a joint is the smallest
``delta`` for which (10) holds for that joint (one joint: (5) and (10) coincide), and a budget
bounds ``max_i delta_i``.  The stiffness in (9)/(10) is ``sigma(0, d)``, never the linearised
``sigma(t)`` of (15) along the deflected trajectory (a load torque Delta pre-deflects the
spring but does not move ``q*``).  (9)/(10) are static conditions on the feedback law, which
in the paper is the locally optimal gain of (17): we take the stationary gain of (17)-(19)
with the coefficients of each t (the limit of (18) away from the terminal layer of
``S(t_f) = 0``, where the finite-horizon ``K_pon`` first overshoots -- up to 4x within the last
0.1-3 s -- then drops to 0).  For (15) that stationary gain has a closed form: the (1,1) entry
of the algebraic Riccati equation, ``-2 (sigma/I) S21 - (sigma/I)^2 S21^2 / R + Q11 = 0``,
gives ``K_pon^inf = sigma S21 / (I R) = sqrt(1 + Q11 / R) - 1`` whatever sigma, I, beta, Q12,
Q22, so ``delta = (sqrt(1 + Q11/R) - 1) max_t ||Sigma*(t)||``.  This reproduces the paper's
tables: Exp. 1 (d = 0, sigma* = 0.799) R = 1, 3, 5 -> 0.331, 0.124, 0.076 (paper 0.33, 0.12,
0.08); Exp. 3, R = 1, d = 0, 0.17, 0.44 -> 0.331, 0.421, 1.408 (paper 0.33, 0.43, 1.46) with
or without the holding torque Delta.  The finite-horizon figure with the gains actually
applied, terminal layer included, is :attr:`JointGains.delta_horizon`.  The sampled synthesis
uses its own stationary gain (:func:`~soft_ilc_ros.ilc.gains_sampled.stationary_gain`).

Numerics.  (19) is integrated backwards in time as the 3-unknown symmetric system (S11, S12,
S22) of all joints at once with LSODA (:func:`scipy.integrate.odeint`, rtol 1e-7, atol 1e-11
max|Q|) on a piecewise-linear interpolation of A(t), B(t) between grid samples; the solver's
dense output gives S on the grid.  The right-hand side is generated straight-line float code
(O(1) grid look-up), which is what makes 3 joints x 20 s x 1 kHz take a few tens of
milliseconds (bench/bench_gains.py).  Checked against closed forms, the ARE and the residual of
(19) in test/unit/test_gains.py (relative error ~1e-6).

Sampled loop.  ``synthesize(..., synthesis='sampled', loop_delay_samples=L)`` replaces
(18)-(19) by their discrete-time counterpart on the zero-order-hold model of the trial grid
with the L-sample command delay of a real loop (:mod:`soft_ilc_ros.ilc.gains_sampled`); K_off,
(16), (21) are derived from the sampled K_on and delta from its stationary gain;
``servo_time_constant=T`` adds the motor's first-order servo to that model (0: none).  The
continuous synthesis is the default and the reference (h -> 0).

Terminal 0/0 in (23).  S(t_f) = 0, so S22 -> 0 and S21 -> 0 at t_f.  Near t_f,
``S(t) = Q (t_f - t) + O((t_f - t)^2)``, hence ``|S21|/|S22| -> |Q12|/Q22``: samples where S22
is not resolvable (S22 <= 1e-12 max S22, in practice only t = t_f) use that limit.

Terminal sample of (16).  K_on(t_f) = 0, so ``|1/(1 + K_on B)| = 1`` at t = t_f exactly: (16)
is a strict inequality on [0, t_f) and marginal at t_f by construction of (19).  ``cond16``
reports all samples; :attr:`JointGains.margin16` and :attr:`JointGains.conditions_hold` use the
samples before t_f.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass, field
import math
from typing import Sequence

import numpy as np
from scipy.integrate import odeint
from scipy.optimize import brentq

from soft_ilc_ros.errors import ConfigError, InfeasibleTrajectoryError, SoftIlcError
from soft_ilc_ros.ilc import gains_sampled
from soft_ilc_ros.ilc.trajectory import Reference
from soft_ilc_ros.model.spring import ElasticTransmission

__all__ = ['JointModel', 'JointGains', 'initial_guess', 'linearize', 'riccati', 'synthesize_joint',
           'synthesize', 'validate_Q', 'validate_R', 'validate_R_joints', 'validate_epsilon',
           'validate_synthesis', 'R_for_delta', 'stationary_K_pon', 'sigma_star',
           'DEFAULT_EPSILON', 'SYNTHESES']

DEFAULT_EPSILON = 0.9
#: gain syntheses of :func:`synthesize`
SYNTHESES = ('continuous', 'sampled')
_RTOL = 1e-7
_ATOL = 1e-11   # scaled by max|Q| in riccati()


# ------------------------------------------------------------------------------------------ model
@dataclass(frozen=True)
class JointModel:
    """
    Decoupled single-joint model of (4): ``I q'' + beta q' + tau(q - r, d) + Delta = 0``.

    The nominal model the controller is designed on.

    Attributes
    ----------
    inertia : float
        ``I_i`` > 0 (kg m^2).
    damping : float
        ``beta_i`` >= 0 (N m s / rad).
    load_torque : float
        ``Delta_i`` (N m), torque needed to hold the initial configuration.
    spring : ElasticTransmission
        ``tau_i``.

    """

    inertia: float
    damping: float
    load_torque: float
    spring: ElasticTransmission

    def __post_init__(self):
        object.__setattr__(self, 'inertia',
                           _finite('model.inertia', self.inertia, '> 0', lambda x: x > 0))
        object.__setattr__(self, 'damping',
                           _finite('model.damping', self.damping, '>= 0', lambda x: x >= 0))
        object.__setattr__(self, 'load_torque', _finite('model.load_torque', self.load_torque,
                                                        'finite', lambda x: True))
        if not isinstance(self.spring, ElasticTransmission):
            raise ConfigError('model.spring: must be an ElasticTransmission, got '
                              f'{type(self.spring).__name__}')

    def to_dict(self) -> dict:
        return {'inertia': self.inertia, 'damping': self.damping, 'load_torque': self.load_torque,
                'spring': self.spring.to_dict()}


@dataclass
class JointGains:
    """
    Gains of one joint on the trial grid ``t`` (N,).

    Attributes
    ----------
    t, r0, sigma : (N,) arrays
        Grid, initial guess (11), linearised stiffness.
    A : (N, 2, 2) ; B : (N, 2)
        (15).
    S : (N, 2, 2)
        Solution of (19).
    K_on : (N, 2)
        ``[K_pon, K_don]`` of (18).
    K_off : (N, 2)
        ``[K_poff, K_doff]`` of (22)-(24).
    R, Q, epsilon
        Weights used.
    delta : float
        Stiffness change bound of (9)/(10) (N m / rad): ``max_t |K_pon^inf(t)| ||Sigma*(t)||``
        with the stationary gain of the synthesis and the open-loop stiffness at zero
        deflection of all joints synthesised together (module notes).
    cond16, cond21 : (N,) arrays
        ``|1/(1 + K_on B)|`` and ``|1 - K_off B|``, both must be < 1.
    d : (N,) array
        Stiffness input used.
    synthesis : str
        ``'continuous'`` ((19), the paper) or ``'sampled'``
        (:mod:`soft_ilc_ros.ilc.gains_sampled`).
    loop_delay_samples : int
        Command delay L (samples) the sampled synthesis was asked for (0 for the continuous one).
    Ad, Bd : (N-1, 2, 2), (N-1, 2) arrays or None
        ZOH model of the sampled synthesis (stage k maps t_k to t_k+1).
    K_delay : (N, 2 + L) array or None
        Sampled synthesis: the same law in measured form ``[K_e | K_u,0 .. K_u,L-1]``,
        ``r_fb(t_k+L) = K_e(k) e_k - sum_j K_u,j(k) r_fb(t_k+j)`` (equals ``K_on`` for L = 0).
    delta_horizon : float
        ``max_t |K_pon(t)| ||Sigma*(t)||`` with the finite-horizon gains actually applied, the
        terminal layer of (19) included (>= ``delta``).
    servo_time_constant : float
        Motor servo lag T (s) the sampled synthesis modelled (0: none).

    """

    t: np.ndarray
    r0: np.ndarray
    sigma: np.ndarray
    A: np.ndarray
    B: np.ndarray
    S: np.ndarray
    K_on: np.ndarray
    K_off: np.ndarray
    R: float
    Q: np.ndarray
    epsilon: float
    delta: float
    cond16: np.ndarray
    cond21: np.ndarray
    d: np.ndarray = field(default=None)
    synthesis: str = 'continuous'
    loop_delay_samples: int = 0
    Ad: np.ndarray | None = None
    Bd: np.ndarray | None = None
    K_delay: np.ndarray | None = None
    delta_horizon: float = float('nan')
    servo_time_constant: float = 0.0

    @property
    def K_pon(self) -> np.ndarray:
        return self.K_on[:, 0]

    @property
    def K_don(self) -> np.ndarray:
        return self.K_on[:, 1]

    @property
    def K_poff(self) -> np.ndarray:
        return self.K_off[:, 0]

    @property
    def K_doff(self) -> np.ndarray:
        return self.K_off[:, 1]

    @property
    def margin16(self) -> float:
        """Worst margin ``1 - max cond16`` over [0, t_f) (t_f excluded, see module notes)."""
        c = self.cond16[:-1] if self.cond16.size > 1 else self.cond16
        return float(1.0 - np.max(c))

    @property
    def margin21(self) -> float:
        """Worst margin ``1 - max cond21`` over [0, t_f]."""
        return float(1.0 - np.max(self.cond21))

    @property
    def cond_static(self) -> np.ndarray:
        """
        Return the static per-trial factor ``|1 - K_poff| / |1 + K_pon|`` (N,) of the law.

        At rest the joint's error follows the input one to one (``e_p = u``), so the update
        ``r_ff^k+1 = r^k + K_off e^k`` scales a slowly varying error by this factor per trial; it
        is < 1 wherever the paper's (19) gives ``K_pon > 0``.
        """
        return np.abs(1.0 - self.K_off[:, 0]) / np.abs(1.0 + self.K_on[:, 0])

    @property
    def margin_static(self) -> float:
        """Worst margin ``1 - max cond_static`` over [0, t_f) (not in :attr:`conditions_hold`)."""
        c = self.cond_static
        return float(1.0 - np.max(c[:-1] if c.size > 1 else c))

    @property
    def conditions_hold(self) -> bool:
        """(16) on [0, t_f) and (21) on [0, t_f] hold strictly."""
        return self.margin16 > 0.0 and self.margin21 > 0.0

    def loop_spectral_radius(self, measured_form: bool = True) -> np.ndarray:
        """
        Return the frozen-coefficient spectral radius (N-1,) of the sampled loop with its delay.

        Sampled synthesis only.  ``measured_form``: the law of :attr:`K_delay` (the exact
        optimum with the model prediction); otherwise ``K_on`` applied to the measured error
        ``L`` samples before it acts (no prediction).
        """
        if self.Ad is None:
            raise SoftIlcError('loop_spectral_radius: only the sampled synthesis has a ZOH model')
        n, L = self.Ad.shape[0], self.loop_delay_samples
        if measured_form:
            return gains_sampled.loop_spectral_radius(self.Ad, self.Bd, self.K_delay[:n, :2],
                                                      self.K_delay[:n, 2:])
        return gains_sampled.loop_spectral_radius(self.Ad, self.Bd, self.K_on[:n],
                                                  np.zeros((n, L)))

    def summary(self) -> dict:
        """Scalar figures (JSON-able)."""
        return {'synthesis': self.synthesis, 'loop_delay_samples': self.loop_delay_samples,
                'servo_time_constant': self.servo_time_constant,
                'R': self.R, 'epsilon': self.epsilon, 'delta': self.delta,
                'delta_horizon': self.delta_horizon,
                'margin16': self.margin16, 'margin21': self.margin21,
                'margin_static': self.margin_static,
                'max_K_pon': float(np.max(np.abs(self.K_pon))),
                'max_K_don': float(np.max(np.abs(self.K_don))),
                'sigma_min': float(np.min(self.sigma)), 'sigma_max': float(np.max(self.sigma))}


# ------------------------------------------------------------------------------------- validation
def _finite(name, value, rng, ok):
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'{name}: must be a number {rng}, got {value!r}') from exc
    if not (math.isfinite(x) and ok(x)):
        raise ConfigError(f'{name}: must be finite and {rng}, got {value!r}')
    return x


def validate_R(R, name: str = 'R') -> float:
    """``R`` > 0 and finite."""
    return _finite(name, R, '> 0', lambda x: x > 0)


def validate_R_joints(R, n_joints: int, name: str = 'R'):
    """
    Validate ``R``: one float for every joint, or a list of ``n_joints`` weights ``R_i`` > 0.

    Returns a float when one weight is given, else a list of floats (one per joint).
    """
    if np.ndim(R) == 0:
        return validate_R(R, name)
    values = list(np.asarray(R, dtype=float).reshape(-1)) if np.ndim(R) == 1 else None
    if values is None or len(values) != n_joints:
        raise ConfigError(f'{name}: expected one R > 0 for every joint or a list of {n_joints} '
                          f'(one per joint), got {R!r}')
    return [validate_R(r, f'{name}[{i}]') for i, r in enumerate(values)]


def validate_epsilon(epsilon, name: str = 'epsilon') -> float:
    """``epsilon`` in [0, 1) (Proposition 4)."""
    return _finite(name, epsilon, 'in [0, 1)', lambda x: 0.0 <= x < 1.0)


def validate_Q(Q, name: str = 'Q') -> np.ndarray:
    """``Q`` as a 2x2 symmetric positive definite matrix; ``[q11, q22]`` is ``diag(q11, q22)``."""
    try:
        q = np.asarray(Q, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'{name}: must be [q11, q22] or a 2x2 matrix, got {Q!r}') from exc
    if q.shape == (2,):
        q = np.diag(q)
    elif q.shape == (4,):
        q = q.reshape(2, 2)
    if q.shape != (2, 2) or not np.all(np.isfinite(q)):
        raise ConfigError(f'{name}: must be [q11, q22] or a finite 2x2 matrix, '
                          f'got {np.asarray(Q).tolist()!r}')
    if abs(q[0, 1] - q[1, 0]) > 1e-12 * max(1.0, np.abs(q).max()):
        raise ConfigError(f'{name}: must be symmetric, got {q.tolist()}')
    q = 0.5 * (q + q.T)
    if np.linalg.eigvalsh(q).min() <= 0.0:
        raise ConfigError(f'{name}: must be positive definite (eigenvalues > 0), got {q.tolist()} '
                          f'with eigenvalues {np.linalg.eigvalsh(q).round(6).tolist()}')
    return q


# ------------------------------------------------------------------------------------------- (11)
def initial_guess(model: JointModel, q, qd, qdd, d, *, t=None,
                  joint: str | int | None = None) -> np.ndarray:
    """
    First-iteration feedforward r0 of one joint, (11).

    Solves ``-tau(q_hat - r0, d) = I q_hat'' + beta q_hat' + Delta`` for ``r0``.

    Parameters
    ----------
    model : JointModel
        Nominal joint model.
    q, qd, qdd : (N,) arrays
        Desired motion of this joint.
    d : float or (N,) array
        Stiffness input.
    t : (N,) array, optional
        Grid times (only for the error message).
    joint : str or int, optional
        Joint name (only for the error message).

    Raises
    ------
    InfeasibleTrajectoryError
        If the needed torque exceeds what the spring transmits within its deflection range;
        the message names the joint, the time, the torque needed and the maximum available.

    """
    q = np.asarray(q, dtype=float)
    d = np.broadcast_to(np.asarray(d, dtype=float), q.shape)
    # (11): spring torque needed to realise the motion
    tau = -(model.inertia * np.asarray(qdd, dtype=float)
            + model.damping * np.asarray(qd, dtype=float) + model.load_torque)
    limit = np.broadcast_to(model.spring.max_torque(d), q.shape)
    bad = ~(np.abs(tau) <= limit)
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        when = f't = {float(np.asarray(t)[k]):.4g} s' if t is not None else f'sample {k}'
        who = f'joint {joint}' if joint is not None else 'joint'
        raise InfeasibleTrajectoryError(
            f'{who}: at {when} the trajectory needs a spring torque of '
            f'{abs(float(tau[k])):.4g} N m, but the {model.spring.kind} spring transmits at most '
            f'{float(limit[k]):.4g} N m (max_deflection {model.spring.max_deflection:g} rad, '
            f'd = {float(d[k]):g} rad); slow the trajectory down, raise d or reduce the load')
    return q - model.spring.deflection(tau, d)


def linearize(model: JointModel, q, r0, d) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(14)-(15) along ``(q_hat, r0)``: returns ``sigma (N,), A (N, 2, 2), B (N, 2)``."""
    sigma = np.asarray(model.spring.stiffness(np.asarray(q) - np.asarray(r0), d), dtype=float)
    sigma = np.broadcast_to(sigma, np.shape(q)).astype(float)
    if not np.all(sigma > 0):
        raise InfeasibleTrajectoryError('spring stiffness along the trajectory must be > 0, '
                                        f'got min {sigma.min():g}')
    n = sigma.shape[0]
    A = np.zeros((n, 2, 2))
    A[:, 0, 1] = 1.0
    A[:, 1, 0] = -sigma / model.inertia          # (15)
    A[:, 1, 1] = -model.damping / model.inertia
    B = np.zeros((n, 2))
    B[:, 1] = sigma / model.inertia              # (15)
    return sigma, A, B


# ------------------------------------------------------------------------------------------- (19)
def riccati(t, A, B, Q, R) -> np.ndarray:
    """
    Integrate the differential Riccati equation (19) backwards from ``S(t_f) = 0``.

    ``S' = -S A - A^T S + S B R^-1 B^T S - Q`` with ``A(t), B(t)`` linear between grid samples.

    Parameters
    ----------
    t : (N,) array
        Grid, strictly increasing.
    A : (N, 2, 2) or (M, N, 2, 2) array
        System matrices (15) on the grid.
    B : (N, 2) or (M, N, 2) array
        Input matrices (15); ``M`` independent systems (e.g. joints) are integrated together.
    Q : (2, 2) array
        State weight, symmetric positive definite.
    R : float or (M,) array
        Input weights, > 0.

    Returns
    -------
    numpy.ndarray
        ``S`` on the grid, (N, 2, 2) (or (M, N, 2, 2)), symmetric.

    """
    t = np.asarray(t, dtype=float)
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    single = A.ndim == 3
    if single:
        A, B = A[None], B[None]
    M, N = A.shape[:2]
    if t.shape != (N,) or A.shape != (M, N, 2, 2) or B.shape != (M, N, 2):
        raise ValueError(f'riccati: shapes t {t.shape}, A {A.shape}, B {B.shape} do not match '
                         '(N,), (N,2,2), (N,2)')
    if N < 2 or np.any(np.diff(t) <= 0):
        raise ValueError('riccati: t must have >= 2 strictly increasing samples')
    Q = validate_Q(Q)
    R = np.broadcast_to(np.asarray(R, dtype=float), (M,))
    for r in R:
        validate_R(r)
    q11, q12, q22 = float(Q[0, 0]), float(Q[0, 1]), float(Q[1, 1])
    # per system, per sample: a11 a12 a21 a22 g11 g12 g22 with G = B B^T / R
    coef = np.stack([A[..., 0, 0], A[..., 0, 1], A[..., 1, 0], A[..., 1, 1],
                     B[..., 0] ** 2 / R[:, None], B[..., 0] * B[..., 1] / R[:, None],
                     B[..., 1] ** 2 / R[:, None]], axis=-1)      # (M, N, 7)
    rhs = _riccati_rhs(t, coef, (q11, q12, q22))
    tf = float(t[-1])
    s_grid = (tf - t)[::-1].copy()
    s_grid[0] = 0.0
    y, info = odeint(rhs, np.zeros(3 * M), s_grid, rtol=_RTOL, atol=_ATOL * float(np.abs(Q).max()),
                     full_output=True, mxstep=100000)
    if info.get('message', '') != 'Integration successful.':
        raise SoftIlcError(f'riccati: integration of (19) failed: {info.get("message")}')
    y = y[::-1]                                                   # back to forward time
    S = np.empty((M, N, 2, 2))
    S[..., 0, 0] = y[:, 0::3].T
    S[..., 0, 1] = S[..., 1, 0] = y[:, 1::3].T
    S[..., 1, 1] = y[:, 2::3].T
    S[:, -1] = 0.0                                      # exact boundary condition S(t_f) = 0
    return S[0] if single else S


def _riccati_rhs(t: np.ndarray, coef: np.ndarray, q: tuple[float, float, float]):
    """
    Right-hand side ``dS/ds = -dS/dt`` of (19) in reversed time ``s = t_f - t``, M systems.

    ``coef`` (M, N, 7) holds per sample ``a11 a12 a21 a22 g11 g12 g22`` (``G = B B^T / R``);
    between grid samples they are linear in t.  For speed the function is generated as
    straight-line float code: constant coefficients become literals and only the time-varying
    ones are looked up (O(1) on a uniform grid).  The unknowns are ``y = [S11, S12, S22]`` of
    each system in turn::

        -dS/dt = (S A + A^T S) - S G S + Q                                           (19)
    """
    M, N = coef.shape[:2]
    env = {'bisect_right': bisect.bisect_right}
    steps = np.diff(t)
    uniform = bool(np.ptp(steps) <= 1e-9 * (t[-1] - t[0]) / (N - 1))
    env.update(tl=t.tolist(), dts=steps.tolist(), t0=float(t[0]), tf=float(t[-1]),
               inv_dt=(N - 1) / float(t[-1] - t[0]), last=N - 2)
    names = ('a11', 'a12', 'a21', 'a22', 'g11', 'g12', 'g22')
    # -dS/dt = (S A + A^T S) - S G S + Q in monomials: (coefficient, multiplier, monomial)
    terms = {
        'a': [('a11', 2, 's11'), ('a21', 2, 's12'), ('g11', -1, 's11*s11'), ('g12', -2, 's11*s12'),
              ('g22', -1, 's12*s12'), ('q11', 1, '')],
        'b': [('a12', 1, 's11'), ('a22', 1, 's12'), ('a11', 1, 's12'), ('a21', 1, 's22'),
              ('g11', -1, 's11*s12'), ('g12', -1, 's11*s22'), ('g12', -1, 's12*s12'),
              ('g22', -1, 's12*s22'), ('q12', 1, '')],
        'c': [('a12', 2, 's12'), ('a22', 2, 's22'), ('g11', -1, 's12*s12'), ('g12', -2, 's12*s22'),
              ('g22', -1, 's22*s22'), ('q22', 1, '')],
    }
    qvals = dict(zip(('q11', 'q12', 'q22'), (float(v) for v in q)))
    lines = ['def rhs(y, s):', '    tt = tf - s']
    if uniform:
        lines += ['    x = (tt - t0) * inv_dt', '    k = int(x)',
                  '    k = last if k > last else (0 if k < 0 else k)', '    w = x - k']
    else:
        lines += ['    k = min(max(bisect_right(tl, tt) - 1, 0), last)',
                  '    w = (tt - tl[k]) / dts[k]']
    ys = ', '.join(f's11_{m}, s12_{m}, s22_{m}' for m in range(M))
    lines.append(f'    {ys}, = y.tolist()')
    outs = []
    for m in range(M):
        c = coef[m]
        const = np.all(c == c[:1], axis=0)
        values = dict(qvals)
        for i, nm in enumerate(names):
            if const[i]:
                values[nm] = float(c[0, i])
            else:
                env[f'c{m}_{i}'] = c[:, i].tolist()
                lines.append(f'    u = c{m}_{i}[k]; {nm}_{m} = u + w * (c{m}_{i}[k + 1] - u)')
        for key in ('a', 'b', 'c'):
            parts = []
            for nm, mult, mono in terms[key]:
                for v in ('s11', 's12', 's22'):
                    mono = mono.replace(v, f'{v}_{m}')
                if nm in values:                     # constant coefficient: fold, drop zeros
                    v = mult * values[nm]
                    if v != 0.0:
                        parts.append(f'{v!r}*{mono}' if mono else repr(v))
                else:
                    parts.append(f'{mult}*{nm}_{m}*{mono}' if mono else f'{mult}*{nm}_{m}')
            lines.append(f'    o{m}{key} = ' + (' + '.join(parts) if parts else '0.0'))
            outs.append(f'o{m}{key}')
    lines.append(f'    return [{", ".join(outs)}]')
    # generated from numbers only
    exec(compile('\n'.join(lines), '<riccati_rhs>', 'exec'), env)  # noqa: S102
    return env['rhs']


# ------------------------------------------------------------------------------------------ gains
def _gains_from_S(sigma, A, B, S, Q, R, epsilon, inertia):
    """(18), (22)-(24), (16) and (21) for one joint."""
    K_on = np.einsum('ni,nij->nj', B, S) / R                     # (18) K_on = B^T S / R
    return _gains_from_K_on(sigma, B, K_on, S[:, 1, 0], S[:, 1, 1], Q, epsilon, inertia)


def _gains_from_K_on(sigma, B, K_on, p_part, d_part, Q, epsilon, inertia):
    """(22)-(24), (16) and (21) from ``K_on``; (23) balances ``|p_part| / |d_part|``."""
    s21, s22 = p_part, d_part
    resolvable = np.abs(s22) > 1e-12 * max(float(np.max(np.abs(s22))), 1e-300)
    limit = abs(Q[0, 1]) / Q[1, 1]                                 # S ~ Q (t_f - t) near t_f
    ratio = np.where(resolvable, np.abs(s21) / np.where(resolvable, np.abs(s22), 1.0), limit)
    K_doff = (1.0 + epsilon) * inertia / sigma                     # (22) (1 + eps) B^+
    K_off = np.column_stack([ratio * K_doff, K_doff])              # (23)-(24)
    KonB = np.einsum('ni,ni->n', K_on, B)
    cond16 = np.abs(1.0 / (1.0 + KonB))                            # (16)
    cond21 = np.abs(1.0 - np.einsum('ni,ni->n', K_off, B))         # (21)
    return K_on, K_off, cond16, cond21


# ------------------------------------------------------------------------------------ (9)/(10)
def sigma_star(model: JointModel, d) -> np.ndarray:
    """Open-loop stiffness at zero deflection ``sigma(0, d)``: dT/dq at ``q*`` of (5), (9)."""
    d = np.asarray(d, dtype=float)
    return np.broadcast_to(np.asarray(model.spring.stiffness(0.0, d), dtype=float),
                           d.shape).astype(float)


def stationary_K_pon(Q, R: float) -> float:
    """Stationary ``K_pon`` of (17)-(19) on (15): ``sqrt(1 + Q11 / R) - 1`` (module notes)."""
    return math.sqrt(1.0 + float(np.asarray(Q, dtype=float)[0, 0]) / float(R)) - 1.0


def _stiffness_norm(lin) -> np.ndarray:
    """``||Sigma*(t)|| = max_j sigma*_j(t)`` (N,) of the joints synthesised together."""
    return np.max(np.stack([x[4] for x in lin]), axis=0)


def _delta_horizon(K_pon, norm) -> float:
    """(10) with the applied finite-horizon gains: ``max_t |K_pon(t)| ||Sigma*(t)||``."""
    return float(np.max(np.abs(K_pon) * norm))


def _delta_continuous(lin, Q, R) -> np.ndarray:
    """(10) per joint with the stationary gain: ``(sqrt(1 + Q11/R_i) - 1) max_t ||Sigma*||``."""
    R = np.broadcast_to(np.asarray(R, dtype=float), (len(lin),))
    peak = float(np.max(_stiffness_norm(lin)))
    return np.array([stationary_K_pon(Q, r) * peak for r in R])


def _delta_sampled(t, lin, Q, R, n_eval: int = 129, T: float = 0.0) -> np.ndarray:
    """
    (10) per joint with the stationary gain of the sampled synthesis.

    Evaluated on ``n_eval`` stages spread over the horizon plus the stage of the largest
    ``||Sigma*||`` (the coefficients are smooth in t); each stage's frozen problem is solved by
    :func:`~soft_ilc_ros.ilc.gains_sampled.stationary_gain` (with a servo lag ``T`` > 0: the
    gain on the error of the servo-state design,
    :func:`~soft_ilc_ros.ilc.gains_sampled.fold_servo`).
    """
    t = np.asarray(t, dtype=float)
    A = np.stack([x[2] for x in lin])
    B = np.stack([x[3] for x in lin])
    R = np.broadcast_to(np.asarray(R, dtype=float), (len(lin),))
    norm = _stiffness_norm(lin)
    stage_norm = np.maximum(norm[:-1], norm[1:])
    n = stage_norm.size
    idx = np.unique(np.r_[np.linspace(0, n - 1, min(n, n_eval)).round().astype(int),
                          int(np.argmax(stage_norm))])
    h = np.diff(t)[idx]
    Am, Bm = 0.5 * (A[:, idx] + A[:, idx + 1]), 0.5 * (B[:, idx] + B[:, idx + 1])
    if T > 0.0:
        K = gains_sampled.fold_servo(gains_sampled.stationary_gain_n(
            *gains_sampled.servo_discretize(Am, Bm, Q, R[:, None], h[None, :], T)))
    else:
        K = gains_sampled.stationary_gain(*gains_sampled.zoh_discretize(Am, Bm, Q, R[:, None],
                                                                        h[None, :]))
    return np.max(np.abs(K[..., 0]) * stage_norm[idx], axis=1)


def _prepare(models, reference: Reference, d, joint_names):
    J = reference.n_joints
    if len(models) != J:
        raise ConfigError(f'models: need one JointModel per joint ({J}), got {len(models)}')
    try:
        d = np.asarray(d, dtype=float)
        if d.ndim == 1 and J == 1 and d.shape[0] == reference.n_samples:
            d = d[:, None]
        d = np.broadcast_to(d, (reference.n_samples, J))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'd: stiffness inputs must be a number, (J,) = ({J},) or (N, J) = '
                          f'({reference.n_samples}, {J}), got shape {np.shape(d)}') from exc
    if not np.all(np.isfinite(d)):
        raise ConfigError('d: stiffness inputs must be finite, got NaN/inf')
    names = list(joint_names) if joint_names is not None else [str(j + 1) for j in range(J)]
    lin = []
    for j, m in enumerate(models):
        r0 = initial_guess(m, reference.q[:, j], reference.qd[:, j], reference.qdd[:, j], d[:, j],
                           t=reference.t, joint=names[j])
        sigma, A, B = linearize(m, reference.q[:, j], r0, d[:, j])
        lin.append((r0, sigma, A, B, sigma_star(m, d[:, j])))
    return d, lin


def _solve_all(reference, models, d, lin, Q, R, epsilon) -> list[JointGains]:
    A = np.stack([x[2] for x in lin])
    B = np.stack([x[3] for x in lin])
    R = np.broadcast_to(np.asarray(R, dtype=float), (len(lin),))   # one R_i per problem (17)
    S = riccati(reference.t, A, B, Q, R)
    delta = _delta_continuous(lin, Q, R)                          # (9)/(10)
    norm = _stiffness_norm(lin)
    out = []
    for j, (r0, sigma, Aj, Bj, _) in enumerate(lin):
        K_on, K_off, c16, c21 = _gains_from_S(sigma, Aj, Bj, S[j], Q, float(R[j]), epsilon,
                                              models[j].inertia)
        out.append(JointGains(t=reference.t, r0=r0, sigma=sigma, A=Aj, B=Bj, S=S[j], K_on=K_on,
                              K_off=K_off, R=float(R[j]), Q=Q.copy(), epsilon=epsilon,
                              delta=float(delta[j]), cond16=c16, cond21=c21,
                              d=np.array(d[:, j]),
                              delta_horizon=_delta_horizon(K_on[:, 0], norm)))
    return out


def _sampled_riccati(reference, lin, Q, R, T: float = 0.0):
    """
    ZOH model (coefficients at interval midpoints), P and K of the sampled synthesis.

    With a servo lag ``T`` > 0 the recursion runs on the servo-state model
    (:func:`~soft_ilc_ros.ilc.gains_sampled.servo_discretize`); ``Ad, Bd`` are still the joint's
    ZOH model, ``P`` the error block of the cost-to-go and ``K`` the gain on the error
    (:func:`~soft_ilc_ros.ilc.gains_sampled.fold_servo`).
    """
    A = np.stack([x[2] for x in lin])
    B = np.stack([x[3] for x in lin])
    R = np.broadcast_to(np.asarray(R, dtype=float), (len(lin),))
    h = np.diff(np.asarray(reference.t, dtype=float))
    if h.size < 1 or np.any(h <= 0):
        raise ConfigError('synthesis sampled: the trial grid needs >= 2 strictly increasing '
                          'samples')
    Am, Bm = 0.5 * (A[:, :-1] + A[:, 1:]), 0.5 * (B[:, :-1] + B[:, 1:])
    # ZOH (servo) model and recursion in one pass (riccati_discrete(_n) of zoh/servo_discretize)
    return gains_sampled.solve_sampled(Am, Bm, Q, R[:, None], h[None, :], T)


def _solve_sampled(reference, models, d, lin, Q, R, epsilon, L, T=0.0) -> list[JointGains]:
    R = np.broadcast_to(np.asarray(R, dtype=float), (len(lin),))
    Ad, Bd, P, K = _sampled_riccati(reference, lin, Q, R, T)
    delta = _delta_sampled(reference.t, lin, Q, R, T=T)          # (9)/(10), stationary gain
    norm = _stiffness_norm(lin)
    out = []
    for j, (r0, sigma, Aj, Bj, _) in enumerate(lin):
        # (23) on the cost-to-go P (-> S of (19) as h -> 0), then K_poff matched statically
        K_on, K_off, c16, c21 = _gains_from_K_on(sigma, Bj, K[j], P[j, :, 1, 0], P[j, :, 1, 1],
                                                 Q, epsilon, models[j].inertia)
        K_pon_limit = Bj[:, 1] * P[j, :, 1, 0] / R[j]          # (18) on P: K_pon as h -> 0
        if T > 0.0:         # P of the servo model has no such limit: the stationary one of (19)
            K_pon_limit = np.full_like(K_pon_limit, stationary_K_pon(Q, float(R[j])))
        ok = 1.0 + K_pon_limit > 0.0
        static = (1.0 - K_off[:, 0]) / np.where(ok, 1.0 + K_pon_limit, 1.0)   # factor of (23)
        matched = 1.0 - (1.0 + K_on[:, 0]) * static
        K_off[:, 0] = np.where(ok, np.clip(matched, 0.0, 1.0 + epsilon), K_off[:, 0])
        out.append(JointGains(t=reference.t, r0=r0, sigma=sigma, A=Aj, B=Bj, S=P[j], K_on=K_on,
                              K_off=K_off, R=float(R[j]), Q=Q.copy(), epsilon=epsilon,
                              delta=float(delta[j]), cond16=c16, cond21=c21, d=np.array(d[:, j]),
                              synthesis='sampled', loop_delay_samples=L, Ad=Ad[j], Bd=Bd[j],
                              K_delay=gains_sampled.delayed_law(Ad[j], Bd[j], K[j], L),
                              delta_horizon=_delta_horizon(K_on[:, 0], norm),
                              servo_time_constant=float(T)))
    return out


def _delta_of_R(reference, lin, Q, R, synthesis='continuous', T=0.0) -> float:
    """Worst joint's delta of (9)/(10) for a common ``R`` (module notes)."""
    if synthesis == 'sampled':
        return float(np.max(_delta_sampled(reference.t, lin, Q, R, T=T)))
    return float(np.max(_delta_continuous(lin, Q, R)))


def R_for_delta(reference: Reference, models: Sequence[JointModel], d, Q, delta: float,
                rel_tol: float = 0.01, joint_names=None, _prepared=None,
                synthesis: str = 'continuous', servo_time_constant: float = 0.0) -> float:
    """
    Smallest common ``R`` with ``max_i delta_i <= delta`` (Proposition 2, delta of (9)/(10)).

    ``delta(R)`` decreases monotonically with ``R``; it is bracketed by decades and the root of
    ``log delta(R) = log delta_budget`` is found by Brent's method on ``log R``; the returned
    ``R`` satisfies the budget and ``R (1 - rel_tol)`` does not (up to the monotonicity of
    delta(R)).  ``synthesis`` selects the gains whose ``K_pon`` is bounded (see
    :func:`synthesize`), ``servo_time_constant`` its servo lag.
    """
    budget = _finite('delta', delta, '> 0', lambda x: x > 0)
    synthesis = validate_synthesis(synthesis)
    Q = validate_Q(Q)
    d, lin = _prepared if _prepared is not None else _prepare(models, reference, d, joint_names)
    cache = {}

    def f(logR):
        if logR not in cache:
            cache[logR] = (math.log(_delta_of_R(reference, lin, Q, math.exp(logR), synthesis,
                                                servo_time_constant))
                           - math.log(budget))
        return cache[logR]

    lo = hi = 0.0
    if f(0.0) > 0:                      # delta(1) too big: increase R
        while f(hi) > 0:
            lo, hi = hi, hi + math.log(10.0)
            if hi > math.log(1e12):
                raise ConfigError(f'delta: budget {budget:g} N m/rad is not reachable with '
                                  'R <= 1e12')
    else:
        while f(lo) <= 0:
            hi, lo = lo, lo - math.log(10.0)
            if lo < math.log(1e-12):
                return math.exp(hi)
    xtol = 0.25 * math.log1p(rel_tol)
    x = brentq(f, lo, hi, xtol=xtol)
    while f(x) > 0:                     # land on the feasible side of the root
        x += xtol
    return math.exp(x)


def validate_synthesis(synthesis, name: str = 'synthesis') -> str:
    """``synthesis`` in :data:`SYNTHESES`."""
    if synthesis not in SYNTHESES:
        raise ConfigError(f'{name}: must be one of {list(SYNTHESES)}, got {synthesis!r}')
    return str(synthesis)


def synthesize(models: Sequence[JointModel], reference: Reference, d, Q,
               R: float | Sequence[float] | None = None, delta: float | None = None,
               epsilon: float = DEFAULT_EPSILON, joint_names: Sequence[str] | None = None,
               synthesis: str = 'continuous', loop_delay_samples: int = 0,
               servo_time_constant: float = 0.0) -> list[JointGains]:
    """
    Gains of all joints (Algorithm 1, lines 5-7).

    Parameters
    ----------
    models : list of JointModel
        One per joint.
    reference : Reference
        Desired motion on the trial grid.
    d : (N, J) array (or scalar / (J,))
        Stiffness inputs on the grid.
    Q : [q11, q22] or (2, 2)
        State weight of (17), symmetric positive definite.
    R : float or sequence of float, optional
        Input weight of (17): one for every joint, or one ``R_i`` per joint (each joint solves
        its own problem (17); e.g. a larger ``R_i`` makes a light distal joint's on-line feedback
        softer and so robust to the loop delay).  Exactly one of ``R`` and ``delta``.
    delta : float, optional
        Stiffness budget (N m / rad): the smallest common ``R`` whose delta of (9)/(10) (module
        notes) is within it for every joint is chosen (:func:`R_for_delta`).
    epsilon : float
        In [0, 1), (22).
    joint_names : list of str, optional
        For error messages.
    synthesis : {'continuous', 'sampled'}
        ``'continuous'`` (default, the paper's reference): (18)-(19) in continuous time.
        ``'sampled'``: the discrete-time counterpart on the ZOH model of the trial grid (the
        control period is the grid spacing) with the late command of a real loop taken into
        account, :mod:`soft_ilc_ros.ilc.gains_sampled`; ``K_on`` is then the gain on the error
        at the sample where the command acts (the engine's ``lead`` prediction), ``K_delay`` the
        same law on the measured error.
    loop_delay_samples : int
        Command delay L in samples for ``'sampled'`` (0 .. MAX_LOOP_DELAY); must be 0 for
        ``'continuous'``.
    servo_time_constant : float
        First-order motor servo lag T (s, [0, 1]) the ``'sampled'`` synthesis models
        (:func:`~soft_ilc_ros.ilc.gains_sampled.servo_discretize`); 0 = none (the previous
        design exactly); not used by ``'continuous'``.

    Returns
    -------
    list of JointGains

    """
    if (R is None) == (delta is None):
        raise ConfigError('R / delta: give exactly one of R (> 0) or delta (> 0), '
                          f'got R={R!r}, delta={delta!r}')
    synthesis = validate_synthesis(synthesis)
    L = gains_sampled.validate_delay(loop_delay_samples)
    T = gains_sampled.validate_servo_time_constant(servo_time_constant)
    if synthesis == 'continuous' and L:
        raise ConfigError('loop_delay_samples: the continuous synthesis (19) has no loop delay; '
                          f"use synthesis 'sampled' for a delay of {L} samples")
    Q = validate_Q(Q)
    epsilon = validate_epsilon(epsilon)
    prepared = _prepare(models, reference, d, joint_names)
    if R is None:
        R = R_for_delta(reference, models, d, Q, delta, _prepared=prepared, synthesis=synthesis,
                        servo_time_constant=T if synthesis == 'sampled' else 0.0)
    R = validate_R_joints(R, len(models))
    if synthesis == 'sampled':
        return _solve_sampled(reference, models, prepared[0], prepared[1], Q, R, epsilon, L, T)
    return _solve_all(reference, models, prepared[0], prepared[1], Q, R, epsilon)


def synthesize_joint(model: JointModel, reference_j, d_j, Q, R: float | None = None,
                     delta: float | None = None, epsilon: float = DEFAULT_EPSILON, t=None,
                     synthesis: str = 'continuous', loop_delay_samples: int = 0) -> JointGains:
    """
    Gains of one joint.

    Parameters
    ----------
    model : JointModel
        Nominal joint model.
    reference_j : Reference or tuple
        A Reference with one joint, or ``(q, qd, qdd)`` of (N,) arrays (then ``t`` is required).
    d_j : float or (N,) array
        Stiffness input.
    Q, R, delta, epsilon, synthesis, loop_delay_samples
        As in :func:`synthesize`.
    t : (N,) array, optional
        Grid, when ``reference_j`` is a tuple.

    """
    if not isinstance(reference_j, Reference):
        if t is None:
            raise ConfigError('synthesize_joint: t is required when reference_j is a '
                              '(q, qd, qdd) tuple')
        q, qd, qdd = (np.asarray(x, dtype=float).reshape(-1, 1) for x in reference_j)
        reference_j = Reference(t=np.asarray(t, dtype=float), q=q, qd=qd, qdd=qdd)
    d_j = np.broadcast_to(np.asarray(d_j, dtype=float), (reference_j.n_samples,))[:, None]
    return synthesize([model], reference_j, d_j, Q, R=R, delta=delta, epsilon=epsilon,
                      synthesis=synthesis, loop_delay_samples=loop_delay_samples)[0]
