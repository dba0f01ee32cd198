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
Loop-delay margin of Experiment 4 offline: the ILC on the MuJoCo qbdelta with a late command.

config/paper_exp4_delta.yaml run as ``soft-ilc simulate`` does (robot placed at qhat(0), trial
engine, ILC update), except that each command acts ``D`` control periods after the state it was
computed from, ``D = 1 + Poisson(mean - 1)`` plus, with probability 1 %, a burst of 5-19 more
periods (the delays the ROS loop reports in its ``timing`` on a loaded machine); commands
never act out of order.  For each velocity weight Q22 of ``Q = diag(1, Q22)`` (delta of (9)/(10)
depends on Q11 / R only) and each mean delay it prints E of each trial, or the abort
reason, or the MuJoCo instability that ended it.
Prints figures, asserts nothing.

Usage: .venv/bin/python bench/bench_exp4_delay_margin.py [--trials 3] [--q22 0.01 0.001]
       [--delays 1 3 4 6 8] [--seed 0]
"""
import argparse
from pathlib import Path

import numpy as np
from soft_ilc_ros.errors import SimulationError
from soft_ilc_ros.experiment.runner import make_robot, offline_engine
from soft_ilc_ros.ilc.factory import make_learner
from soft_ilc_ros.params.configs import load_experiment

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'paper_exp4_delta.yaml'


def run(q22: float, mean_delay: float, trials: int, seed: int) -> list:
    """Return E of each trial (or the abort reason, last) with the given Q22 and delay."""
    ctrl, sim = load_experiment(CONFIG, [('controller', 'Q', [1.0, q22])])
    learner = make_learner(ctrl)
    robot = make_robot(sim)
    engine = offline_engine(learner, ctrl, command_delay=1)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(trials):
        dt, N = learner.dt, learner.n_samples
        r_hold, d_hold = learner.feedforward()[0], np.array(learner.d[0], float)
        robot.reset(np.array(learner.qhat[0], float), d=d_hold)
        robot.set_command(r_hold, d_hold)
        engine.begin(r_start=r_hold, d_start=d_hold, latency=0.0, driver_period=dt)
        pending, applied = [], -1
        for m in range(engine.n_pre + N):
            if m:
                try:
                    robot.advance(dt)
                except SimulationError as exc:          # MuJoCo unstable: a result, not a crash
                    out.append(f'unstable: {exc}')
                    return out
            engine.clock.stamp = m * dt
            cmd = engine.step(engine.clock.stamp, robot.measure().q)
            if engine.reason:
                break
            if cmd is not None:
                late = 1 + rng.poisson(max(mean_delay - 1.0, 0.0))
                if rng.random() < 0.01:
                    late += int(rng.integers(5, 20))
                pending.append((m + late, m, cmd.r, cmd.d))
            due = [p for p in pending if p[0] <= m]
            if due:
                newest = max(due, key=lambda p: p[1])
                pending = [p for p in pending if p[0] > m and p[1] > newest[1]]
                if newest[1] > applied:
                    robot.set_command(np.asarray(newest[2]), np.asarray(newest[3]))
                    applied = newest[1]
        res = engine.finish().result
        if res.aborted:
            out.append(f'aborted: {res.reason}')
            break
        out.append(round(res.E, 4))
        learner.update()
    return out


def main() -> None:
    """Print E per trial for each (Q22, mean delay)."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--trials', type=int, default=3)
    ap.add_argument('--q22', type=float, nargs='+', default=[0.01, 0.001])
    ap.add_argument('--delays', type=float, nargs='+', default=[1, 3, 4, 6, 8])
    ap.add_argument('--seed', type=int, default=0)
    a = ap.parse_args()
    for q22 in a.q22:
        for mean in a.delays:
            print(f'Q22 = {q22:g}, mean delay {mean:g} periods: E =',
                  run(q22, mean, a.trials, a.seed), flush=True)


if __name__ == '__main__':
    main()
