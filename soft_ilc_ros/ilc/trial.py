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
One trial of the decentralized ILC law on stamped measurements (pure: no ROS, no wall clock).

:class:`TrialEngine` runs Algorithm 1's trial k (line 12) on a stream of stamped joint
positions.  The ROS controller node feeds it the driver's joint states; the offline runner feeds
it the simulated robot's measurements with synthetic stamps.  Both therefore share:

Phases, all clocked on the measurement stamps (grid period ``dt`` = 1 / control_rate)
    * homing (``homing_time``): r and d move from where the motors are to (r_ff^k(0), d(0));
      open loop.  r follows the polyline r_start -> ``homing_waypoints`` -> r_ff^k(0) (no
      waypoints: the straight line in joint space), each segment a minimum-jerk blend, rest to
      rest (no velocity or acceleration jump at a waypoint), its duration the share of
      ``homing_time`` of its joint-space length; d follows one minimum-jerk blend over the
      whole ``homing_time``.  Waypoints route the motion around what lies between the end of
      one trial and the start of the next (the obstacles of Experiment 4).
    * settle (``settle_time``, the paper's t_a): the law held at grid sample 0,
      r = r_ff^k(0) + K_on(0) e, so the trial starts at rest at qhat(0).
    * trial: grid samples 0 .. N-1 with r = r_ff^k + K_on e (24).

    Settle and trial run identically online and offline.  The offline runner has no homing
    phase: it places the simulated robot at rest at qhat(0), which is what homing achieves on
    a real robot (test/ros/test_parity.py checks node and runner agree to 1e-9 with
    ``homing_time = 0``).

Grid clocking
    The first state processed is grid sample ``-(n_home + n_settle)``; this fixes ``T0``, the
    stamp of grid sample 0.  The state stamped ``S`` is grid sample ``j = round((S - T0)/dt)``.
    A state whose sample was already processed (driver faster than the grid) is only recorded.

Given start (a synchronized group, :mod:`soft_ilc_ros.ilc.sync`)
    ``begin(wait_for_start=True)``: when homing and the minimum settle are done the engine
    keeps settling (closed loop at grid sample 0's law) and exposes :attr:`earliest_start`,
    the stamp its sample 0 would have had.  :meth:`start_at` then places grid sample 0 at the
    given ``T0`` (not before :attr:`earliest_start`, not in the past): the settle lasts until
    the state stamped nearest ``T0``, whose command is the trial's first.

Lead (delay compensation)
    The driver applies a command at its first cycle at or after the command's arrival
    (publish time + transport ``latency``), and, for an asynchronous driver (``min_lead = 1``),
    never at the cycle whose measurement it was computed from.  With the driver period ``Td``,
    the command computed from the state stamped ``S`` acts ``lead`` grid samples later::

        t_apply = S + Td max(ceil((clock() + latency - S) / Td), min_lead)
        lead    = clip(round((t_apply - S) / dt), 0, max_lead)

    The law is evaluated for the sample it acts on, a = j + lead, with the state predicted
    that far ahead (:func:`~soft_ilc_ros.ilc.filters.predict_state`): the delay-compensated ILC.

Missing samples
    Grid samples that no state landed on (a slower driver, a late state covering several
    samples) get positions interpolated linearly between the neighbouring stamped states: the
    velocity filter is stepped once per grid sample with them, and q^k is the stamped
    positions interpolated onto ``T0 + t``.  One command is sent for a state covering several
    samples.

Applied input
    r^k handed to the update is the command ACTUALLY in effect on each grid interval
    [t_j, t_j+1), rebuilt by :class:`CommandLog` from the publish times, the source stamps and
    the driver's cycle stamps (so a late command is accounted where it acted).

Clocks (the driver's stamps against the injected clock)
    Each state's apparent delay ``clock() - stamp`` is transport + processing delay plus the
    offset between the two clocks.  The median over the first :data:`CLOCK_WINDOW` states
    estimates the offset: a median below ``-CLOCK_TOLERANCE`` (stamps in the future) is a
    driver clock ahead of this one and is compensated (every use of ``clock()`` becomes
    ``clock() - offset``) up to :data:`MAX_CLOCK_OFFSET`; beyond, the trial aborts naming the
    clocks.  A positive offset cannot be told from latency: up to ``state_timeout`` it is
    handled as latency, beyond it the states are stale and the trial aborts (the message says a
    driver clock behind looks the same).  The drift (slope of the compensated delay over the
    trial, ppm) is reported with the offset in the outcome's ``timing``.
    A state is REJECTED (counted in ``timing['rejected_states']``, never recorded, learned from
    or answered; its driver cycle, one period after the last accepted one, still counts for the
    applied-r reconstruction) when its stamp is not after the last accepted one (out of order:
    a stamp from the past, a clock stepped back) or lies more than ``CLOCK_TOLERANCE`` in the
    future of the compensated clock.  No accepted state for ``state_timeout`` aborts (naming the
    rejections); more than :data:`MAX_REJECTED_FRACTION` of the trial's samples rejected aborts
    too.

Aborts (the trial is then never learned from)
    |qhat - q| above ``abort_error`` anywhere: in the trial, while settling (against qhat(0))
    and while homing (against the commanded homing path: the r path, one sample behind, minus
    the spring deflection r - q blended, in proportion to the path length done, from its value
    at the first measured position to r_ff^k(0) - qhat(0); with no waypoints the minimum-jerk
    line from the first measured position to qhat(0)); the message names the joint.  A state
    older than ``state_timeout`` when processed (stale), a gap in the accepted stamps longer
    than ``MAX_GAP_SAMPLES`` periods or ``state_timeout`` (detected at the state after the
    gap), the clock problems above, a non-finite command, or :meth:`TrialEngine.abort` (the
    node's ``~/abort`` and its wait timeout).  An r_ff^k the learner finds unusable (NaN,
    outside its actuator range) is refused by :meth:`TrialEngine.begin`, before anything moves.

The clock is injected: a callable returning the current time on the stamps' time base, in s
(the node passes its ROS clock, so ``use_sim_time`` works; the runner synthesizes the publish
time from the stamps and its ``command_delay``).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
import math

import numpy as np

from soft_ilc_ros.errors import ConfigError, SoftIlcError, StateError
from soft_ilc_ros.ilc.filters import MAX_PREDICTION, predict_state, VelocityFilter
from soft_ilc_ros.ilc.learner import TrialResult

__all__ = ['TrialEngine', 'TrialAborted', 'Command', 'TrialOutcome', 'StampedBuffer',
           'CommandLog', 'minimum_jerk_blend', 'stale_reason', 'HELD', 'MAX_GAP_SAMPLES',
           'MAX_LEAD', 'CLOCK_TOLERANCE', 'MAX_CLOCK_OFFSET', 'CLOCK_WINDOW',
           'MAX_REJECTED_FRACTION']

#: A trial whose stamped states have a gap longer than this many control periods is aborted.
MAX_GAP_SAMPLES = 50
#: Largest feed-forward lead (grid samples) used to compensate the command delay.
MAX_LEAD = 4
#: Source index of the command held before the first logged one.
HELD = -(1 << 50)
#: Stamps up to this far in the future of the (compensated) clock are jitter, not an offset (s).
CLOCK_TOLERANCE = 0.01
#: Largest driver clock lead compensated (s); a larger one aborts the trial.
MAX_CLOCK_OFFSET = 0.1
#: States whose apparent delays estimate the clock offset (the first ones of a trial).
CLOCK_WINDOW = 20
#: A trial with more rejected states than this fraction of its samples is aborted.
MAX_REJECTED_FRACTION = 0.01


class TrialAborted(SoftIlcError):
    """The running trial was aborted (abort request, stale states, gap, excessive error)."""


def stale_reason(age: float, timeout: float) -> str:
    """Abort message for joint states ``age`` s old (limit ``timeout`` s)."""
    return f'joint states stale: last one {age:.3f} s old (state_timeout = {timeout:g} s)'


def minimum_jerk_blend(s: float) -> float:
    """
    Minimum-jerk blend 10 s^3 - 15 s^4 + 6 s^5 of s clipped to [0, 1].

    Zero velocity and acceleration at both ends.
    """
    s = min(max(s, 0.0), 1.0)
    return s ** 3 * (10.0 - 15.0 * s + 6.0 * s * s)


# ============================================================================ records
class StampedBuffer:
    """Growable record of the stamped positions of one trial."""

    def __init__(self, n_joints: int, capacity: int = 1024):
        self.n_joints = int(n_joints)
        self._t = np.empty(capacity)
        self._q = np.empty((capacity, self.n_joints))
        self.size = 0
        self.gap_at = math.nan

    def start(self, capacity: int) -> None:
        """Empty the buffer, reusing its memory when it is large enough."""
        if capacity > self._t.shape[0]:
            self._t = np.empty(capacity)
            self._q = np.empty((capacity, self.n_joints))
        self.size = 0
        self.gap_at = math.nan

    def append(self, stamp: float, q) -> None:
        """Record position ``q`` (J,) stamped ``stamp`` (s)."""
        if self.size == self._t.shape[0]:
            self._t = np.concatenate([self._t, np.empty_like(self._t)])
            self._q = np.concatenate([self._q, np.empty_like(self._q)])
        self._t[self.size] = stamp
        self._q[self.size] = q
        self.size += 1

    @property
    def stamps(self) -> np.ndarray:
        """Stamps recorded so far (a view, in arrival order)."""
        return self._t[:self.size]

    def resample(self, t_abs: np.ndarray):
        """
        Positions linearly interpolated at the stamps ``t_abs`` (N,).

        Returns
        -------
        q : ndarray (N, J) or None
            None with fewer than 2 recorded samples.
        max_gap : float
            Largest spacing of the stamped samples over the span of ``t_abs`` (including the
            distance from the grid ends to the nearest sample), s.  Where it starts (relative to
            ``t_abs[0]``) is left in :attr:`gap_at`.

        """
        if self.size < 2:
            return None, math.inf
        order = np.argsort(self._t[:self.size], kind='stable')
        t = self._t[:self.size][order]
        q = self._q[:self.size][order]
        lo = max(int(np.searchsorted(t, t_abs[0], 'right')) - 1, 0)
        hi = min(int(np.searchsorted(t, t_abs[-1], 'left')) + 1, len(t))
        span = t[lo:hi]
        inner = float(np.max(np.diff(span))) if len(span) > 1 else math.inf
        head = max(0.0, float(span[0] - t_abs[0])) if len(span) else math.inf
        tail = max(0.0, float(t_abs[-1] - span[-1])) if len(span) else math.inf
        max_gap = max(inner, head, tail)
        if len(span) > 1 and inner >= max_gap:
            self.gap_at = float(span[int(np.argmax(np.diff(span)))] - t_abs[0])
        else:
            self.gap_at = 0.0 if head >= tail else float(t_abs[-1] - t_abs[0])
        q_grid = np.empty((len(t_abs), self.n_joints))
        for j in range(self.n_joints):
            q_grid[:, j] = np.interp(t_abs, t, q[:, j])
        return q_grid, max_gap


class CommandLog:
    """
    Commands of one trial with their publish times, to rebuild the input actually applied.

    At each of its cycles (stamp ``S_m``: it measures, stamps, then takes the latest command
    received) the driver applies the last command that reached it, and that command acts until
    the next cycle.  Command ``i``, computed from the state stamped ``s_i`` and published at
    ``p_i``, reaches the driver at ``p_i + latency``; its first cycle is the first ``S_m`` at or
    after that arrival and, when ``min_lead`` >= 1, after ``s_i``.
    """

    def __init__(self, n_joints: int, capacity: int = 1024):
        self.n_joints = int(n_joints)
        self._p = np.empty(capacity)
        self._s = np.empty(capacity)
        self._a = np.empty(capacity, dtype=np.int64)
        self._r = np.empty((capacity, self.n_joints))
        self.size = 0

    def start(self, capacity: int, r_hold) -> None:
        """Empty the log; seed it with the command held before the first one (``r_hold`` (J,))."""
        if capacity + 1 > self._p.shape[0]:
            self._p = np.empty(capacity + 1)
            self._s = np.empty(capacity + 1)
            self._a = np.empty(capacity + 1, dtype=np.int64)
            self._r = np.empty((capacity + 1, self.n_joints))
        self.size = 0
        self.append(-math.inf, -math.inf, HELD, r_hold)

    def append(self, t_pub: float, stamp: float, source: int, r) -> None:
        """
        Log command ``r`` (J,) published at ``t_pub``, computed from grid sample ``source``.

        ``stamp`` is the stamp of the state it was computed from.
        """
        if self.size == self._p.shape[0]:
            arrays = (self._p, self._s, self._a, self._r)
            self._p, self._s, self._a, self._r = [np.concatenate([x, np.empty_like(x)])
                                                  for x in arrays]
        i = self.size
        self._p[i], self._s[i], self._a[i], self._r[i] = t_pub, stamp, source, r
        self.size += 1

    def shift(self, n: int) -> None:
        """Renumber the logged source samples for a grid moved ``n`` samples later."""
        self._a[1:self.size] -= int(n)

    def applied(self, cycle_stamps, t_query, latency: float, min_lead: int = 1):
        """
        Return the command in effect at each time ``t_query`` (N,).

        Parameters
        ----------
        cycle_stamps : array_like (M,)
            Stamps of the driver cycles (its joint-state stamps).
        t_query : array_like (N,)
            Query times, s.
        latency : float
            Command transport delay controller -> driver, s.
        min_lead : int
            1: a command never acts at the cycle it was computed from (asynchronous driver);
            0: it may (a driver that waits for the command).

        Returns
        -------
        r : ndarray (N, J)
            Applied command.
        source : ndarray (N,) of int
            Grid sample each applied command was computed from (``HELD``: the command held
            before the first logged one).

        """
        n = self.size
        cyc = np.sort(np.asarray(cycle_stamps, float))
        arrive = np.maximum.accumulate(self._p[:n]) + latency
        first = np.searchsorted(cyc, arrive, 'left')
        if min_lead >= 1:
            first = np.maximum(first, np.searchsorted(cyc, self._s[:n], 'right'))
        first[0] = 0                                           # the held command: from the start
        # the latest command whose first cycle is at or before cycle m (suffix minimum)
        earliest = np.minimum.accumulate(first[::-1])[::-1]
        m = np.searchsorted(cyc, np.asarray(t_query, float), 'right') - 1
        idx = np.searchsorted(earliest, np.maximum(m, 0), 'right') - 1
        idx = np.clip(idx, 0, None)
        return self._r[idx].copy(), self._a[idx].copy()


# ============================================================================ engine
@dataclass
class Command:
    """
    A command to send, computed from one state.

    Attributes
    ----------
    r, d : ndarray (J,)
        Motor position and stiffness inputs.
    stamp : float
        Stamp of the state it was computed from (s).
    phase : str
        ``'homing'``, ``'settle'`` or ``'trial'``.
    samples : range
        Trial grid samples (0..N-1) this state covered (empty before sample 0).
    lead : int
        Grid samples between the state and the action of the command.

    """

    r: np.ndarray
    d: np.ndarray
    stamp: float
    phase: str
    samples: range
    lead: int


@dataclass
class TrialOutcome:
    """
    What a finished (or aborted) trial produced.

    Attributes
    ----------
    result : TrialResult
        Figures of trial k (of the part run when aborted; NaN if under 2 samples).
    q, qd, r : ndarray (N, J) or None
        Positions on the grid, on-line velocity estimates, applied input (None when aborted).
    reason : str
        Empty, or why the trial was aborted.
    timing : dict
        Mean lead, latency and driver period used, and (when not aborted) the measured
        measurement-to-action delay (p50/max, samples) and the number of mispredicted samples.

    """

    result: TrialResult
    q: np.ndarray | None
    qd: np.ndarray | None
    r: np.ndarray | None
    reason: str = ''
    timing: dict = field(default_factory=dict)

    @property
    def aborted(self) -> bool:
        """Whether the trial was aborted."""
        return bool(self.reason)


class TrialEngine:
    """
    Trial k of an :class:`~soft_ilc_ros.ilc.learner.ILCLearner` on stamped measurements.

    Use: :meth:`begin`, then :meth:`step` on each state (and :meth:`record` on states
    superseded before they could be processed) until :attr:`done`, then :meth:`finish`.
    Not thread-safe: one thread drives it.

    Parameters
    ----------
    learner : ILCLearner
        The law (:meth:`~ILCLearner.online`), r_ff^k, d, qhat and the trial grid.
    clock : callable
        Returns the current time on the stamps' time base (s).
    homing_time, settle_time : float
        Durations of the homing and settle phases (s, rounded to grid samples).
    abort_error : float or None
        Abort threshold on |qhat - q| (rad); None never aborts on the error.
    trial_abort_error : float or None
        Threshold of the trial phase itself (contact-tolerant abort): a robot blocked by an
        obstacle deflects its soft joints by more than ``abort_error`` and is learned from, not
        aborted, while |qhat - q| stays below this (a robot running away, or pushed beyond what
        a contact of soft joints explains, still aborts); homing and settle keep
        ``abort_error``.  None = ``abort_error`` everywhere.
    state_timeout : float
        A state older than this when processed is stale (s); also bounds the allowed gap.
    min_lead : int
        1 for a driver that applies commands at its next cycle (the ROS drivers), 0 for one
        that waits for the command of its measurement (the ideal loop).
    max_lead : int
        Largest lead compensated (grid samples).
    velocity_cutoff_hz : float, optional
        Cutoff of the on-line velocity filter; default the learner's.
    homing_waypoints : array_like, optional
        Joint-space motor positions r (rad) homing passes through, in order, before r_ff^k(0):
        (W, J), or flat with J values per waypoint; finite and, when the learner has
        ``r_limits``, inside them.  None or empty: the straight line.  Used only with
        ``homing_time`` > 0.

    """

    def __init__(self, learner, clock, homing_time: float = 0.0, settle_time: float = 0.0,
                 abort_error: float | None = None, state_timeout: float = math.inf,
                 min_lead: int = 1, max_lead: int = MAX_LEAD,
                 velocity_cutoff_hz: float | None = None,
                 trial_abort_error: float | None = None, homing_waypoints=None):
        self.learner = learner
        self.clock = clock
        self.dt = float(learner.dt)
        for name, v in (('homing_time', homing_time), ('settle_time', settle_time)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f'{name}: must be a finite number >= 0 (s), got {v!r}')
        if abort_error is not None and not abort_error >= 0:
            raise ConfigError(f'abort_error: must be >= 0 rad, got {abort_error!r}')
        if trial_abort_error is not None and not trial_abort_error >= 0:
            raise ConfigError(f'contact_abort_error: must be >= 0 rad, got {trial_abort_error!r}')
        if not state_timeout > 0:
            raise ConfigError(f'state_timeout: must be > 0 s, got {state_timeout!r}')
        if min_lead not in (0, 1) or int(max_lead) != max_lead or max_lead < min_lead:
            raise ConfigError(f'min_lead/max_lead: need min_lead in (0, 1) and max_lead >= '
                              f'min_lead, got {min_lead!r}, {max_lead!r}')
        self.n_home = int(round(homing_time / self.dt))
        self.homing_waypoints = self._check_waypoints(homing_waypoints)
        self.n_settle = int(round(settle_time / self.dt))
        self.abort_error = abort_error
        self.trial_abort_error = abort_error if trial_abort_error is None else trial_abort_error
        self.state_timeout = float(state_timeout)
        self.gap_limit = min(MAX_GAP_SAMPLES * self.dt, self.state_timeout)
        self.min_lead, self.max_lead = int(min_lead), int(max_lead)
        J = learner.n_joints
        self.filter = VelocityFilter(J, self.dt, velocity_cutoff_hz or learner.velocity_cutoff_hz)
        self._buffer = StampedBuffer(J)
        self._log = CommandLog(J)
        self.wait_for_start = False
        self.earliest_start = None
        self.running = False
        self.done = False
        self.reason = ''

    def _check_waypoints(self, waypoints) -> np.ndarray:
        """Return the homing waypoints as (W, J) after checking them (ConfigError)."""
        J = self.learner.n_joints
        if waypoints is None:
            return np.empty((0, J))
        try:
            w = np.asarray(waypoints, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f'homing_waypoints: must be numbers (rad), got {waypoints!r}') \
                from exc
        if w.size == 0:
            return np.empty((0, J))
        if w.ndim > 2 or (w.ndim == 2 and w.shape[1] != J) or w.size % J:
            raise ConfigError(f'homing_waypoints: must hold {J} values (one per joint: '
                              f'{", ".join(self.learner.joints)}) per waypoint, got {w.size} '
                              f'values {w.reshape(-1).tolist()}')
        w = w.reshape(-1, J)
        if not np.all(np.isfinite(w)):
            raise ConfigError(f'homing_waypoints: must be finite, got {w.reshape(-1).tolist()}')
        limits = getattr(self.learner, 'r_limits', None)
        if limits is not None:
            lo, hi = limits
            bad = np.argwhere((w < lo) | (w > hi))
            if bad.size:
                i, jj = bad[0]
                raise ConfigError(
                    f'homing_waypoints: waypoint {i + 1} {self.learner.joints[jj]} = '
                    f'{w[i, jj]:g} rad is outside the actuator range [{lo:g}, {hi:g}] rad')
        return w

    def _plan_homing(self, q0) -> None:
        """
        Plan the homing path from the command in effect and the first measured position ``q0``.

        Segment k joins points P_k, P_k+1 of r_start -> waypoints -> r_ff^k(0) over the grid
        samples [tau_k, tau_k+1] of homing, tau proportional to the cumulative joint-space
        length; the spring deflection r - q expected along it goes from r_start - q0 to
        r_ff^k(0) - qhat(0) with the length done.
        """
        pts = np.vstack([self.r_start, self.homing_waypoints, self.r_goal])
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        total = float(np.sum(seg))
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        frac = cum / total if total > 0 else np.zeros_like(cum)
        self._home_pts, self._home_frac = pts, frac
        self._home_tau = frac * self.n_home
        self._home_total = total
        self._home_dev0 = self.r_start - q0                  # r - q at the start
        self._home_dev1 = self.r_goal - self.learner.qhat[0]  # r - q at qhat(0)

    def homing_point(self, x: float) -> tuple:
        """
        Return ``(r, w)`` of the homing path at ``x`` grid samples after its start.

        r (J,) is the commanded motor position, w the fraction of the path length done (the
        time blend when the path has no length).  Call after the first homing state.
        """
        x = min(max(float(x), 0.0), float(self.n_home))
        pts, tau = self._home_pts, self._home_tau
        if self._home_total <= 0.0:
            return pts[0].copy(), minimum_jerk_blend(x / self.n_home) if self.n_home else 1.0
        k = int(np.searchsorted(tau, x, 'right')) - 1
        k = min(max(k, 0), len(pts) - 2)
        span = tau[k + 1] - tau[k]
        b = minimum_jerk_blend((x - tau[k]) / span) if span > 0 else 1.0
        r = pts[k] + b * (pts[k + 1] - pts[k])
        w = self._home_frac[k] + b * (self._home_frac[k + 1] - self._home_frac[k])
        return r, float(w)

    @property
    def n_pre(self) -> int:
        """Grid samples before trial sample 0 (homing + settle)."""
        return self.n_home + self.n_settle

    # ------------------------------------------------------------------ trial
    def begin(self, r_start=None, d_start=None, latency: float = 0.0,
              driver_period: float | None = None, wait_for_start: bool = False) -> None:
        """
        Start trial k of the learner.

        Parameters
        ----------
        r_start, d_start : array_like (J,), optional
            Command in effect now (the start of homing); default (r_ff^k(0), d(0)).
        latency : float
            Command transport delay estimate (s, >= 0).
        driver_period : float, optional
            Period of the driver cycles (s); default ``dt``.
        wait_for_start : bool
            Settle until :meth:`start_at` gives the start (grid sample 0) instead of starting
            right after ``settle_time``.

        """
        L = self.learner
        N, J = L.n_samples, L.n_joints
        self.r_ff = L.feedforward()                       # r_ff^k, fixed during the trial
        self.d = L.d
        self.r_goal = self.r_ff[0].copy()
        self.r_start = self.r_goal.copy() if r_start is None else np.asarray(r_start, float)
        self.d_start = self.d[0].copy() if d_start is None else np.asarray(d_start, float)
        self.latency = max(float(latency), 0.0)
        self.driver_period = float(driver_period) if driver_period else self.dt
        self.qd = np.zeros((N, J))
        self.feedback = np.zeros((N, J))                  # K_on e planned for each sample
        self.leads = np.zeros(N, dtype=np.int64)
        cap = int((self.n_pre + N) * max(self.dt / max(self.driver_period, 1e-4), 1.0)) + 64
        self._buffer.start(cap)
        self._log.start(self.n_pre + N + 8, self.r_start)
        self.T0 = None
        self.next_idx = -self.n_pre
        self._filter_on = False
        self._q_last = None
        self._q_home0 = None
        self._settling = False
        self._step_stamp = -math.inf           # stamp of the last state that set next_idx
        self.wait_for_start = bool(wait_for_start)
        self._start_given = False
        self.earliest_start = None
        problem = L.check_feedforward(self.r_ff, f'r_ff^{L.iteration}')
        if problem:
            raise StateError(f'trial {L.iteration} refused before homing: {problem}')
        # clock agreement
        self.clock_offset = 0.0
        self._est = []                                  # apparent delays of the first states
        self._delays = deque(maxlen=self.n_pre + N + 64)  # (stamp, compensated delay)
        self.rejected = {'out_of_order': 0, 'future': 0}
        self._worst = {'out_of_order': 0.0, 'future': 0.0}
        self._last_stamp = -math.inf
        self._last_accept_now = None
        self._virtual = []                  # driver cycles whose states were rejected
        self.running, self.done, self.reason = True, False, ''

    @property
    def waiting(self) -> bool:
        """Whether the trial waits for :meth:`start_at` (settling until the start is given)."""
        return self.running and not self.done and self.wait_for_start and not self._start_given

    def start_at(self, T0: float) -> None:
        """
        Place grid sample 0 at the stamp ``T0`` (s); the engine settles until then.

        Only with ``begin(wait_for_start=True)``, once the minimum settle is over
        (:attr:`earliest_start` known).  A ``T0`` before :attr:`earliest_start` or already
        passed (the last processed state is nearer ``T0`` than the previous grid sample)
        aborts the trial.

        Raises
        ------
        StateError
            Not waiting for a start, or homing and the minimum settle not over yet.

        """
        if not self.waiting:
            raise StateError('TrialEngine.start_at: the trial does not wait for a start '
                             '(begin(wait_for_start=True), once)')
        if self.earliest_start is None:
            raise StateError('TrialEngine.start_at: homing and settle_time are not over yet '
                             '(earliest_start unknown)')
        T0, dt = float(T0), self.dt
        earliest = self.earliest_start
        if T0 < earliest - 1e-9:
            self.abort(f'start at {T0:.3f} s given before this trial can start ({earliest:.3f} '
                       's: homing and settle_time not over)')
            return
        next_idx = int(round((self._step_stamp - T0) / dt)) + 1
        if next_idx > 0:
            self.abort(f'start at {T0:.3f} s given too late: the state stamped '
                       f'{self._step_stamp:.3f} s was already processed (start missed by '
                       f'{self._step_stamp - T0:.3f} s)')
            return
        self._log.shift(self.next_idx - next_idx)
        self.T0, self.next_idx = T0, next_idx
        self._start_given = True

    def now(self) -> float:
        """Return the injected clock minus the estimated clock offset: the driver's time base."""
        return self.clock() - self.clock_offset

    def _admit(self, stamp: float, now: float) -> bool:
        """
        Check a state's stamp against the last accepted one and the clock; count rejections.

        Raises TrialAborted when the clocks disagree beyond the bounds, or when no state was
        accepted for ``state_timeout``.
        """
        if stamp <= self._last_stamp:
            kind, by = 'out_of_order', self._last_stamp - stamp
        else:
            apparent = now - stamp
            if len(self._est) < CLOCK_WINDOW:
                self._est.append(apparent)
                base = float(np.median(self._est))
                self.clock_offset = base if base < -CLOCK_TOLERANCE else 0.0
                if len(self._est) == CLOCK_WINDOW and -self.clock_offset > MAX_CLOCK_OFFSET:
                    raise TrialAborted(
                        f"clocks disagree: the driver's joint-state stamps are "
                        f'{-self.clock_offset:.3f} s ahead of the clock of this node (more than '
                        f'{MAX_CLOCK_OFFSET:g} s is not compensated); synchronize the clocks '
                        '(chrony/PTP, README "Clocks")')
            delay = apparent - self.clock_offset
            if delay >= -CLOCK_TOLERANCE:
                self._last_stamp = stamp
                self._last_accept_now = now
                self._delays.append((stamp, delay))
                return True
            kind, by = 'future', -delay
        self.rejected[kind] += 1
        self._worst[kind] = max(self._worst[kind], by)
        if math.isfinite(self._last_stamp):  # the driver did run that cycle: one period on
            last = max([self._last_stamp] + self._virtual[-1:])
            self._virtual.append(last + self.driver_period)
        if self._last_accept_now is not None and \
                now - self._last_accept_now > self.state_timeout:
            raise TrialAborted(
                f'no usable joint state for {now - self._last_accept_now:.3f} s (state_timeout '
                f'= {self.state_timeout:g} s): {self._rejected_text()}')
        return False

    def _rejected_text(self) -> str:
        parts = []
        if self.rejected['out_of_order']:
            parts.append(f'{self.rejected["out_of_order"]} stamps out of order (up to '
                         f'{self._worst["out_of_order"]:.3f} s before the last accepted one: a '
                         "stamp from the past or the driver's clock stepped back)")
        if self.rejected['future']:
            parts.append(f'{self.rejected["future"]} stamps in the future (up to '
                         f'{self._worst["future"]:.3f} s ahead of this clock)')
        return ('rejected ' + ' and '.join(parts)) if parts else 'no state rejected'

    def record(self, stamp: float, q) -> None:
        """Record a stamped state without computing a command (a superseded state)."""
        if not self.running or self.done:
            return
        try:
            if self._admit(float(stamp), self.clock()):
                self._buffer.append(float(stamp), np.asarray(q, float))
        except TrialAborted as exc:
            self.abort(str(exc))

    def step(self, stamp: float, q) -> Command | None:
        """
        Process the newest state; returns the command to send (None: nothing to send).

        An abort condition ends the trial (:attr:`done`, :attr:`reason`) and returns None.
        """
        if not self.running or self.done:
            return None
        stamp = float(stamp)
        q = np.asarray(q, float).reshape(-1)
        try:
            prev = self._last_stamp
            if not self._admit(stamp, self.clock()):
                return None
            self._buffer.append(stamp, q)
            return self._step(stamp, q, prev)
        except TrialAborted as exc:
            self.abort(str(exc))
            return None

    def _check_error(self, e_abs: np.ndarray, where: str, trial: bool = False) -> None:
        limit = self.trial_abort_error if trial else self.abort_error
        if limit is None:
            return
        err = float(e_abs.max())
        if err > limit:
            name = ('contact_abort_error' if trial and limit != self.abort_error
                    else 'abort_error')
            raise TrialAborted(
                f'|qhat - q| = {err:.3f} rad ({self.learner.joints[int(np.argmax(e_abs))]}) '
                f'{where} exceeds {name} = {limit:g} rad')

    def _step(self, stamp: float, q: np.ndarray, prev: float) -> Command | None:
        L, dt, N = self.learner, self.dt, self.learner.n_samples
        if self.T0 is None:
            self.T0 = stamp + self.n_pre * dt           # the first state is sample -n_pre
        elif stamp - prev > self.gap_limit:
            raise TrialAborted(self._gap_reason(stamp - prev, prev - self.T0))
        j = int(round((stamp - self.T0) / dt))
        if j < self.next_idx:                           # driver faster than the grid
            return None
        if j >= 0 and self.waiting:                     # settled: keep settling at sample -1
            if self.earliest_start is None:
                self.earliest_start = self.T0
            shift = j + 1
            self.T0 += shift * dt
            self.next_idx -= shift
            self._log.shift(shift)
            self._settling = True
            j = -1
        j = min(j, N - 1)
        self._step_stamp = stamp
        now = self.now()
        if now - stamp > self.state_timeout:
            hint = (" (every state this old from the start: the driver's clock may be behind "
                    'this one, README "Clocks")' if len(self._delays) <= CLOCK_WINDOW else '')
            raise TrialAborted(stale_reason(now - stamp, self.state_timeout) + hint)
        first = self.next_idx
        self.next_idx = j + 1
        if j < -self.n_settle and not self._settling:   # homing: open loop in r and d
            i = j + self.n_pre + 1
            b = minimum_jerk_blend(i / self.n_home)
            if self._q_home0 is None:
                self._q_home0 = q.copy()
                self._plan_homing(self._q_home0)
            r_prev, w_prev = self.homing_point(i - 1)     # what acts at this sample
            q_path = r_prev - self._home_dev0 + w_prev * (self._home_dev0 - self._home_dev1)
            self._check_error(np.abs(q_path - q), f'while homing (t = {(j + self.n_pre) * dt:.3f}'
                                                  ' s, against the homing path)')
            r, _ = self.homing_point(i)
            d = self.d_start + b * (self.d[0] - self.d_start)
            self._log.append(self.now(), stamp, j, r)
            return Command(r, d, stamp, 'homing', range(0), 0)
        self._settling = True
        if not self._filter_on:                         # the filter starts at rest here
            self.filter.reset(q)
            self._q_last, self._filter_on, first = q, True, j
        # one filter step per grid sample; skipped samples get interpolated positions
        n_steps = j + 1 - first
        q_last = self._q_last
        if n_steps == 1:                                # the usual case: one sample, q itself
            q_prev = q_last
            qd = self.filter.step_unchecked(q)
            if first >= 0:
                self.qd[first] = qd
        for i in range(1, n_steps + 1) if n_steps != 1 else ():
            q_prev = q_last + (q - q_last) * ((i - 1) / n_steps)
            qd = self.filter.step(q_last + (q - q_last) * (i / n_steps))
            if first + i - 1 >= 0:
                self.qd[first + i - 1] = qd
        self._q_last = q
        if j >= 0:
            self._check_error(np.abs(L.qhat[j] - q), f'at t = {L.t[j]:.3f} s', trial=True)
        else:
            self._check_error(np.abs(L.qhat[0] - q), 'while settling at qhat(0)')
        lead = self._lead(stamp, now)
        a = min(max(j + lead, 0), N - 1)
        horizon = min(a - j if j >= 0 else lead, MAX_PREDICTION)
        q_pred, qd_pred = predict_state(self.filter, q, q_prev, qd, horizon)
        r, r_fb = L.online_command(a, q_pred, qd_pred)   # (24) at the sample it will act on
        if not np.isfinite(r).all():
            raise TrialAborted(f'non-finite command r = {r.tolist()} at grid sample {j} '
                               '(not sent)')
        if j >= 0:
            self.leads[j] = lead
        if j + lead >= 0:
            self.feedback[a] = r_fb
        self._log.append(self.now(), stamp, j, r)
        if j == N - 1:
            self.done = True
        samples = range(max(first, 0), j + 1) if j >= 0 else range(0)
        return Command(r, self.d[a].copy(), stamp, 'trial' if j >= 0 else 'settle', samples,
                       lead)

    def _partial_result(self, reason: str) -> TrialResult:
        """Figures of an aborted trial over the grid samples it reached (NaN: fewer than 2)."""
        L = self.learner
        n = self.next_idx if self.T0 is not None else 0
        E = rms = max_e = math.nan
        if n >= 2:
            q, _ = self._buffer.resample(self.T0 + L.t[:n])
            if q is not None:
                err = np.abs(L.qhat[:n] - q)
                E = float(np.mean(np.trapz(err, L.t[:n], axis=0)) / (L.t[n - 1] - L.t[0]))
                rms = float(np.sqrt(np.mean(self.feedback[:n] ** 2)))
                max_e = float(np.max(err))
        return TrialResult(k=L.iteration, E=E, feedback_rms=rms, max_abs_e=max_e,
                           delta=list(L.delta), aborted=True, reason=reason)

    def _lead(self, stamp: float, now: float) -> int:
        Td = self.driver_period
        cycles = max(math.ceil((now + self.latency - stamp) / Td), self.min_lead)
        t_apply = stamp + Td * cycles
        return int(min(max(round((t_apply - stamp) / self.dt), 0), self.max_lead))

    def _gap_reason(self, gap: float, at: float) -> str:
        return (f'joint states have a gap of {gap:.3f} s at t = {at:.3f} s of the trial '
                f'(allowed: {MAX_GAP_SAMPLES} control periods or state_timeout, '
                f'{self.gap_limit:.3f} s)')

    def clock_report(self) -> dict:
        """Clock agreement of the trial so far: offset, drift, delays, rejected states."""
        out = {'clock_offset_ms': round(self.clock_offset * 1e3, 3),
               'rejected_states': dict(self.rejected)}
        if len(self._delays) >= 2:
            st, dl = np.array(self._delays).T
            out['apparent_delay_ms_p50'] = round(float(np.median(dl)) * 1e3, 3)
            span = float(st[-1] - st[0])
            if span > 0:
                slope = np.polyfit(st - st[0], dl, 1)[0]
                out['clock_drift_ppm'] = round(float(slope) * 1e6, 1)
        return out

    def abort(self, reason: str) -> None:
        """End the running trial as aborted (it will not be learned from)."""
        if self.running and not self.reason:
            self.reason = str(reason)
        self.done = True

    def finish(self) -> TrialOutcome:
        """
        Close the trial: resample q, rebuild the applied r, and close trial k in the learner.

        Raises
        ------
        StateError
            No trial running.

        """
        if not self.running:
            raise StateError('TrialEngine.finish: no trial running (call begin first)')
        self.running = False
        L, dt = self.learner, self.dt
        N = L.n_samples
        timing = {'lead_samples_mean': round(float(np.mean(self.leads)), 3),
                  'latency_ms': round(self.latency * 1e3, 3),
                  'driver_period_ms': round(self.driver_period * 1e3, 3)}
        timing.update(self.clock_report())
        reason = self.reason
        if not reason and self.next_idx < N:
            reason = f'trial ended at grid sample {self.next_idx} of {N}'
        n_rejected = sum(self.rejected.values())
        if not reason and n_rejected > MAX_REJECTED_FRACTION * N:
            reason = (f'{n_rejected} joint states rejected (more than '
                      f'{MAX_REJECTED_FRACTION:.0%} of {N} samples): {self._rejected_text()}')
        q_grid = None
        if not reason and self.T0 is not None:
            q_grid, max_gap = self._buffer.resample(self.T0 + L.t)
            if q_grid is None or max_gap > self.gap_limit:
                reason = self._gap_reason(max_gap, self._buffer.gap_at)
        if reason:
            L.discard_trial()
            return TrialOutcome(self._partial_result(reason), None, None, None, reason, timing)
        cycles = self._buffer.stamps
        if self._virtual:
            cycles = np.concatenate([cycles, self._virtual])
        r_applied, source = self._log.applied(cycles, self.T0 + L.t + 0.5 * dt,
                                              self.latency, self.min_lead)
        delay = np.arange(N) - source                  # grid samples from measurement to action
        valid = delay[source > HELD]
        timing['delay_samples_p50'] = float(np.median(valid)) if len(valid) else None
        timing['delay_samples_max'] = int(np.max(valid)) if len(valid) else None
        inside = source >= 0
        timing['mispredicted_samples'] = int(np.sum(delay[inside] != self.leads[source[inside]]))
        res = L.finish_trial(q_grid, self.qd, r_applied)
        return TrialOutcome(res, q_grid, self.qd.copy(), r_applied, '', timing)
