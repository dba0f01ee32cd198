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
Learning law of Algorithm 1 / (24) and its robust options, against exact truth.

A static plant q = r + w(t) (w unknown) with position-only gains K_on = [kp, 0],
K_off = [ko, 0] gives the exact error recursion e^{k+1} = (1 - ko)/(1 + kp) e^k, which the
plain law must reproduce to rounding.
"""
import gc
from pathlib import Path
import tracemalloc
from types import SimpleNamespace

import numpy as np
import pytest

from soft_ilc_ros.errors import ConfigError, StateError
from soft_ilc_ros.ilc.learner import feedback_rms, ILCLearner, RobustOptions, tracking_error_E
from soft_ilc_ros.ilc.trial import TrialEngine


def make_task(n=201, joints=2, kp=0.5, ko=1.9, t_f=2.0):
    t = np.linspace(0, t_f, n)
    qhat = np.stack([np.sin(t + j) * 0.3 for j in range(joints)], axis=1)
    qhat_d = np.stack([np.cos(t + j) * 0.3 for j in range(joints)], axis=1)
    ref = SimpleNamespace(t=t, q=qhat, qd=qhat_d, qdd=-qhat)
    gains = [SimpleNamespace(t=t, r0=qhat[:, j].copy(), K_on=np.c_[np.full(n, kp), np.zeros(n)],
                             K_off=np.c_[np.full(n, ko), np.zeros(n)], delta=0.1 * (j + 1),
                             R=1.0, Q=np.diag([1.0, 0.01]), epsilon=0.9) for j in range(joints)]
    models = [SimpleNamespace(inertia=0.005, damping=0.02, load_torque=0.0, spring=None)] * joints
    d = np.zeros((n, joints))
    return [f'j{j}' for j in range(joints)], models, ref, d, gains


def static_trial(learner, w):
    """Solve q = r + w with r = r_ff + kp (qhat - q) exactly (velocity gains are zero)."""
    kp = learner.K_on[:, :, 0]
    q = (learner.feedforward() + kp * learner.qhat + w) / (1 + kp)
    r = q - w
    # the on-line law reproduces the same r sample by sample
    for idx in (0, len(q) // 2, len(q) - 1):
        r_idx, r_ff, r_fb = learner.online(idx, q[idx], np.zeros(learner.n_joints))
        np.testing.assert_allclose(r_idx, r[idx])
        # the control step's form of (24): the same r and K_on e
        r_cmd, fb_cmd = learner.online_command(idx, q[idx], np.zeros(learner.n_joints))
        np.testing.assert_allclose(r_cmd, r_idx, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(fb_cmd, r_fb, rtol=1e-14, atol=1e-15)
    return learner.finish_trial(q, np.zeros_like(q), r)


def test_metrics_match_definitions():
    t = np.linspace(0, 2, 5)
    qhat = np.zeros((5, 2))
    q = np.c_[np.full(5, 0.1), np.full(5, -0.3)]
    assert tracking_error_E(t, qhat, q) == pytest.approx((0.1 * 2 + 0.3 * 2) / (2 * 2))   # (26)
    assert feedback_rms(np.array([3.0, -4.0])) == pytest.approx(np.sqrt(12.5))


def test_plain_law_reproduces_exact_contraction():
    joints, models, ref, d, gains = make_task(kp=0.5, ko=1.9)
    L = ILCLearner(joints, models, ref, d, gains,
                   options=RobustOptions.plain(offline_velocity='online'))
    w = 0.05 + 0.1 * np.sin(3 * ref.t)[:, None] * np.ones((1, 2))
    Es = []
    for _ in range(6):
        res = static_trial(L, w)
        Es.append(res.E)
        L.update()
    ratios = np.array(Es[1:]) / np.array(Es[:-1])
    np.testing.assert_allclose(ratios, abs(1 - 1.9) / 1.5, rtol=1e-9)
    assert L.iteration == 7 and len(L.history) == 6


def test_update_equals_alpha_r_plus_Koff_e():
    joints, models, ref, d, gains = make_task()
    L = ILCLearner(joints, models, ref, d, gains, alpha=0.9,
                   options=RobustOptions.plain(offline_velocity='online'))
    rng = np.random.default_rng(0)
    q = ref.q + 0.01 * rng.standard_normal(ref.q.shape)
    qd = ref.qd + 0.1 * rng.standard_normal(ref.q.shape)
    r = L.feedforward() + 0.02
    L.finish_trial(q, qd, r)
    L.update()
    e = np.stack([ref.q - q, ref.qd - qd], -1)
    expected = 0.9 * r + np.einsum('njc,njc->nj', L.K_off, e)          # Algorithm 1, line 14
    np.testing.assert_allclose(L.feedforward(), expected, atol=1e-12)


def test_joints_never_mix():
    joints, models, ref, d, gains = make_task(joints=2)
    a = ILCLearner(joints, models, ref, d, gains, options=RobustOptions(keep_best=False))
    b = ILCLearner(joints, models, ref, d, gains, options=RobustOptions(keep_best=False))
    q = ref.q.copy() + 0.01
    qb = q.copy()
    qb[:, 1] += 0.2 * np.sin(7 * ref.t)                 # only joint 1 differs
    for L, qq in ((a, q), (b, qb)):
        L.finish_trial(qq, np.zeros_like(qq), L.feedforward())
        L.update()
    np.testing.assert_array_equal(a.feedforward()[:, 0], b.feedforward()[:, 0])
    assert not np.allclose(a.feedforward()[:, 1], b.feedforward()[:, 1])
    ra = a.online(10, q[10], np.zeros(2))[0]
    rb = b.online(10, qb[10], np.zeros(2))[0]
    assert ra[0] == rb[0]


def test_single_joint_subset_learner_matches_the_column_of_a_full_one():
    joints, models, ref, d, gains = make_task(joints=2)
    full = ILCLearner(joints, models, ref, d, gains)
    sub_ref = SimpleNamespace(t=ref.t, q=ref.q[:, 1:], qd=ref.qd[:, 1:])
    sub = ILCLearner(joints[1:], models[1:], sub_ref, d[:, 1:], gains[1:])
    q = ref.q + 0.02 * np.cos(2 * ref.t)[:, None]
    full.finish_trial(q, np.zeros_like(q), full.feedforward())
    sub.finish_trial(q[:, 1:], np.zeros((len(q), 1)), sub.feedforward())
    full.update(), sub.update()
    np.testing.assert_allclose(full.feedforward()[:, 1], sub.feedforward()[:, 0], atol=1e-12)


def test_q_filter_keeps_measurement_noise_out_of_the_feedforward():
    joints, models, ref, d, gains = make_task(n=401)
    rng = np.random.default_rng(1)
    noise = 0.01 * rng.standard_normal(ref.q.shape)
    out = {}
    for name, opt in (('plain', RobustOptions.plain(offline_velocity='online')),
                      ('q', RobustOptions(q_filter_cutoff_hz=2.0, keep_best=False,
                                          offline_velocity='online'))):
        L = ILCLearner(joints, models, ref, d, gains, options=opt)
        L.finish_trial(ref.q + noise, ref.qd, L.feedforward())
        L.update()
        out[name] = np.std(np.diff(L.feedforward() - L.r0, axis=0))
    assert out['q'] < 0.05 * out['plain']


def test_roll_back_restores_best_and_shrinks_gain():
    joints, models, ref, d, gains = make_task()
    opt = RobustOptions(q_filter_cutoff_hz=None, keep_best=True, rollback_tolerance=1.05,
                        gain_shrink=0.5, offline_velocity='online')
    L = ILCLearner(joints, models, ref, d, gains, options=opt)
    good = ref.q - 0.01
    L.finish_trial(good, ref.qd, L.feedforward())
    L.update()
    ff_after_good = L.feedforward()
    bad = ref.q - 0.05                                   # E five times the best -> roll back
    L.finish_trial(bad, ref.qd, L.feedforward())
    info = L.update()
    assert info['rolled_back'] and info['best_k'] == 1 and L.gain_scale == 0.5
    # r_ff^3 = r_ff^1 + 0.5 (r_fb^1 + K_off e^1): re-learned from the best trial at half gain
    incr = ff_after_good - L.r0
    np.testing.assert_allclose(L.feedforward(), L.r0 + 0.5 * incr, atol=1e-12)
    # a trial within tolerance of the best is learned from normally
    L.finish_trial(ref.q - 0.0101, ref.qd, L.feedforward())
    assert not L.update()['rolled_back']


def test_dead_zone_and_leak():
    joints, models, ref, d, gains = make_task()
    L = ILCLearner(joints, models, ref, d, gains, options=RobustOptions(
        q_filter_cutoff_hz=None, keep_best=False, dead_zone=0.02, offline_velocity='online'))
    L.finish_trial(ref.q - 0.01, ref.qd, L.feedforward())      # inside the dead zone
    L.update()
    np.testing.assert_array_equal(L.feedforward(), L.r0)
    L2 = ILCLearner(joints, models, ref, d, gains, options=RobustOptions(
        q_filter_cutoff_hz=None, keep_best=False, leak=0.5, offline_velocity='online'))
    L2._r_ff = L2.r0 + 0.1
    L2.finish_trial(ref.q, ref.qd, L2.feedforward())            # zero error
    L2.update()
    np.testing.assert_allclose(L2.feedforward(), L2.r0 + 0.05)


class StampClock:
    """The ideal loop's clock: commands are published at the stamp of their state."""

    stamp = 0.0

    def __call__(self):
        return self.stamp


def ideal_engine(L, **kw):
    clock = StampClock()
    return TrialEngine(L, clock, min_lead=0, **kw), clock


def test_trial_loop_on_a_static_plant():
    joints, models, ref, d, gains = make_task(n=101, joints=1)
    L = ILCLearner(joints, models, ref, d, gains, options=RobustOptions.plain())
    eng, clock = ideal_engine(L)
    eng.begin()
    w = 0.03
    q = ref.q[0].copy()
    for idx in range(L.n_samples):
        clock.stamp = idx * L.dt
        cmd = eng.step(clock.stamp, q)
        assert cmd.d.shape == (1,) and cmd.lead == 0
        q = cmd.r + w                                  # plant responds for the next sample
    out = eng.finish()
    res = out.result
    assert res.k == 1 and res.E > 0 and not res.aborted and res.delta == [0.1]
    np.testing.assert_allclose(out.r - eng.r_ff, eng.feedback)
    L.update()
    assert L.iteration == 2


def test_abort_is_reported_and_not_learned_from():
    joints, models, ref, d, gains = make_task(n=51, joints=1)
    L = ILCLearner(joints, models, ref, d, gains)
    eng, clock = ideal_engine(L, abort_error=0.1)
    eng.begin()
    for idx in range(L.n_samples):
        clock.stamp = idx * L.dt
        eng.step(clock.stamp, ref.q[idx] + (0.5 if idx > 20 else 0.0))
    res = eng.finish().result
    assert res.aborted and 'abort_error' in res.reason
    with pytest.raises(StateError, match='no finished trial'):
        L.update()


def test_missing_samples_are_interpolated():
    joints, models, ref, d, gains = make_task(n=11, joints=1)
    L = ILCLearner(joints, models, ref, d, gains)
    eng, clock = ideal_engine(L)
    eng.begin()
    for idx in (0, 1, 2, 5, 10):
        clock.stamp = idx * L.dt
        eng.step(clock.stamp, ref.q[idx])
    out = eng.finish()
    assert not out.aborted and np.all(np.isfinite(out.q)) and np.all(np.isfinite(out.qd))
    np.testing.assert_allclose(out.q[3], ref.q[2] + (ref.q[5] - ref.q[2]) / 3)


def test_bad_inputs_are_rejected_with_names():
    joints, models, ref, d, gains = make_task()
    with pytest.raises(ConfigError, match='alpha'):
        ILCLearner(joints, models, ref, d, gains, alpha=1.5)
    with pytest.raises(ConfigError, match='robust.rollback_tolerance'):
        RobustOptions(rollback_tolerance=0.9)
    with pytest.raises(ConfigError, match='robust.gain'):
        RobustOptions(gain=2.0)
    with pytest.raises(ConfigError, match='robust: unknown'):
        RobustOptions.from_dict({'bogus': 1})
    L = ILCLearner(joints, models, ref, d, gains)
    with pytest.raises(ConfigError, match=r'q: expected shape \(201, 2\)'):
        L.finish_trial(np.zeros((3, 2)), np.zeros((3, 2)), np.zeros((3, 2)))
    bad = ref.q.copy()
    bad[7, 1] = np.nan
    with pytest.raises(ConfigError, match='sample 7, joint 1'):
        L.finish_trial(bad, ref.qd, ref.q)
    with pytest.raises(StateError):
        L.update()
    gains[0].K_on = np.zeros((5, 2))
    with pytest.raises(ConfigError, match=r'gains\[0\].K_on'):
        ILCLearner(joints, models, ref, d, gains)


def _memory_growth(tmp_path) -> int:
    """Bytes traced over 20 iterations after 3 warm-up ones (run in a fresh interpreter)."""
    from soft_ilc_ros.ilc.store import LearnerStore
    joints, models, ref, d, gains = make_task(n=4001, joints=3)
    L = ILCLearner(joints, models, ref, d, gains, store=LearnerStore(tmp_path))
    q = ref.q + 0.01

    def one():
        L.finish_trial(q, ref.qd, L.feedforward())
        L.update()
    for _ in range(3):
        one()
    gc.collect()
    tracemalloc.start()
    base, _ = tracemalloc.get_traced_memory()
    for _ in range(20):
        one()
    gc.collect()
    now, _ = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return now - base


def test_memory_does_not_grow_with_iterations(tmp_path):
    # In a fresh interpreter: inside the one-process suite run (after the e2e and rclpy tiers)
    # 3.9 MB more were traced over the same 20 iterations in two CI runs, which neither this
    # test alone nor the rclpy tier + this test reproduce; the learner's own memory is what is
    # asked here.
    import subprocess
    import sys
    code = ('import sys; sys.path.insert(0, sys.argv[1]); import test_learner as t; '
            'from pathlib import Path; print(t._memory_growth(Path(sys.argv[2])))')
    out = subprocess.run([sys.executable, '-c', code, str(Path(__file__).parent), str(tmp_path)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    grown = int(out.stdout.split()[-1])
    # 20 iterations of 4001 x 3 samples would hold > 20 * 4001 * 3 * 8 * 5 bytes = 9.6 MB
    assert grown < 200_000, grown


def test_trial_result_metrics_match_the_definitions():
    joints, models, ref, d, gains = make_task(joints=2)
    L = ILCLearner(joints, models, ref, d, gains)
    q = ref.q + np.c_[0.01 * np.sin(ref.t), -0.03 * np.ones_like(ref.t)]
    r = L.feedforward() + np.c_[np.full_like(ref.t, 0.002), np.zeros_like(ref.t)]
    res = L.finish_trial(q, ref.qd, r)
    assert res.E == pytest.approx(tracking_error_E(ref.t, ref.q, q))                  # (26)
    assert res.per_joint['E'][1] == pytest.approx(0.03)
    assert res.feedback_rms == pytest.approx(feedback_rms(r - L.feedforward()))
    assert res.per_joint['feedback_rms'] == pytest.approx([0.002, 0.0])
    assert res.max_abs_e == pytest.approx(0.03) and res.delta == [0.1, 0.2]


@pytest.mark.parametrize('filtered', [True, False])
def test_perfect_tracking_gives_zero_feedback_only_with_filtered_reference_velocity(filtered):
    joints, models, ref, d, gains = make_task(n=201, joints=1)
    for g in gains:                                    # a velocity gain, so e_v matters
        g.K_on = np.c_[np.full(201, 0.4), np.full(201, 0.1)]
    L = ILCLearner(joints, models, ref, d, gains,
                   options=RobustOptions(filtered_reference_velocity=filtered),
                   velocity_cutoff_hz=15.0)
    eng, clock = ideal_engine(L)
    eng.begin()
    for idx in range(L.n_samples):
        clock.stamp = idx * L.dt
        eng.step(clock.stamp, ref.q[idx])              # the robot is exactly on qhat
    peak = np.max(np.abs(eng.feedback))
    if filtered:
        assert peak < 1e-12                           # e_v = H (qhat - q) = 0
    else:
        assert peak > 1e-4                            # the filter lag shows up as a fake error


# ------------------------------------------------------------------------------ robust.mode
def test_paper_mode_is_the_plain_law_and_refuses_robust_options():
    paper = RobustOptions.for_mode('paper')
    assert paper.mode == 'paper' and paper == RobustOptions.plain()
    assert (paper.q_filter_cutoff_hz, paper.keep_best, paper.gain, paper.dead_zone,
            paper.leak) == (None, False, 1.0, 0.0, 0.0)
    assert paper.to_dict()['mode'] == 'paper'
    robust = RobustOptions(q_filter_cutoff_hz=3.0)
    assert RobustOptions.for_mode('robust', robust) is robust and robust.mode == 'robust'
    # plain() with an option of the robust law is no longer the paper's law
    assert RobustOptions.plain(q_filter_cutoff_hz=2.0).mode == 'robust'
    assert RobustOptions.plain(offline_velocity='online').mode == 'paper'
    with pytest.raises(ConfigError, match=r"robust\.mode 'paper' is the paper's plain law, which "
                                          r'has keep_best = False; got True'):
        RobustOptions(mode='paper', q_filter_cutoff_hz=None, keep_best=True)
    with pytest.raises(ConfigError, match=r"robust\.mode: must be one of \['robust', 'paper'\]"):
        RobustOptions.for_mode('plain')
    with pytest.raises(ConfigError, match=r'robust\.mode: must be one of'):
        RobustOptions(mode='fast')


def test_online_command_is_the_online_law_with_velocity_gains():
    """online_command (the control step's form of (24)) equals online, both error components."""
    joints, models, ref, d, gains = make_task(joints=3)
    rng = np.random.default_rng(7)
    for g in gains:
        g.K_on = np.c_[rng.uniform(0.1, 2.0, len(ref.t)), rng.uniform(0.0, 0.2, len(ref.t))]
    L = ILCLearner(joints, models, ref, d, gains)
    for idx in (0, 57, len(ref.t) - 1):
        q, qd = rng.normal(0.0, 0.3, 3), rng.normal(0.0, 1.0, 3)
        r, _, r_fb = L.online(idx, q, qd)
        r_cmd, fb_cmd = L.online_command(idx, q, qd)
        np.testing.assert_allclose(r_cmd, r, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(fb_cmd, r_fb, rtol=1e-14, atol=1e-15)
        assert np.all(np.abs(fb_cmd) > 0)
