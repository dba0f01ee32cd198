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
Decentralized ILC learning law (Angelini et al. 2018, Sec. III, Algorithm 1) + robustness.

Trial ``k`` applies, per joint ``i`` and using only that joint's own ``q_i``, ``qd_i``::

    r_i^k(t)    = r_ff,i^k(t) + K_on,i(t) e_i^k(t)                 (24) on-line
    r_ff,i^k+1  = alpha r_i^k(t) + K_off,i(t) e_i^k(t)             (6), (8), (24) off-line
    r_ff,i^1    = r0_i(t)                                          (11)

with ``e_i = [qhat_i - q_i, qhat_i' - q_i']`` (7).  Columns never mix, so a learner may hold any
subset of a robot's joints.

Velocities come from position-only measurements.  On-line, ``q_i'`` is the causal dirty
derivative (:class:`~soft_ilc_ros.ilc.filters.VelocityFilter`) and, by default, ``qhat_i'`` is
passed through the same filter, so ``e_v = H(s) (qhat - q)``; comparing the lagged estimate with
the exact ``qhat'`` biases ``e_v`` by ~``qhat'' / (2 pi f_c)`` and the learning then converges to
a non-zero error (on Exp. 1 E stalls at an 80 % reduction instead of 99 %).  Off-line, the
update uses the zero-phase derivative of the recorded position error (no lag); the on-line
estimate (``offline_velocity="online"``) works as well on the paper's tasks.

Robust options (:class:`RobustOptions`, beyond the paper) change only the off-line update::

    incr        = gamma * Q[ alpha r_fb^b + K_off dz(e^b) ]
    r_ff^k+1    = alpha r_ff^b + incr - leak (r_ff^b - r0)

``Q`` is a zero-phase low-pass (the classic ILC Q-filter), ``gamma`` the learning-gain scale,
``dz`` an optional dead-zone and ``leak`` a forgetting towards the initial guess.  ``b`` is the
trial learned from: normally ``k``; with ``keep_best`` and ``E(k) > rollback_tolerance E_best``
it is the best trial so far (roll-back) and ``gamma`` is multiplied by ``gain_shrink``.

``mode``: ``'robust'`` (default) applies the options above; ``'paper'`` is the paper's plain law
(24) and nothing else -- no Q-filter, no roll-back / keep-best, unit gain, no dead-zone, no
leak, the on-line velocity estimate compared with the exact ``qhat'`` -- exactly
:meth:`RobustOptions.plain`.  On this project's sampled loop the plain law does not converge
even on the ideal plant (README, "The plain law"): it is there to reproduce the paper, not to
run a robot.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
import time

import numpy as np

from soft_ilc_ros.errors import ConfigError, StateError
from soft_ilc_ros.ilc.filters import VelocityFilter, zero_phase_derivative, zero_phase_lowpass
from soft_ilc_ros.ilc.store import array_digest, LearnerStore, StoreDamagedError

__all__ = ['RobustOptions', 'TrialResult', 'ILCLearner', 'tracking_error_E', 'feedback_rms',
           'ROBUST_MODES']

#: ``RobustOptions.mode``: the robust update, or the paper's plain law (24)
ROBUST_MODES = ('robust', 'paper')
#: the option values of the paper's plain law (mode ``'paper'``)
_PAPER_LAW = {'q_filter_cutoff_hz': None, 'keep_best': False, 'gain': 1.0, 'dead_zone': 0.0,
              'leak': 0.0, 'offline_velocity': 'online', 'filtered_reference_velocity': False}


# ---------------------------------------------------------------------------- options
@dataclass
class RobustOptions:
    """
    Robustness options of the off-line update (see module docstring).

    Attributes
    ----------
    q_filter_cutoff_hz : float or None
        Cutoff (Hz) of the zero-phase Butterworth Q-filter applied to the learned increment;
        ``None`` disables it.  Default 2 Hz (the paper's tasks live below ~1 Hz).
    keep_best : bool
        Keep the best trial (lowest E) and roll back to it when E(k) exceeds
        ``rollback_tolerance`` times the best.  Default True.
    rollback_tolerance : float
        Ratio (> 1) of E(k) to the best E that triggers a roll-back.  Default 1.03.
    gain : float
        Initial learning-gain scale ``gamma`` in (0, 1].  Default 1 (the paper's gains).
    gain_shrink : float
        Factor in (0, 1] applied to ``gamma`` at each roll-back.  Default 0.5.
    min_gain : float
        Lower bound of ``gamma`` (> 0).  Default 0.05.
    dead_zone : float
        Position-error dead-zone (rad, >= 0): errors are soft-thresholded by it and the velocity
        error is ignored where ``|e_pos| <= dead_zone``.  Default 0 (off).
    leak : float
        Forgetting towards the initial guess r0, in [0, 1).  Default 0 (off).
    offline_velocity : str
        How the velocity error of the off-line update is obtained from the recorded trial:
        ``"zero_phase"`` (default: derivative of the zero-phase low-passed q, no phase lag) or
        ``"online"`` (the causal filtered velocity that was used on-line).
    offline_velocity_cutoff_hz : float or None
        Low-pass cutoff (Hz) used before differentiating when ``offline_velocity`` is
        ``"zero_phase"``; ``None`` uses the on-line velocity filter cutoff.
    filtered_reference_velocity : bool
        On-line, compare the filtered velocity of q with the *same causal filter applied to
        qhat* (so the velocity error is the filtered derivative of the position error and
        vanishes on perfect tracking).  Without it the filter lag (~1/(2 pi cutoff)) biases
        e_v and the learning converges to a non-zero error.  Default True.
    mode : str
        ``'robust'`` (default) or ``'paper'``: the paper's plain law, whose option values are
        then required (:meth:`plain` builds it; :meth:`for_mode` from a configuration).

    """

    q_filter_cutoff_hz: float | None = 2.0
    keep_best: bool = True
    rollback_tolerance: float = 1.03
    gain: float = 1.0
    gain_shrink: float = 0.5
    min_gain: float = 0.05
    dead_zone: float = 0.0
    leak: float = 0.0
    offline_velocity: str = 'zero_phase'
    offline_velocity_cutoff_hz: float | None = None
    filtered_reference_velocity: bool = True
    mode: str = 'robust'

    def __post_init__(self):
        self.validate()

    @classmethod
    def plain(cls, **overrides) -> 'RobustOptions':
        """
        Return the paper's unmodified law: no Q-filter, no roll-back, unit gain.

        ``mode`` is ``'paper'`` unless ``overrides`` change one of the law's options.
        """
        base = dict(_PAPER_LAW)
        base.update(overrides)
        if 'mode' not in overrides:
            base['mode'] = ('paper' if all(base[k] == v for k, v in _PAPER_LAW.items())
                            else 'robust')
        return cls(**base)

    @classmethod
    def for_mode(cls, mode: str, options: 'RobustOptions | None' = None) -> 'RobustOptions':
        """
        Return the options of ``mode``: ``'paper'`` the plain law, ``'robust'`` ``options``.

        With ``'paper'`` the other ``robust.*`` settings of a configuration are not used.
        """
        if mode not in ROBUST_MODES:
            raise ConfigError(f'robust.mode: must be one of {list(ROBUST_MODES)}, got {mode!r}')
        if mode == 'paper':
            return cls.plain()
        return options if options is not None else cls()

    def validate(self) -> None:
        """Raise :class:`ConfigError` naming the first out-of-range option."""
        if self.mode not in ROBUST_MODES:
            raise ConfigError(f'robust.mode: must be one of {list(ROBUST_MODES)}, '
                              f'got {self.mode!r}')
        if self.mode == 'paper':
            for name, value in _PAPER_LAW.items():
                if getattr(self, name) != value:
                    raise ConfigError(f"robust.mode 'paper' is the paper's plain law, which has "
                                      f'{name} = {value!r}; got {getattr(self, name)!r}')

        def pos(name, v, allow_none=False):
            if v is None and allow_none:
                return
            if (not isinstance(v, (int, float)) or isinstance(v, bool) or not np.isfinite(v)
                    or v <= 0):
                raise ConfigError(f'robust.{name}: must be a finite number > 0'
                                  f'{" or null" if allow_none else ""}, got {v!r}')
        pos('q_filter_cutoff', self.q_filter_cutoff_hz, allow_none=True)
        pos('offline_velocity_cutoff', self.offline_velocity_cutoff_hz, allow_none=True)
        if not isinstance(self.keep_best, (bool, np.bool_)):
            raise ConfigError(f'robust.keep_best: must be true or false, got {self.keep_best!r}')
        pos('rollback_tolerance', self.rollback_tolerance)
        if self.rollback_tolerance <= 1.0:
            raise ConfigError('robust.rollback_tolerance: must be > 1, '
                              f'got {self.rollback_tolerance!r}')
        for name in ('gain', 'gain_shrink', 'min_gain'):
            v = getattr(self, name)
            pos(name, v)
            if v > 1.0:
                raise ConfigError(f'robust.{name}: must be in (0, 1], got {v!r}')
        if self.min_gain > self.gain:
            raise ConfigError(f'robust.min_gain: must be <= robust.gain ({self.gain}), '
                              f'got {self.min_gain!r}')
        dz = self.dead_zone
        if not isinstance(dz, (int, float)) or not np.isfinite(dz) or dz < 0:
            raise ConfigError(f'robust.dead_zone: must be a finite number >= 0 (rad), got {dz!r}')
        if not isinstance(self.leak, (int, float)) or not 0.0 <= self.leak < 1.0:
            raise ConfigError(f'robust.leak: must be in [0, 1), got {self.leak!r}')
        if not isinstance(self.filtered_reference_velocity, (bool, np.bool_)):
            raise ConfigError('robust.filtered_reference_velocity: must be true or false, '
                              f'got {self.filtered_reference_velocity!r}')
        if self.offline_velocity not in ('zero_phase', 'online'):
            raise ConfigError("robust.offline_velocity: must be 'zero_phase' or 'online', "
                              f'got {self.offline_velocity!r}')

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    #: options that change what the learning converges to (part of the task fingerprint);
    #: the step-size/safety options (keep_best, rollback_tolerance, gain*) are not.
    LAW_FIELDS = ('q_filter_cutoff_hz', 'dead_zone', 'leak', 'offline_velocity',
                  'offline_velocity_cutoff_hz', 'filtered_reference_velocity')

    def law_dict(self) -> dict:
        """Return the options that define the learning law (hashed into the task fingerprint)."""
        return {name: getattr(self, name) for name in self.LAW_FIELDS}

    @classmethod
    def from_dict(cls, d: dict) -> 'RobustOptions':
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ConfigError(f'robust: unknown option(s) {unknown}; allowed: {sorted(names)}')
        return cls(**d)


# ---------------------------------------------------------------------------- metrics
def tracking_error_E(t, qhat, q) -> float:
    """E(k) of (26): sum_i int_0^tf |qhat_i - q_i| dt / (N t_f), trapezoid rule."""
    t = np.asarray(t, float)
    err = np.abs(np.asarray(qhat, float) - np.asarray(q, float)).reshape(len(t), -1)
    t_f = t[-1] - t[0]
    return float(np.sum(np.trapz(err, t, axis=0)) / (err.shape[1] * t_f))  # (26)


def feedback_rms(r_fb) -> float:
    """Root mean square of the feedback action K_on e over time and joints (Figs. 4, 8)."""
    r_fb = np.asarray(r_fb, float)
    return float(np.sqrt(np.mean(r_fb ** 2)))


@dataclass
class TrialResult:
    """
    Figures of one trial.

    Attributes
    ----------
    k : int
        1-based iteration index.
    E : float
        Tracking error (26), rad.
    feedback_rms : float
        RMS of the applied feedback action r - r_ff (rad).
    max_abs_e : float
        max |qhat - q| over time and joints (rad).
    delta : list of float
        Stiffness-variation bound delta per joint (from the gains).
    per_joint : dict
        ``{"E": [...], "feedback_rms": [...], "max_abs_e": [...]}`` per joint.
    aborted, reason : bool, str
        Whether the trial was cut short (then it is not learned from) and why.

    """

    k: int
    E: float
    feedback_rms: float
    max_abs_e: float
    delta: list
    per_joint: dict = field(default_factory=dict)
    aborted: bool = False
    reason: str = ''

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


# ---------------------------------------------------------------------------- learner
def _as_grid(name, x, n, j) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim == 1 and j == 1:
        x = x[:, None]
    if x.shape != (n, j):
        raise ConfigError(f'{name}: expected shape ({n}, {j}) (samples x joints), got {x.shape}')
    if not np.all(np.isfinite(x)):
        bad = np.argwhere(~np.isfinite(x))[0]
        raise ConfigError(f'{name}: must be finite, got {x[tuple(bad)]} at sample {bad[0]}, '
                          f'joint {bad[1]}')
    return x


class ILCLearner:
    """
    Whole per-joint learning state of one controller instance (any subset of joints).

    Parameters
    ----------
    joints : list of str
        Joint names (columns), order of all (N, J) arrays.
    models : list of JointModel
        Controller-side joint models (used for the task fingerprint only).
    reference : Reference
        Desired motion on the trial grid: ``t`` (N,), ``q``, ``qd`` (N, J).
    d : array_like, shape (N, J)
        Stiffness input profile on the grid.
    gains : list of JointGains
        Per-joint gains on the same grid (``r0``, ``K_on``, ``K_off`` (N, 2), ``delta``, ``R``,
        ``Q``, ``epsilon``).
    options : RobustOptions, optional
        Robustness options; ``None`` uses the defaults.
    alpha : float
        Forgetting factor of the law (footnote 1), in (0, 1]; default 1.
    store : LearnerStore, optional
        Persistence; bound to this task on construction.  If it holds learning for this task
        the learner resumes from the latest iteration (``resume=True``).
    velocity_cutoff_hz : float
        On-line velocity filter cutoff, also the default pre-derivative cutoff off-line.
    task_info : dict, optional
        Extra JSON-able description of the task (e.g. trajectory.to_dict()) included in the
        fingerprint and in ``task.json``.
    resume : bool
        Resume from ``store`` if it holds iterations of this task.
    r_limits : (float, float), optional
        Actuator range of r (rad): a stored r_ff outside it is refused (a damaged store), as is
        an update producing one.  None: no range check (finiteness is always checked).
    on_damage : str
        ``'raise'``: a damaged store raises :class:`~soft_ilc_ros.ilc.store.StoreDamagedError`;
        ``'refuse'``: the learner is built at r0 with :attr:`store_error` set, and refuses
        trials and updates until :meth:`reset` moves the damaged task directory aside.

    Notes
    -----
    Only what the next trial needs is held in memory: r_ff^k, the best trial (r_ff, r_fb, e),
    the pending trial and the E history (floats).  Everything else goes to ``store``.

    """

    def __init__(self, joints, models, reference, d, gains, options: RobustOptions | None = None,
                 alpha: float = 1.0, store: LearnerStore | None = None,
                 velocity_cutoff_hz: float = 15.0, task_info: dict | None = None,
                 resume: bool = True, r_limits: tuple | None = None, on_damage: str = 'raise'):
        self.joints = [str(j) for j in joints]
        J = len(self.joints)
        if J == 0 or len(set(self.joints)) != J:
            raise ConfigError('joints: must be a non-empty list of distinct names, '
                              f'got {joints!r}')
        if len(models) != J or len(gains) != J:
            raise ConfigError(f'models/gains: expected one per joint ({J}), got '
                              f'{len(models)} models and {len(gains)} gains')
        self.models = list(models)
        self.gains = list(gains)
        self.t = np.asarray(reference.t, float)
        N = self.t.shape[0]
        if self.t.ndim != 1 or N < 2:
            raise ConfigError('reference.t: expected at least 2 samples, '
                              f'got shape {self.t.shape}')
        self.dt = float(self.t[1] - self.t[0])
        self.qhat = _as_grid('reference.q', reference.q, N, J)
        self.qhat_d = _as_grid('reference.qd', reference.qd, N, J)
        self.d = _as_grid('d', d, N, J)
        self.options = options if options is not None else RobustOptions()
        self.options.validate()
        if not (isinstance(alpha, (int, float)) and 0.0 < alpha <= 1.0):
            raise ConfigError(f'alpha: must be in (0, 1], got {alpha!r}')
        self.alpha = float(alpha)
        self.velocity_cutoff_hz = float(velocity_cutoff_hz)
        self.task_info = task_info
        # desired velocity as seen through the on-line velocity filter (see RobustOptions)
        if self.options.filtered_reference_velocity:
            # the filter started at rest at qhat(0), as the trial engine starts it (settle)
            vf = VelocityFilter(J, self.dt, self.velocity_cutoff_hz)
            self.qhat_d_online = vf.filter(self.qhat)
        else:
            self.qhat_d_online = self.qhat_d
        # stacked gains: (N, J, 2) so that online() is one vectorised expression
        self.K_on = np.stack([self._gain_array(g, 'K_on', N, i) for i, g in enumerate(gains)],
                             axis=1)
        self.K_off = np.stack([self._gain_array(g, 'K_off', N, i) for i, g in enumerate(gains)],
                              axis=1)
        self.r0 = np.stack([np.asarray(g.r0, float).reshape(N) for g in gains], axis=1)
        self.delta = [float(g.delta) for g in gains]
        self.r_limits = None if r_limits is None else (float(r_limits[0]), float(r_limits[1]))
        if on_damage not in ('raise', 'refuse'):
            raise ConfigError(f"on_damage: must be 'raise' or 'refuse', got {on_damage!r}")
        self.store = store
        self.store_error = ''
        self._reset_memory()
        if store is not None:
            try:
                store.bind(self.task_definition())
                if resume:
                    self._resume()
            except StoreDamagedError as exc:
                if on_damage == 'raise':
                    raise
                self._reset_memory()
                self.store_error = str(exc)

    # ------------------------------------------------------------------ task / state
    @staticmethod
    def _gain_array(g, name, n, i):
        a = np.asarray(getattr(g, name), float)
        if a.shape != (n, 2):
            raise ConfigError(f'gains[{i}].{name}: expected shape ({n}, 2) on the trial grid, '
                              f'got {a.shape}')
        return a

    def task_definition(self) -> dict:
        """Everything that defines the learning task (hashed into the store fingerprint)."""
        def model_dict(m):
            spring = getattr(m, 'spring', None)
            sd = spring.to_dict() if hasattr(spring, 'to_dict') else repr(spring)
            return {'inertia': float(m.inertia), 'damping': float(m.damping),
                    'load_torque': float(m.load_torque), 'spring': sd}
        law = self.options.law_dict()
        return {
            'version': 1,
            'joints': self.joints,
            'models': [model_dict(m) for m in self.models],
            'control_rate': 1.0 / self.dt,
            'n_samples': int(self.t.shape[0]),
            't_f': float(self.t[-1] - self.t[0]),
            'reference_q': array_digest(self.qhat),
            'reference_qd': array_digest(self.qhat_d),
            'd': array_digest(self.d),
            'Q': np.asarray(self.gains[0].Q, float).tolist(),
            'R': [float(g.R) for g in self.gains],
            'epsilon': [float(g.epsilon) for g in self.gains],
            'K_on': array_digest(self.K_on, 8),
            'K_off': array_digest(self.K_off, 8),
            'alpha': self.alpha,
            'velocity_cutoff_hz': self.velocity_cutoff_hz,
            'robust': law,
            'info': self.task_info or {},
        }

    def _reset_memory(self):
        self.iteration = 1
        self._r_ff = self.r0.copy()               # r_ff^1 = r0  (11)
        self.gain_scale = float(self.options.gain)
        self.best_k = 0
        self.best_E = np.inf
        self._best = None                          # (r_ff, r_fb, e) of the best trial
        self._pending = None
        self.history: list[float] = []             # E(k), k = 1..

    def check_feedforward(self, r_ff, what: str = 'r_ff') -> str:
        """Return why ``r_ff`` (N, J) cannot be applied ('' if it can): shape, NaN, range."""
        r_ff = np.asarray(r_ff)
        if r_ff.shape != self.r0.shape:
            return f'{what} has shape {r_ff.shape}, expected {self.r0.shape}'
        if not np.all(np.isfinite(r_ff)):
            n, j = np.argwhere(~np.isfinite(r_ff))[0]
            return f'{what} is not finite ({r_ff[n, j]} at sample {n}, joint {self.joints[j]})'
        if self.r_limits is not None:
            lo, hi = self.r_limits
            out = (r_ff < lo) | (r_ff > hi)
            if np.any(out):
                n, j = np.argwhere(out)[0]
                return (f'{what} = {r_ff[n, j]:.4g} rad at sample {n} (joint {self.joints[j]}) '
                        f'is outside the actuator range [{lo:g}, {hi:g}] rad')
        return ''

    def _resume(self):
        index = self.store.load_index()
        st = dict(index.get('state', {}))
        if not st:
            return
        k_last = int(index['latest'])
        path = self.store.task_dir / f'iter_{k_last:05d}.npz'
        last = self.store.load_iteration(k_last)
        if 'r_ff_next' not in last:
            raise StoreDamagedError(path, 'has no r_ff_next array')
        problem = self.check_feedforward(last['r_ff_next'], 'r_ff_next')
        if problem:
            raise StoreDamagedError(path, problem)
        best = None
        best_k = int(st.get('best_k', 0))
        if best_k:
            bpath = self.store.task_dir / f'iter_{best_k:05d}.npz'
            b = self.store.load_iteration(best_k)
            shapes = {'r_ff': self.r0.shape, 'r_fb': self.r0.shape,
                      'e': self.r0.shape + (2,)}
            for name, shape in shapes.items():
                a = b.get(name)
                if a is None or a.shape != shape or not np.all(np.isfinite(a)):
                    raise StoreDamagedError(bpath, f'{name} missing, of a wrong shape or not '
                                                   f'finite (expected shape {shape})')
            best = (np.asarray(b['r_ff'], float), np.asarray(b['r_fb'], float),
                    np.asarray(b['e'], float))
        best_E = st.get('best_E')
        if best_k and not (isinstance(best_E, (int, float)) and np.isfinite(best_E)):
            raise StoreDamagedError(self.store.task_dir / 'index.json',
                                    f'state.best_E must be a finite number, got {best_E!r}')
        self._r_ff = np.asarray(last['r_ff_next'], float)
        self.iteration = int(st['next_iteration'])
        self.gain_scale = float(st['gain_scale'])
        self.history = [float(h['E']) for h in index['history']]
        self.best_k = best_k
        self.best_E = float(best_E) if best_k else np.inf
        self._best = best

    def reset(self, clear_store: bool = True):
        """
        Back to r0 (k = 1); with a store, start its task afresh too.

        The store's task directory is moved aside, never deleted (see
        :meth:`~soft_ilc_ros.ilc.store.LearnerStore.clear`); returns where it went (or None).
        A damaged store is recovered this way (:attr:`store_error` is cleared).
        """
        aside = None
        if self.store is not None and clear_store:
            aside = self.store.clear()
        self._reset_memory()
        self.store_error = ''
        return aside

    def _check_usable(self) -> None:
        if self.store_error:
            raise StateError(self.store_error)

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def n_samples(self) -> int:
        return int(self.t.shape[0])

    # ------------------------------------------------------------------ trial
    def feedforward(self) -> np.ndarray:
        """r_ff^k (N, J) of the next trial (r0 for k = 1); refused while the store is damaged."""
        self._check_usable()
        return self._r_ff.copy()

    def online(self, idx: int, q, qd):
        """
        Feedback law at grid sample ``idx``: r = r_ff^k + K_on(t_idx) e   (24).

        Returns
        -------
        r, r_ff, r_fb : ndarray (J,)

        """
        e = np.stack([self.qhat[idx] - q, self.qhat_d_online[idx] - qd], axis=-1)   # (7) per joint
        r_fb = np.einsum('jc,jc->j', self.K_on[idx], e)                      # K_on,i e_i
        r_ff = self._r_ff[idx]
        return r_ff + r_fb, r_ff.copy(), r_fb

    def online_command(self, idx: int, q: np.ndarray, qd: np.ndarray):
        """
        :meth:`online` for the control step: ``(r, r_fb)`` from float arrays (J,).

        The same law, r = r_ff^k + K_on(t_idx) e (24), with the two error components applied
        column by column (no stacked error array, no copy of r_ff).
        """
        K = self.K_on[idx]                                                   # (J, 2)
        r_fb = K[:, 0] * (self.qhat[idx] - q) + K[:, 1] * (self.qhat_d_online[idx] - qd)
        return self._r_ff[idx] + r_fb, r_fb

    def finish_trial(self, q, qd, r_applied, aborted: bool = False,
                     reason: str = '') -> TrialResult:
        """
        Close trial k with its recorded (N, J) arrays; stores e^k, r^k (not yet updated).

        ``q`` are the measured positions on the grid, ``qd`` the on-line velocity estimates,
        ``r_applied`` the whole input applied (r^k of Algorithm 1).  An aborted trial is
        reported but never learned from.
        """
        N, J = self.n_samples, self.n_joints
        q = _as_grid('q', q, N, J)
        qd = _as_grid('qd', qd, N, J)
        r = _as_grid('r_applied', r_applied, N, J)
        r_fb = r - self._r_ff
        pos_err = self.qhat - q
        abs_err = np.abs(pos_err)
        E_j = np.trapz(abs_err, self.t, axis=0) / (self.t[-1] - self.t[0])   # (26) per joint
        rms_j = np.sqrt(np.mean(r_fb ** 2, axis=0))
        max_j = np.max(abs_err, axis=0)
        res = TrialResult(
            k=self.iteration,
            E=float(np.mean(E_j)),                                             # (26)
            feedback_rms=float(np.sqrt(np.mean(rms_j ** 2))),
            max_abs_e=float(np.max(max_j)),
            delta=list(self.delta),
            per_joint={'E': E_j.tolist(), 'feedback_rms': rms_j.tolist(),
                       'max_abs_e': max_j.tolist()},
            aborted=bool(aborted), reason=str(reason))
        if aborted:
            self._pending = None
            return res
        if self.options.offline_velocity == 'zero_phase':
            cutoff = self.options.offline_velocity_cutoff_hz or self.velocity_cutoff_hz
            e_v = zero_phase_derivative(pos_err, self.dt, cutoff)     # d/dt (qhat - q), no lag
        else:
            e_v = self.qhat_d_online - qd
        self._pending = {'result': res, 'q': q, 'qd': qd, 'r': r, 'r_fb': r_fb,
                         'e': np.stack([pos_err, e_v], axis=-1)}
        return res

    @property
    def has_pending_trial(self) -> bool:
        return self._pending is not None

    def discard_trial(self) -> None:
        """Forget the finished-but-not-learned trial (e.g. a replay, never learned from)."""
        self._pending = None

    def _apply_dead_zone(self, e):
        dz = self.options.dead_zone
        if dz <= 0:
            return e
        ep = e[..., 0]
        inside = np.abs(ep) <= dz
        out = e.copy()
        out[..., 0] = np.sign(ep) * np.maximum(np.abs(ep) - dz, 0.0)
        out[..., 1] = np.where(inside, 0.0, e[..., 1])
        return out

    def update(self) -> dict:
        """
        Off-line update r_ff^{k+1} = alpha r^k + K_off e^k (+ robust options); k += 1.

        Returns
        -------
        dict
            ``k`` (trial learned from), ``E``, ``rolled_back``, ``gain_scale``, ``best_k``,
            ``best_E``, ``compute_s`` and ``write_s`` (seconds), ``bytes``.

        """
        self._check_usable()
        if self._pending is None:
            raise StateError('update: no finished trial to learn from (run a trial first; '
                             'aborted trials are not learned from)')
        t0 = time.perf_counter()
        p = self._pending
        k, E = self.iteration, p['result'].E
        opt = self.options
        rolled_back = False
        gain_scale = self.gain_scale
        if opt.keep_best and self._best is not None and E > opt.rollback_tolerance * self.best_E:
            rolled_back = True                       # roll back to the best trial, learn slower
            gain_scale = max(opt.min_gain, gain_scale * opt.gain_shrink)
            base_ff, base_fb, base_e = self._best
        else:
            base_ff, base_fb, base_e = self._r_ff, p['r_fb'], p['e']
        best_k, best_E, best = self.best_k, self.best_E, self._best
        if E < best_E:
            best_k, best_E, best = k, E, (self._r_ff, p['r_fb'], p['e'])
        e = self._apply_dead_zone(base_e)
        # (6), (8): alpha r_fb + K_off e
        incr = self.alpha * base_fb + np.einsum('njc,njc->nj', self.K_off, e)
        incr = zero_phase_lowpass(incr, self.dt, opt.q_filter_cutoff_hz)         # Q-filter
        r_ff_next = self.alpha * base_ff + gain_scale * incr
        if opt.leak > 0:
            r_ff_next -= opt.leak * (base_ff - self.r0)
        problem = self.check_feedforward(r_ff_next, f'r_ff^{k + 1}')
        if problem:
            raise StateError(f'update of trial {k} refused: {problem}; the learner keeps '
                             f'r_ff^{k} (check the gains and the trial)')
        compute_s = time.perf_counter() - t0
        write_s, nbytes = 0.0, 0.0
        if self.store is not None:
            t1 = time.perf_counter()
            res = p['result']
            state = {'next_iteration': k + 1, 'gain_scale': gain_scale, 'best_k': best_k,
                     'best_E': float(best_E) if np.isfinite(best_E) else None,
                     'n_history': len(self.history) + 1}
            # memory changes only after the iteration is on disk (a failed write keeps k)
            nbytes = self.store.save_iteration(
                k,
                arrays={'t': self.t, 'q': p['q'], 'qd': p['qd'], 'e': p['e'], 'r': p['r'],
                        'r_ff': self._r_ff, 'r_fb': p['r_fb'], 'r_ff_next': r_ff_next},
                summary={'E': E, 'feedback_rms': res.feedback_rms, 'max_abs_e': res.max_abs_e,
                         'rolled_back': rolled_back, 'gain_scale': gain_scale},
                state=state)
            write_s = time.perf_counter() - t1
        self._r_ff = r_ff_next
        self.gain_scale = gain_scale
        self.best_k, self.best_E, self._best = best_k, best_E, best
        self.history.append(E)
        self.iteration = k + 1
        self._pending = None
        return {'k': k, 'E': E, 'rolled_back': rolled_back, 'gain_scale': self.gain_scale,
                'best_k': self.best_k, 'best_E': self.best_E, 'compute_s': compute_s,
                'write_s': write_s, 'bytes': nbytes}

    def state_dict(self) -> dict:
        """Small JSON-able state (next k, best, gain scale, E history length)."""
        return {'next_iteration': self.iteration, 'gain_scale': self.gain_scale,
                'best_k': self.best_k,
                'best_E': float(self.best_E) if np.isfinite(self.best_E) else None,
                'n_history': len(self.history)}
