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
The paper's figures of Experiments 1-3 (and 4 when its config exists), regenerated in simulation.

``soft-ilc paper-figures OUTDIR`` runs :func:`make_paper_figures`: every experiment offline on the
simulated robot of its config (:mod:`soft_ilc_ros.experiment.runner`), every figure drawn by
:mod:`soft_ilc_ros.experiment.plots` (atomic writes), then ``summary.md``: one row per reported
number of the paper next to the value measured here.

========  ============================================================  ==========================
figure    content                                                       config
========  ============================================================  ==========================
Fig. 3    E(k) (26) for R = 1, 3, 5 and the PII feedback (28)           paper_exp1_impact.yaml
Fig. 4    RMS of the feedback action for R = 1, 3, 5 and the PII        (learned without the bar)
Fig. 5    contact force during and after the impact, learned ILC       paper_exp1_impact.yaml
          inputs (R = 1, 3, 5) replayed with the bar vs the PII         (with the bar)
Fig. 6    stiffness inputs d_i(t) of the three Exp. 2 setups            paper_exp2_{1,2,3}dof.yaml
Fig. 7/8  E(k) / feedback RMS of the 1-, 2-, 3-dof setups               paper_exp2_{1,2,3}dof.yaml
Fig. 9    E(k) for d = 0, 0.17, 0.44 rad                                paper_exp3.yaml
Fig. 10   q(t) at four iterations, d = 0                                paper_exp3.yaml
Fig. 12   E(k) per joint of the qbdelta (only with the config)          paper_exp4_delta.yaml
========  ============================================================  ==========================

The iteration counts default to the paper's (Exp. 1: 100, Fig. 3 reports iteration 100; Exp. 3:
150; Exp. 2: 150, our estimate of "about 1 h per setup" at t_a + t_f ~ 22 s per trial; Exp. 4:
150).  ``quick`` runs 3 iterations everywhere and shortens the Exp. 2 / 3 trials to one period
of (29) (pi s) and half of (30) (7.5 s): the figures are all drawn, the numbers mean little.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path
import time
from typing import Callable

import numpy as np

from soft_ilc_ros.atomic import atomic_write_text
from soft_ilc_ros.errors import ConfigError, SoftIlcError

__all__ = ['FIGURES', 'PAPER_ITERATIONS', 'EXPERIMENTS', 'FigureRun', 'make_paper_figures',
           'summary_markdown']

#: File of each figure.
FIGURES = {
    'fig3': 'fig03_exp1_error.png',
    'fig4': 'fig04_exp1_feedback_rms.png',
    'fig5': 'fig05_exp1_impact_force.png',
    'fig6': 'fig06_exp2_stiffness.png',
    'fig7': 'fig07_exp2_error.png',
    'fig8': 'fig08_exp2_feedback_rms.png',
    'fig9': 'fig09_exp3_error.png',
    'fig10': 'fig10_exp3_trajectories.png',
    'fig12': 'fig12_exp4_error_per_joint.png',
}
#: The experiments, in order.
EXPERIMENTS = ('exp1', 'exp2', 'exp3', 'exp4')
#: Iterations of each experiment by default (see the module docstring).
PAPER_ITERATIONS = {'exp1': 100, 'exp2': 150, 'exp3': 150, 'exp4': 150}
QUICK_ITERATIONS = 3
_EXP1_R = (1.0, 3.0, 5.0)
_EXP3_D = (0.0, 0.17, 0.44)
_EXP2_SETUPS = (('1-dof', 'paper_exp2_1dof.yaml'), ('2-dof', 'paper_exp2_2dof.yaml'),
                ('3-dof', 'paper_exp2_3dof.yaml'))
#: Shortened trial durations (s) of ``quick``.
_QUICK_DURATION = {'exp2': math.pi, 'exp3': 7.5}


@dataclass
class FigureRun:
    """
    What :func:`make_paper_figures` produced.

    Attributes
    ----------
    files : dict
        ``{figure key: Path}`` of every figure written.
    rows : list of tuple
        ``(figure, quantity, paper, measured)`` rows of the summary table.
    notes : list of str
        What was skipped, and why.
    settings : dict
        Iterations per experiment, quick, wall time per experiment (s).

    """

    files: dict = field(default_factory=dict)
    rows: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    settings: dict = field(default_factory=dict)


def _pct(x: float) -> str:
    return f'{100.0 * x:.0f} %'


def _reduction(E) -> float:
    """1 - E(last) / E(1)."""
    E = np.asarray(E, dtype=float)
    return float(1.0 - E[-1] / E[0]) if E.size and E[0] > 0 else float('nan')


def _load(path: Path, overrides=()):
    from soft_ilc_ros.params.configs import load_experiment
    return load_experiment(path, list(overrides))


def _r_overrides(R: float) -> list:
    return [('controller', 'R', float(R)), ('controller', 'R_joints', []),
            ('controller', 'delta', 0.0)]


def _duration(exp: str, quick: bool) -> list:
    if quick and exp in _QUICK_DURATION:
        return [('controller', 'trajectory.duration', _QUICK_DURATION[exp])]
    return []


def _first_contact(series) -> float:
    f = np.asarray(series.contact_force)
    hit = np.flatnonzero(f > 1e-3)
    return float(series.t[hit[0]]) if hit.size else float('nan')


# ------------------------------------------------------------------------------------ Exp. 1
def _exp1(run: FigureRun, config_dir: Path, out: Path, n: int, log: Callable) -> None:
    from soft_ilc_ros.experiment import plots
    from soft_ilc_ros.experiment.runner import (replay_trial, run_baseline_pii, run_experiment,
                                                without_obstacle)
    path = config_dir / 'paper_exp1_impact.yaml'
    results, impacts = {}, {}
    ctrl = sim = None
    for R in _EXP1_R:
        ctrl, sim = _load(path, _r_overrides(R))
        log(f'  Exp. 1, R = {R:g}: {n} iterations')
        res = run_experiment(ctrl, without_obstacle(sim), n)
        results[R] = res
        impacts[R] = replay_trial(res.learner, sim, settle_time=ctrl.settle_time)[1]
    pii_free = run_baseline_pii(ctrl, without_obstacle(sim))
    pii_hit = run_baseline_pii(ctrl, sim)
    label = {R: f'ILC R = {R:g}' for R in _EXP1_R}
    title = f'Exp. 1 (simulated), {n} iterations'
    run.files['fig3'] = plots.plot_error({label[R]: results[R].iterations for R in _EXP1_R},
                                         out / FIGURES['fig3'],
                                         baseline_E=float(pii_free.result.E), title=title)
    run.files['fig4'] = plots.plot_feedback_rms(
        {label[R]: results[R].iterations for R in _EXP1_R}, out / FIGURES['fig4'],
        baseline_rms=float(pii_free.result.feedback_rms), title=title)
    forces = {f'{label[R]} (learned in {n} trials)': (impacts[R].t, impacts[R].contact_force)
              for R in _EXP1_R}
    forces['PII feedback (28)'] = (pii_hit.series.t, pii_hit.series.contact_force)
    run.files['fig5'] = plots.plot_contact_force(forces, out / FIGURES['fig5'],
                                                 title='Exp. 1 (simulated): bar in place')
    paper_red = {1.0: 0.73, 3.0: 0.54, 5.0: 0.44}
    paper_delta = {1.0: 0.33, 3.0: 0.12, 5.0: 0.08}
    k_red = min(n, 100)
    for R in _EXP1_R:
        E = results[R].E
        run.rows.append(('Fig. 3', f'E reduction, iteration 1 to {k_red}, R = {R:g}',
                         _pct(paper_red[R]) + ' (1 to 100)', _pct(_reduction(E[:k_red]))))
    for R in _EXP1_R:
        run.rows.append(('Fig. 3', f'delta (9), R = {R:g}', f'{paper_delta[R]:.2f} N m/rad',
                         f'{max(results[R].delta):.2f} N m/rad'))
    E1 = [float(results[R].E[0]) for R in _EXP1_R]
    run.rows.append(('Fig. 3', 'E(1) for R = 1, 3, 5: lower R, lower E(1)',
                     'E(1) rises with R', ', '.join(f'{e:.4f}' for e in E1) + ' rad'
                     + (' (rises)' if E1[0] < E1[1] < E1[2] else ' (does not rise)')))
    run.rows.append(('Fig. 3', 'E of the PII feedback (28)', 'line near the ILC errors',
                     f'{float(pii_free.result.E):.4f} rad (ILC R = 1 at k = {n}: '
                     f'{float(results[1.0].E[-1]):.4f} rad)'))
    run.rows.append(('Fig. 4', 'RMS of the PII feedback action', '0.5372 rad',
                     f'{float(pii_free.result.feedback_rms):.4f} rad'))
    for R in _EXP1_R:
        rms = results[R].feedback_rms
        run.rows.append(('Fig. 4', f'feedback RMS, iteration 1 -> {n}, R = {R:g}', 'decreases',
                         f'{rms[0]:.4f} -> {rms[-1]:.4f} rad'))
    run.rows.append(('Fig. 5', 'delta of the PII feedback (28)', '1.61 N m/rad',
                     f'{max(pii_free.delta):.2f} N m/rad'))
    run.rows.append(('Fig. 5', 'impact time', 'about 1.4 s',
                     f'{_first_contact(pii_hit.series):.2f} s (PII), '
                     + ', '.join(f'{_first_contact(impacts[R]):.2f}' for R in _EXP1_R)
                     + ' s (ILC R = 1, 3, 5)'))
    peaks = [impacts[R].peak_contact_force for R in _EXP1_R]
    run.rows.append(('Fig. 5', 'peak contact force, ILC R = 1, 3, 5 vs PII',
                     'PII highest, the only peak; ILC: lower R, higher force',
                     ', '.join(f'{p:.2f}' for p in peaks)
                     + f' N vs {pii_hit.series.peak_contact_force:.2f} N'))


# ------------------------------------------------------------------------------------ Exp. 2
def _exp2(run: FigureRun, config_dir: Path, out: Path, n: int, quick: bool,
          log: Callable) -> None:
    from soft_ilc_ros.experiment import plots
    from soft_ilc_ros.experiment.runner import run_experiment
    results, panels = {}, {}
    for label, name in _EXP2_SETUPS:
        ctrl, sim = _load(config_dir / name, _duration('exp2', quick))
        ref = ctrl.reference()
        panels[label] = (ref.t, ctrl.stiffness_samples(ref), list(ctrl.joints))
        log(f'  Exp. 2, {label}: {n} iterations')
        results[label] = run_experiment(ctrl, sim, n)
    title = f'Exp. 2 (simulated), {n} iterations'
    run.files['fig6'] = plots.plot_stiffness_profiles(panels, out / FIGURES['fig6'],
                                                      title='Exp. 2 setups (stand-ins for Fig. 6)')
    run.files['fig7'] = plots.plot_error({k: r.iterations for k, r in results.items()},
                                         out / FIGURES['fig7'], title=title)
    run.files['fig8'] = plots.plot_feedback_rms({k: r.iterations for k, r in results.items()},
                                                out / FIGURES['fig8'], title=title)
    d_all = np.concatenate([np.ravel(p[1]) for p in panels.values()])
    run.rows.append(('Fig. 6', 'stiffness inputs d_i(t)', "curves 'a', 'b', 'c' (not given "
                     'numerically)', f'smooth stand-ins in [{d_all.min():.2f}, '
                     f'{d_all.max():.2f}] rad (ilc/trajectory.py)'))
    for label, res in results.items():
        run.rows.append(('Fig. 7', f'E reduction, iteration 1 to {n}, {label}', '> 60 %',
                         _pct(_reduction(res.E)) + f' (E {res.E[0]:.4f} -> {res.E[-1]:.4f} rad)'))
    for label, res in results.items():
        run.rows.append(('Fig. 7', f'delta (9), {label}', '0.6 N m/rad budget (R = 3)',
                         ', '.join(f'{d:.2f}' for d in res.delta) + ' N m/rad'))
    last = {k: float(r.E[-1]) for k, r in results.items()}
    best = min(last, key=last.get)
    run.rows.append(('Fig. 7', 'setup with the smallest final E', '3-dof', best))
    for label, res in results.items():
        rms = res.feedback_rms
        run.rows.append(('Fig. 8', f'feedback RMS, iteration 1 -> {n}, {label}', 'decreases',
                         f'{rms[0]:.4f} -> {rms[-1]:.4f} rad'))


# ------------------------------------------------------------------------------------ Exp. 3
def _exp3(run: FigureRun, config_dir: Path, out: Path, n: int, quick: bool,
          log: Callable) -> None:
    from soft_ilc_ros.experiment import plots
    from soft_ilc_ros.experiment.runner import run_experiment
    path = config_dir / 'paper_exp3.yaml'
    results, curves = {}, {}
    picks = sorted({int(round(x)) for x in np.linspace(1, n, 4)})
    ref = None
    for d in _EXP3_D:
        ctrl, sim = _load(path, _duration('exp3', quick)
                          + [('controller', 'stiffness.value', [float(d)])])
        log(f'  Exp. 3, d = {d:g} rad: {n} iterations')
        if d != 0.0:
            results[d] = run_experiment(ctrl, sim, n)
            continue
        # the low-stiffness case in chunks, to keep q(t) of the iterations of Fig. 10
        ref = ctrl.reference()
        res = run_experiment(ctrl, sim, 1)
        its, learner = list(res.iterations), res.learner
        curves[1] = res.first.q[:, 0]
        for k in picks[1:]:
            more = run_experiment(ctrl, sim, k - len(its), learner=learner)
            its += more.iterations
            curves[len(its)] = more.last.q[:, 0]
        res.iterations = its
        results[d] = res
    label = {0.0: 'd = 0 (low)', 0.17: 'd = 0.17 (medium)', 0.44: 'd = 0.44 (high)'}
    title = f'Exp. 3 (simulated), {n} iterations'
    run.files['fig9'] = plots.plot_error({label[d]: results[d].iterations for d in _EXP3_D},
                                         out / FIGURES['fig9'], title=title)
    run.files['fig10'] = plots.plot_iteration_trajectories(
        ref.t, ref.q[:, 0], curves, out / FIGURES['fig10'], joint='qbmove1',
        title='Exp. 3 (simulated), low stiffness d = 0')
    paper_delta = {0.0: 0.33, 0.17: 0.43, 0.44: 1.46}
    for d in _EXP3_D:
        E = np.array([float(it.E) for it in results[d].iterations])
        run.rows.append(('Fig. 9', f'E reduction, iteration 1 to {n}, {label[d]}',
                         '> 90 % (in 150 iterations)',
                         _pct(_reduction(E)) + f' (E {E[0]:.4f} -> {E[-1]:.4f} rad)'))
    for d in _EXP3_D:
        run.rows.append(('Fig. 9', f'delta (9), {label[d]}', f'{paper_delta[d]:.2f} N m/rad',
                         f'{max(results[d].delta):.2f} N m/rad'))
    e1 = {d: float(results[d].iterations[0].E) for d in _EXP3_D}
    run.rows.append(('Fig. 9', 'E(1), Exp. 3 vs Exp. 1/2', 'considerably bigger (gravity)',
                     ', '.join(f'{e1[d]:.4f}' for d in _EXP3_D) + ' rad'))
    E_low = {k: float(results[0.0].iterations[k - 1].E) for k in curves}
    run.rows.append(('Fig. 10', 'q(t) at four iterations, low stiffness', 'converges to q̂',
                     ', '.join(f'E({k}) = {e:.4f}' for k, e in E_low.items()) + ' rad'))


# ------------------------------------------------------------------------------------ Exp. 4
def _exp4(run: FigureRun, config_dir: Path, out: Path, n: int, log: Callable) -> None:
    from soft_ilc_ros.experiment import plots
    from soft_ilc_ros.experiment.runner import run_experiment
    path = config_dir / 'paper_exp4_delta.yaml'
    if not path.is_file():
        note = f'Exp. 4 skipped: {path.name} does not exist'
        run.notes.append(note)
        log('  ' + note)
        return
    try:
        ctrl, sim = _load(path)
        log(f'  Exp. 4 (qbdelta), {n} iterations')
        res = run_experiment(ctrl, sim, n)
    except (SoftIlcError, ImportError) as exc:
        note = f'Exp. 4 skipped: {path.name} did not run: {exc}'
        run.notes.append(note)
        log('  ' + note)
        return

    @dataclass
    class _Joint:
        k: int
        E: float

    per_joint = {}
    for j, name in enumerate(ctrl.joints):
        per_joint[name] = [_Joint(int(it.k), float(it.per_joint['E'][j]))
                           for it in res.iterations if it.per_joint.get('E')]
    run.files['fig12'] = plots.plot_error(per_joint, out / FIGURES['fig12'],
                                          title=f'Exp. 4 (simulated qbdelta), {n} iterations')
    for name, its in per_joint.items():
        E = [it.E for it in its]
        run.rows.append(('Fig. 12', f'E reduction per joint, iteration 1 to {n}, {name}',
                         'drops at iterations 87 and 106', _pct(_reduction(E))))
    run.rows.append(('Exp. 4', 'delta (9), R = 3', '0.55 N m/rad',
                     ', '.join(f'{d:.2f}' for d in res.delta) + ' N m/rad'))


# ------------------------------------------------------------------------------------ driver
def make_paper_figures(out_dir, config_dir=None, iterations: int | None = None,
                       quick: bool = False, only=None,
                       log: Callable[[str], None] = print) -> FigureRun:
    """
    Regenerate the paper's figures in simulation into ``out_dir``; write ``summary.md``.

    Parameters
    ----------
    out_dir : path
        Output folder (created).
    config_dir : path, optional
        Folder of the ``paper_exp*.yaml`` configs (default: the package's ``config/``).
    iterations : int, optional
        Iterations of every experiment (default :data:`PAPER_ITERATIONS`, or 4 with ``quick``).
    quick : bool
        Short settings (see the module docstring).
    only : iterable of str, optional
        Subset of :data:`EXPERIMENTS`.
    log : callable
        Progress lines.

    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f'OUTDIR: {out} exists and is not a directory')
    config_dir = Path(config_dir) if config_dir else Path(__file__).resolve().parents[2] / 'config'
    if not (config_dir / 'paper_exp1_impact.yaml').is_file():
        raise ConfigError(f'--config-dir: no paper_exp*.yaml configs in {config_dir}')
    only = list(only) if only else list(EXPERIMENTS)
    bad = [e for e in only if e not in EXPERIMENTS]
    if bad:
        raise ConfigError(f'--only: must be among {", ".join(EXPERIMENTS)}, got {bad}')
    if iterations is not None and (int(iterations) != iterations or iterations < 1):
        raise ConfigError(f'--iterations: must be an integer >= 1, got {iterations!r}')
    out.mkdir(parents=True, exist_ok=True)
    run = FigureRun()
    n_of = {e: int(iterations) if iterations else
            (QUICK_ITERATIONS if quick else PAPER_ITERATIONS[e]) for e in EXPERIMENTS}
    run.settings = {'quick': bool(quick), 'iterations': {e: n_of[e] for e in only},
                    'wall_time_s': {}}
    steps = {'exp1': lambda: _exp1(run, config_dir, out, n_of['exp1'], log),
             'exp2': lambda: _exp2(run, config_dir, out, n_of['exp2'], quick, log),
             'exp3': lambda: _exp3(run, config_dir, out, n_of['exp3'], quick, log),
             'exp4': lambda: _exp4(run, config_dir, out, n_of['exp4'], log)}
    for exp in EXPERIMENTS:
        if exp not in only:
            continue
        log(f'{exp}: {n_of[exp]} iterations')
        t0 = time.perf_counter()
        steps[exp]()
        run.settings['wall_time_s'][exp] = round(time.perf_counter() - t0, 1)
    atomic_write_text(out / 'summary.md', summary_markdown(run))
    return run


def summary_markdown(run: FigureRun) -> str:
    """Render the summary table (markdown) of a :class:`FigureRun`."""
    s = run.settings
    its = ', '.join(f'{e} {n}' for e, n in s.get('iterations', {}).items())
    wall = ', '.join(f'{e} {t:g} s' for e, t in s.get('wall_time_s', {}).items())
    lines = ["# The paper's figures, regenerated in simulation", '',
             f'Iterations: {its}' + ('; quick settings (shortened Exp. 2/3 trials)'
                                     if s.get('quick') else '') + '.', f'Wall time: {wall}.', '',
             '| figure | quantity | paper (hardware) | this run (simulation) |',
             '|---|---|---|---|']
    for fig, what, paper, ours in run.rows:
        lines.append(f'| {fig} | {what} | {paper} | {ours} |')
    if run.notes:
        lines += [''] + [f'- {n}' for n in run.notes]
    lines += ['', 'Figures: ' + ', '.join(f'`{p.name}`' for p in run.files.values()), '']
    return '\n'.join(lines)
