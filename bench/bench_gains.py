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
Benchmark of the gain synthesis (soft_ilc_ros.ilc.gains); prints figures, asserts nothing.

Run: ``.venv/bin/python bench/bench_gains.py [--repeats 7]``

Figures (median of the repeats, wall clock):
* synthesize(): r0 (11) + linearisation (15) + Riccati (19) + K_on/K_off/conditions for 3 qbmove
  joints on the paper's Exp. 2 task (29) with the Fig. 6-like stiffness profiles, 20 s at 1 kHz
  (20001 samples), R = 3;
* the same with the sampled synthesis (ZOH discretisation, discrete Riccati recursion, the
  one-sample-delay law and delta from the stationary sampled gain, ``synthesis='sampled',
  loop_delay_samples=1``), split into its stages (acceptance: <= 100 ms);
* the same with the 10 ms motor servo in the model (``servo_time_constant=0.01``, the configs'
  default: 3-state ZOH model, n-state recursion, delta from the 3-state stationary gain), by stage;
* the same with R chosen from a stiffness budget delta = 0.6 N m/rad (as in the paper's Exp. 2);
* Exp. 1 (27) at 200 Hz, one joint, for reference.
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from soft_ilc_ros.ilc.gains import JointModel, synthesize
from soft_ilc_ros.ilc.trajectory import PaperExp1Ramp, PaperExp2Cosine, PaperExp2Stiffness
from soft_ilc_ros.model.spring import QbmoveSpring


def _median_time(fn, repeats):
    """Median wall time, best wall time, median CPU time of this process, last result."""
    times, cpu, out = [], [], None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(times), min(times), statistics.median(cpu), out


def _pipeline_stages(model, ref, d, Q, repeats, T=0.0):
    """
    Return the median times (s) of the stages of the sampled synthesis (3 joints).

    The stages of ``synthesize(..., synthesis='sampled')``: r0 + linearisation, the ZOH (servo)
    model and its sampled cost evaluated in the recursion's chunk layout, the Riccati recursion
    (chunk maps, chunk ends, sweep, K), the delay law, delta from the stationary gain.
    """
    from soft_ilc_ros.ilc import gains_sampled as gs
    from soft_ilc_ros.ilc.gains import _delta_sampled, _prepare, validate_Q
    Qm = validate_Q(Q)
    prep_t, _, _, (_, lin) = _median_time(lambda: _prepare([model] * 3, ref, d, None), repeats)
    A = np.stack([x[2] for x in lin])
    B = np.stack([x[3] for x in lin])
    h = np.diff(ref.t)[None]
    Am, Bm = 0.5 * (A[:, :-1] + A[:, 1:]), 0.5 * (B[:, :-1] + B[:, 1:])
    M, n = Am.shape[:2]
    lay = gs._layout(M, n)[2]
    n_gl = 5 if T > 0.0 else len(gs._GL_X)
    zoh_t, _, _, zoh = _median_time(
        lambda: gs._discretize(Am, Bm, Qm, np.full((3, 1), 3.0), h, T, n_gl, 'bench',
                               layout=lay), repeats)
    ric_t, _, _, (Pl, Kl) = _median_time(lambda: gs._riccati_layout(*zoh[1:], n), repeats)
    P, K = gs._assemble(Pl, Kl, n, 2)
    K = gs.fold_servo(K) if T > 0.0 else K
    Ad, Bd = gs.solve_sampled(Am, Bm, Qm, np.full((3, 1), 3.0), h, T)[:2]
    law_t, _, _, _ = _median_time(lambda: [gs.delayed_law(Ad[j], Bd[j], K[j], 1)
                                           for j in range(3)], repeats)
    delta_t, _, _, _ = _median_time(lambda: _delta_sampled(ref.t, lin, Qm, 3.0, T=T), repeats)
    return prep_t, zoh_t, ric_t, law_t, delta_t


def _sampled_stages(model, ref, d, Q, repeats):
    """Print the time of each stage of the sampled synthesis (3 joints)."""
    prep_t, zoh_t, ric_t, law_t, delta_t = _pipeline_stages(model, ref, d, Q, repeats)
    print(f'  stages (median): r0 + linearisation {prep_t * 1e3:.1f} ms, ZOH + sampled cost '
          f'{zoh_t * 1e3:.1f} ms, Riccati recursion {ric_t * 1e3:.1f} ms, delay law '
          f'{law_t * 1e3:.1f} ms, delta (stationary gain, doubling) {delta_t * 1e3:.1f} ms')


def _servo_stages(model, ref, d, Q, repeats, T=0.01):
    """Print the time of each stage of the sampled synthesis with the servo lag (3 joints)."""
    prep_t, zoh_t, ric_t, law_t, delta_t = _pipeline_stages(model, ref, d, Q, repeats, T)
    print(f'  stages (median): r0 + linearisation {prep_t * 1e3:.1f} ms, servo-model ZOH + '
          f'sampled cost {zoh_t * 1e3:.1f} ms, 3-state Riccati recursion {ric_t * 1e3:.1f} ms, '
          f'delay law {law_t * 1e3:.1f} ms, delta (3-state stationary gain) '
          f'{delta_t * 1e3:.1f} ms')


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--repeats', type=int, default=7)
    args = ap.parse_args(argv)
    model = JointModel(inertia=0.005, damping=0.02, load_torque=0.0, spring=QbmoveSpring())
    Q = [1.0, 0.01]

    ref = PaperExp2Cosine(3, duration=20.0).sample(1000.0)
    d = PaperExp2Stiffness(3).evaluate(ref.t)
    med, best, cpu, gains = _median_time(lambda: synthesize([model] * 3, ref, d, Q, R=3.0),
                                         args.repeats)
    print(f'synthesize 3 joints x 20 s x 1 kHz ({ref.n_samples} samples), R = 3: '
          f'median {med * 1e3:.1f} ms wall (best {best * 1e3:.1f} ms, median CPU {cpu * 1e3:.1f} '
          'ms; goal <= 100 ms)')
    print('  delta per joint [N m/rad]:', ', '.join(f'{g.delta:.4f}' for g in gains),
          '| margins (16):', ', '.join(f'{g.margin16:.3f}' for g in gains),
          '| (21):', ', '.join(f'{g.margin21:.3f}' for g in gains))

    med, best, cpu, gains = _median_time(
        lambda: synthesize([model] * 3, ref, d, Q, R=3.0, synthesis='sampled',
                           loop_delay_samples=1), args.repeats)
    print('synthesize sampled, 1 sample of delay, 3 joints x 20 s x 1 kHz: median '
          f'{med * 1e3:.1f} ms wall (best {best * 1e3:.1f} ms, median CPU {cpu * 1e3:.1f} ms; '
          'goal <= 100 ms)')
    print('  delta per joint [N m/rad]:', ', '.join(f'{g.delta:.4f}' for g in gains),
          '| margins (16):', ', '.join(f'{g.margin16:.3f}' for g in gains),
          '| (21):', ', '.join(f'{g.margin21:.3f}' for g in gains))
    _sampled_stages(model, ref, d, Q, args.repeats)

    med, best, cpu, gains = _median_time(
        lambda: synthesize([model] * 3, ref, d, Q, R=3.0, synthesis='sampled',
                           loop_delay_samples=1, servo_time_constant=0.01), args.repeats)
    print('synthesize sampled, 1 sample of delay, 10 ms servo lag, 3 joints x 20 s x 1 kHz: '
          f'median {med * 1e3:.1f} ms wall (best {best * 1e3:.1f} ms, median CPU '
          f'{cpu * 1e3:.1f} ms; goal <= 100 ms)')
    print('  delta per joint [N m/rad]:', ', '.join(f'{g.delta:.4f}' for g in gains),
          '| margins (16):', ', '.join(f'{g.margin16:.3f}' for g in gains),
          '| (21):', ', '.join(f'{g.margin21:.3f}' for g in gains))
    _servo_stages(model, ref, d, Q, args.repeats)

    reps = max(1, args.repeats // 2)
    med, best, cpu, gains = _median_time(lambda: synthesize([model] * 3, ref, d, Q, delta=0.6),
                                         reps)
    print('synthesize with R from delta = 0.6 N m/rad (3 joints x 20 s x 1 kHz): median '
          f'{med * 1e3:.0f} ms wall (best {best * 1e3:.0f} ms, CPU {cpu * 1e3:.0f} ms) -> R = '
          f'{gains[0].R:.4f}, max delta = {max(g.delta for g in gains):.4f}')

    ref1 = PaperExp1Ramp().sample(200.0)
    med, best, cpu, gains = _median_time(lambda: synthesize([model], ref1, 0.0, Q, R=1.0),
                                         args.repeats)
    print(f'synthesize Exp 1 (1 joint, 2 s x 200 Hz), R = 1: median {med * 1e3:.1f} ms wall; '
          f'delta = {gains[0].delta:.4f}')


if __name__ == '__main__':
    main()
