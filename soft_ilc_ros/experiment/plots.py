"""PNG plots of an offline learning experiment (matplotlib, Agg backend, no display needed).

Every figure is written atomically (rendered to a temporary file in the target folder, fsync'ed,
then moved into place), so a folder never holds half-written images.

Figures (file names):

* ``error.png`` -- E(k) (26) over the iterations (cf. Fig. 3/7/9 of the paper);
* ``feedback_rms.png`` -- RMS of the feedback action r_fb over the iterations (cf. Fig. 4/8);
* ``tracking.png`` -- qhat and q at the first and last iteration, with the error, per joint;
* ``commands.png`` -- feedforward r_ff and feedback r_fb at the first and last iteration;
* ``contact_force.png`` -- contact force over time, ILC vs the PII baseline (28) (cf. Fig. 5),
  only when a contact force was recorded.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np

import matplotlib

matplotlib.use('Agg', force=True)
import matplotlib.pyplot as plt  # noqa: E402  (backend must be chosen first)

from soft_ilc_ros.atomic import atomic_writer  # noqa: E402

__all__ = ['plot_error', 'plot_feedback_rms', 'plot_tracking', 'plot_commands', 'plot_contact_force', 'plot_experiment',
           'save_figure', 'PLOT_FILES']

#: Every file name :func:`plot_experiment` may write.
PLOT_FILES = ('error.png', 'feedback_rms.png', 'tracking.png', 'commands.png', 'contact_force.png')
_DPI = 110
_C_FIRST, _C_LAST, _C_REF, _C_BASE = '#d62728', '#1f77b4', 'black', '#ff7f0e'


def save_figure(fig, path: str | os.PathLike) -> Path:
    """Save ``fig`` as PNG to ``path`` atomically (tmp + fsync + os.replace) and close it."""
    path = Path(path)
    try:
        with atomic_writer(path, 'wb') as f:
            fig.savefig(f, format='png', dpi=_DPI)
    finally:
        plt.close(fig)
    return path


def _ks(iterations) -> np.ndarray:
    return np.array([int(it.k) for it in iterations])


def plot_error(iterations, path, baseline_E: float | None = None, title: str = '') -> Path:
    """E(k) (26) over the iterations; optional horizontal line of the PII baseline."""
    k = _ks(iterations)
    E = np.array([float(it.E) for it in iterations])
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.plot(k, E, 'o-', color=_C_LAST, ms=4, lw=1.5, label='ILC, E(k)')
    if baseline_E is not None and np.isfinite(baseline_E):
        ax.axhline(baseline_E, color=_C_BASE, lw=1.5, ls='--', label=f'PII feedback (28): {baseline_E:.4f} rad')
    if len(E) > 1 and E[0] > 0:
        red = 100.0 * (E[0] - E[-1]) / E[0]
        ax.annotate(f'E({k[-1]}) = {E[-1]:.3g} rad\n{red:.0f} % below E({k[0]})', xy=(k[-1], E[-1]),
                    xytext=(-10, 45), textcoords='offset points', ha='right', fontsize=9,
                    arrowprops=dict(arrowstyle='->', color='gray'))
    ax.set_xlabel('iteration k')
    ax.set_ylabel('E(k)  [rad]')
    ax.set_title(_title('Tracking error over iterations, E(k) of (26)', title))
    ax.set_ylim(bottom=0.0)
    ax.set_xlim(k[0] - 0.5 if len(k) else 0, k[-1] + 0.5 if len(k) else 1)
    ax.grid(True, alpha=0.3)
    ax.legend(loc='upper right')
    fig.tight_layout()
    return save_figure(fig, path)


def plot_feedback_rms(iterations, path, baseline_rms: float | None = None, title: str = '') -> Path:
    """RMS of the feedback action over the iterations (cf. Fig. 4)."""
    k = _ks(iterations)
    rms = np.array([float(it.feedback_rms) for it in iterations])
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.plot(k, rms, 's-', color='#2ca02c', ms=4, lw=1.5, label='ILC feedback  K_on e')
    if baseline_rms is not None and np.isfinite(baseline_rms):
        ax.axhline(baseline_rms, color=_C_BASE, lw=1.5, ls='--', label=f'PII feedback (28): {baseline_rms:.4f} rad')
    ax.set_xlabel('iteration k')
    ax.set_ylabel('RMS of feedback action r_fb  [rad]')
    ax.set_title(_title('Feedback action over iterations (RMS of K_on e)', title))
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    ax.legend(loc='upper right')
    fig.tight_layout()
    return save_figure(fig, path)


def _cols(x) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    return x[:, None] if x.ndim == 1 else x


def plot_tracking(t, qhat, q_first, q_last, path, joints: Sequence[str] | None = None,
                  k_first: int = 1, k_last: int | None = None, title: str = '') -> Path:
    """Desired qhat and measured q at the first and last iteration (left) and the error (right)."""
    t = np.asarray(t, dtype=float)
    qhat, q_first, q_last = _cols(qhat), _cols(q_first), _cols(q_last)
    J = qhat.shape[1]
    joints = list(joints) if joints is not None else [f'joint {i + 1}' for i in range(J)]
    kl = f'k = {k_last}' if k_last is not None else 'last'
    fig, axes = plt.subplots(J, 2, figsize=(11, 2.9 * J + 0.6), squeeze=False, sharex=True)
    for j in range(J):
        ax = axes[j, 0]
        ax.plot(t, qhat[:, j], color=_C_REF, lw=2.0, ls='--', label='desired  q̂')
        ax.plot(t, q_first[:, j], color=_C_FIRST, lw=1.3, label=f'q, k = {k_first}')
        ax.plot(t, q_last[:, j], color=_C_LAST, lw=1.3, label=f'q, {kl}')
        ax.set_ylabel(f'{joints[j]}\nposition  [rad]')
        ax.grid(True, alpha=0.3)
        ax.legend(loc='best', fontsize=8)
        ax = axes[j, 1]
        ax.plot(t, qhat[:, j] - q_first[:, j], color=_C_FIRST, lw=1.3, label=f'k = {k_first}')
        ax.plot(t, qhat[:, j] - q_last[:, j], color=_C_LAST, lw=1.3, label=kl)
        ax.axhline(0.0, color='gray', lw=0.8)
        ax.set_ylabel('error  q̂ - q  [rad]')
        ax.grid(True, alpha=0.3)
        ax.legend(loc='best', fontsize=8)
    axes[0, 0].set_title('Position')
    axes[0, 1].set_title('Tracking error')
    for ax in axes[-1]:
        ax.set_xlabel('time  t  [s]')
    fig.suptitle(_title(f'Tracking at the first and last iteration (k = {k_first} vs {kl})', title))
    fig.tight_layout()
    return save_figure(fig, path)


def plot_commands(first, last, path, joints: Sequence[str] | None = None, title: str = '') -> Path:
    """Feedforward r_ff and feedback r_fb of the motor reference at the first and last iteration."""
    t = np.asarray(first.t, dtype=float)
    J = _cols(first.r_ff).shape[1]
    joints = list(joints) if joints is not None else [f'joint {i + 1}' for i in range(J)]
    fig, axes = plt.subplots(J, 2, figsize=(11, 2.9 * J + 0.6), squeeze=False, sharex=True)
    for j in range(J):
        ax = axes[j, 0]
        ax.plot(t, _cols(first.r_ff)[:, j], color=_C_FIRST, lw=1.3, label=f'r_ff, k = {first.k} (r0 of (11))')
        ax.plot(t, _cols(last.r_ff)[:, j], color=_C_LAST, lw=1.3, label=f'r_ff, k = {last.k}')
        ax.plot(t, _cols(first.qhat)[:, j], color=_C_REF, lw=1.0, ls=':', label='desired  q̂')
        ax.set_ylabel(f'{joints[j]}\nfeedforward  [rad]')
        ax.grid(True, alpha=0.3)
        ax.legend(loc='best', fontsize=8)
        ax = axes[j, 1]
        ax.plot(t, _cols(first.r_fb)[:, j], color=_C_FIRST, lw=1.3, label=f'k = {first.k}')
        ax.plot(t, _cols(last.r_fb)[:, j], color=_C_LAST, lw=1.3, label=f'k = {last.k}')
        ax.axhline(0.0, color='gray', lw=0.8)
        ax.set_ylabel('feedback  K_on e  [rad]')
        ax.grid(True, alpha=0.3)
        ax.legend(loc='best', fontsize=8)
    axes[0, 0].set_title('Feedforward r_ff (motor reference)')
    axes[0, 1].set_title('Feedback r_fb = K_on e (24)')
    for ax in axes[-1]:
        ax.set_xlabel('time  t  [s]')
    fig.suptitle(_title('Control action: learned feedforward takes over from feedback', title))
    fig.tight_layout()
    return save_figure(fig, path)


def plot_contact_force(series: dict, path, title: str = '') -> Path:
    """Contact force magnitude over time for several controllers: ``{label: (t, force)}``."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    colors = [_C_LAST, _C_BASE, _C_FIRST, '#9467bd', '#8c564b']
    for (label, (t, f)), c in zip(series.items(), colors):
        f = np.asarray(f, dtype=float)
        ax.plot(np.asarray(t, dtype=float), f, color=c, lw=1.5,
                label=f'{label} (peak {np.nanmax(f):.2f} N)' if f.size else label)
    ax.set_xlabel('time  t  [s]')
    ax.set_ylabel('contact force  |F|  [N]')
    ax.set_title(_title('Force on the obstacle during the impact', title))
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    ax.legend(loc='upper left')
    fig.tight_layout()
    return save_figure(fig, path)


def _title(main: str, extra: str) -> str:
    return f'{main}\n{extra}' if extra else main


def plot_experiment(result, out_dir, joints: Sequence[str] | None = None, comparison: dict | None = None,
                    title: str = '') -> list[Path]:
    """All figures of an :class:`~soft_ilc_ros.experiment.runner.ExperimentResult` into ``out_dir``.

    Parameters
    ----------
    result : ExperimentResult
        ``.iterations`` (TrialResult list) and ``.first`` / ``.last`` TrialSeries.
    out_dir : path
        Existing folder.
    joints : sequence of str, optional
        Joint names for the axis labels.
    comparison : dict, optional
        ``pii_free``: BaselineResult of the PII law (28) (reference lines in the E(k) and RMS
        plots); ``pii_impact`` (BaselineResult) and ``ilc_impact`` ((TrialResult, TrialSeries))
        with the obstacle: the contact-force plot.
    title : str
        Second title line (e.g. the config name).

    Returns
    -------
    list of Path
        The files written.
    """
    out_dir = Path(out_dir)
    its = list(result.iterations)
    comparison = comparison or {}
    free = comparison.get('pii_free')
    out = []
    if its:
        out.append(plot_error(its, out_dir / 'error.png',
                              baseline_E=float(free.result.E) if free else None, title=title))
        out.append(plot_feedback_rms(its, out_dir / 'feedback_rms.png',
                                     baseline_rms=float(free.result.feedback_rms) if free else None, title=title))
    first, last = result.first, result.last
    if first is not None and last is not None:
        out.append(plot_tracking(first.t, first.qhat, first.q, last.q, out_dir / 'tracking.png', joints=joints,
                                 k_first=int(first.k), k_last=int(last.k), title=title))
        out.append(plot_commands(first, last, out_dir / 'commands.png', joints=joints, title=title))
    if 'ilc_impact' in comparison and 'pii_impact' in comparison:
        _, ilc = comparison['ilc_impact']
        pii = comparison['pii_impact'].series
        series = {f'ILC, inputs learned in {int(ilc.k) - 1} trials': (ilc.t, ilc.contact_force),
                  'PII feedback (28)': (pii.t, pii.contact_force)}
        out.append(plot_contact_force(series, out_dir / 'contact_force.png', title=title))
    return out
