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
PNG plots of a learning run (matplotlib, Agg backend, no display needed).

The one drawing path of the package: ``soft-ilc simulate`` (:func:`plot_experiment`, an offline
run) and the ROS report of ``soft-ilc demo`` / ``soft-ilc report``
(:func:`soft_ilc_ros.recording.report.write_report`, from the iteration bags) draw the same
figures under the same file names.

Every figure is written atomically (rendered to a temporary file in the target folder, fsync'ed,
then moved into place), so a folder never holds half-written images.

Figures (file names):

* ``error.png`` -- E(k) (26) over the iterations (cf. Fig. 3/7/9 of the paper), one line per
  controller;
* ``feedback_rms.png`` -- RMS of the feedback action r_fb over the iterations (cf. Fig. 4/8);
* ``tracking.png`` -- qhat and q at the first and last iteration, with the error, per joint;
* ``commands.png`` -- feedforward r_ff and feedback r_fb at the first and last iteration;
* ``contact_force.png`` -- contact force over time, ILC vs the PII baseline (28) (cf. Fig. 5),
  only when a contact force was recorded.
"""
from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path
from typing import Mapping, Sequence

import matplotlib
import numpy as np

from soft_ilc_ros.atomic import atomic_writer

matplotlib.use('Agg', force=True)
import matplotlib.pyplot as plt  # noqa: E402, I100  (the backend must be chosen first)

__all__ = ['plot_error', 'plot_feedback_rms', 'plot_tracking', 'plot_commands',
           'plot_contact_force', 'plot_experiment', 'save_figure', 'tracking_rows', 'TrackingRow',
           'PLOT_FILES', 'ERROR_PNG', 'FEEDBACK_PNG', 'TRACKING_PNG', 'COMMANDS_PNG',
           'CONTACT_PNG', 'plot_stiffness_profiles', 'plot_iteration_trajectories',
           'plot_error_per_joint', 'plot_end_effector_paths', 'ERROR_JOINTS_PNG', 'PATHS_PNG',
           'STIFFNESS_PNG']

ERROR_PNG = 'error.png'
FEEDBACK_PNG = 'feedback_rms.png'
TRACKING_PNG = 'tracking.png'
COMMANDS_PNG = 'commands.png'
CONTACT_PNG = 'contact_force.png'
ERROR_JOINTS_PNG = 'error_per_joint.png'
PATHS_PNG = 'end_effector_paths.png'
STIFFNESS_PNG = 'stiffness.png'
#: Every file name the figures of this module are written to.
PLOT_FILES = (ERROR_PNG, FEEDBACK_PNG, TRACKING_PNG, COMMANDS_PNG, CONTACT_PNG,
              ERROR_JOINTS_PNG, PATHS_PNG, STIFFNESS_PNG)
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


def _series(iterations) -> list:
    """``[(label or None, iterations)]``: one unlabelled series, or one per key of a mapping."""
    if isinstance(iterations, Mapping):
        return [(str(label), list(its)) for label, its in iterations.items()]
    return [(None, list(iterations))]


_SERIES_COLORS = (_C_LAST, '#2ca02c', '#9467bd', '#8c564b', '#e377c2')


def plot_error(iterations, path, baseline_E: float | None = None, title: str = '') -> Path:
    """
    E(k) (26) over the iterations; optional horizontal line of the PII baseline.

    Parameters
    ----------
    iterations : sequence or mapping
        Objects with ``k`` and ``E`` (e.g. TrialResult), or ``{label: sequence}`` for several
        controllers (one line each).
    path : path
        The PNG to write.
    baseline_E : float, optional
        E of the PII feedback (28), drawn as a dashed line.
    title : str
        Second title line.

    """
    fig, ax = _single_axes()
    series = _series(iterations)
    k_all = []
    for (label, its), color in zip(series, _SERIES_COLORS * len(series)):
        k = _ks(its)
        E = np.array([float(it.E) for it in its])
        k_all += k.tolist()
        red = 100.0 * (E[0] - E[-1]) / E[0] if len(E) > 1 and E[0] > 0 else None
        name = 'ILC, E(k)' if label is None else f'{label}, E(k)'
        if red is not None and len(series) > 1:
            # several lines end close together: their final figures go in the legend
            name += f': E({k[-1]}) = {E[-1]:.3g} rad, {red:.0f} % below E({k[0]})'
        ax.plot(k, E, 'o-', color=color, ms=4, lw=1.5, label=name)
        if red is not None and len(series) == 1:
            ax.annotate(f'E({k[-1]}) = {E[-1]:.3g} rad\n{red:.0f} % below E({k[0]})',
                        xy=(k[-1], E[-1]), xytext=(-10, 45), textcoords='offset points',
                        ha='right', fontsize=9, arrowprops={'arrowstyle': '->', 'color': 'gray'})
    _baseline(ax, baseline_E)
    ax.set_xlim(min(k_all) - 0.5 if k_all else 0, max(k_all) + 0.5 if k_all else 1)
    return _finish_axes(fig, ax, path, 'iteration k', 'E(k)  [rad]',
                        _title('Tracking error over iterations, E(k) of (26)', title))


def plot_feedback_rms(iterations, path, baseline_rms: float | None = None,
                      title: str = '') -> Path:
    """
    RMS of the feedback action over the iterations (cf. Fig. 4).

    ``iterations``: objects with ``k`` and ``feedback_rms``, or ``{label: sequence}`` (see
    :func:`plot_error`).
    """
    fig, ax = _single_axes()
    series = _series(iterations)
    colors = ('#2ca02c',) + _SERIES_COLORS if len(series) == 1 else _SERIES_COLORS * len(series)
    for (label, its), color in zip(series, colors):
        k = _ks(its)
        rms = np.array([float(it.feedback_rms) for it in its])
        ax.plot(k, rms, 's-', color=color, ms=4, lw=1.5,
                label='ILC feedback  K_on e' if label is None else f'{label}, feedback  K_on e')
    _baseline(ax, baseline_rms)
    return _finish_axes(fig, ax, path, 'iteration k', 'RMS of feedback action r_fb  [rad]',
                        _title('Feedback action over iterations (RMS of K_on e)', title))


def _cols(x) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    return x[:, None] if x.ndim == 1 else x


@dataclass(frozen=True)
class TrackingRow:
    """
    One joint of the tracking figure: qhat and q at the first and last iteration on grid ``t``.

    Attributes
    ----------
    name : str
        Row label (the joint, or ``node: joint``).
    t : numpy.ndarray
        (N,) time from the start of the trial, s.
    qhat, q_first, q_last : numpy.ndarray
        (N,) desired and measured positions (first and last iteration), rad.
    k_first, k_last : int
        Iteration numbers of the two measured curves.

    """

    name: str
    t: np.ndarray
    qhat: np.ndarray
    q_first: np.ndarray
    q_last: np.ndarray
    k_first: int
    k_last: int


def tracking_rows(t, qhat, q_first, q_last, joints: Sequence[str] | None = None, k_first: int = 1,
                  k_last: int = 1) -> list[TrackingRow]:
    """Make one :class:`TrackingRow` per column of the (N, J) ``qhat``, ``q_first``, ``q_last``."""
    t = np.asarray(t, dtype=float)
    qhat, q_first, q_last = _cols(qhat), _cols(q_first), _cols(q_last)
    J = qhat.shape[1]
    joints = list(joints) if joints is not None else [f'joint {i + 1}' for i in range(J)]
    return [TrackingRow(joints[j], t, qhat[:, j], q_first[:, j], q_last[:, j], int(k_first),
                        int(k_last))
            for j in range(J)]


def plot_tracking(rows: Sequence[TrackingRow], path, title: str = '') -> Path:
    """Desired qhat and measured q at the first and last iteration (left) and the error (right)."""
    rows = list(rows)
    n = max(len(rows), 1)
    fig, axes = _two_columns(n)
    for j, row in enumerate(rows):
        kf, kl = f'k = {row.k_first}', f'k = {row.k_last}'
        ax = axes[j, 0]
        ax.plot(row.t, row.qhat, color=_C_REF, lw=2.0, ls='--', label='desired  q̂')
        _first_last(ax, row.t, row.q_first, row.q_last, f'q, {kf}', f'q, {kl}')
        _finish_row(ax, f'{row.name}\nposition  [rad]')
        ax = axes[j, 1]
        _first_last(ax, row.t, row.qhat - row.q_first, row.qhat - row.q_last, kf, kl)
        _finish_row(ax, 'error  q̂ - q  [rad]', zero_line=True)
    ks = {(row.k_first, row.k_last) for row in rows}
    which = f' (k = {rows[0].k_first} vs k = {rows[0].k_last})' if len(ks) == 1 else ''
    return _finish_columns(fig, axes, path, 'Position', 'Tracking error',
                           _title(f'Tracking at the first and last iteration{which}', title))


def plot_commands(first, last, path, joints: Sequence[str] | None = None, title: str = '') -> Path:
    """Plot feedforward r_ff and feedback r_fb of the motor reference, first and last iteration."""
    t = np.asarray(first.t, dtype=float)
    J = _cols(first.r_ff).shape[1]
    joints = list(joints) if joints is not None else [f'joint {i + 1}' for i in range(J)]
    fig, axes = _two_columns(J)
    for j in range(J):
        ax = axes[j, 0]
        _first_last(ax, t, _cols(first.r_ff)[:, j], _cols(last.r_ff)[:, j],
                    f'r_ff, k = {first.k} (r0 of (11))', f'r_ff, k = {last.k}')
        ax.plot(t, _cols(first.qhat)[:, j], color=_C_REF, lw=1.0, ls=':', label='desired  q̂')
        _finish_row(ax, f'{joints[j]}\nfeedforward  [rad]')
        ax = axes[j, 1]
        _first_last(ax, t, _cols(first.r_fb)[:, j], _cols(last.r_fb)[:, j], f'k = {first.k}',
                    f'k = {last.k}')
        _finish_row(ax, 'feedback  K_on e  [rad]', zero_line=True)
    return _finish_columns(
        fig, axes, path, 'Feedforward r_ff (motor reference)', 'Feedback r_fb = K_on e (24)',
        _title('Control action: learned feedforward takes over from feedback', title))


def plot_contact_force(series: dict, path, title: str = '') -> Path:
    """Contact force magnitude over time for several controllers: ``{label: (t, force)}``."""
    fig, ax = _single_axes()
    colors = [_C_LAST, _C_BASE, _C_FIRST, '#9467bd', '#8c564b']
    for (label, (t, f)), c in zip(series.items(), colors):
        f = np.asarray(f, dtype=float)
        ax.plot(np.asarray(t, dtype=float), f, color=c, lw=1.5,
                label=f'{label} (peak {np.nanmax(f):.2f} N)' if f.size else label)
    return _finish_axes(fig, ax, path, 'time  t  [s]', 'contact force  |F|  [N]',
                        _title('Force on the obstacle during the impact', title),
                        legend_loc='upper left')


def _title(main: str, extra: str) -> str:
    return f'{main}\n{extra}' if extra else main


def _single_axes():
    """Return ``(fig, ax)`` of a one-axes figure (the per-iteration and contact plots)."""
    return plt.subplots(figsize=(7, 4.2))


def _baseline(ax, value: float | None) -> None:
    """Draw the PII baseline (28) ``value`` as a dashed horizontal line, if finite."""
    if value is not None and np.isfinite(value):
        ax.axhline(value, color=_C_BASE, lw=1.5, ls='--',
                   label=f'PII feedback (28): {value:.4f} rad')


def _finish_axes(fig, ax, path, xlabel: str, ylabel: str, title: str,
                 legend_loc: str = 'upper right') -> Path:
    """Label the axes of a one-axes figure (y from 0, grid, legend), then save it to ``path``."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    ax.legend(loc=legend_loc)
    fig.tight_layout()
    return save_figure(fig, path)


def _two_columns(n: int):
    """Return ``(fig, axes)``: ``n`` rows (one per joint) of two axes sharing the time axis."""
    return plt.subplots(n, 2, figsize=(11, 2.9 * n + 0.6), squeeze=False, sharex=True)


def _first_last(ax, t, first, last, label_first: str, label_last: str) -> None:
    """Plot a curve of the first and of the last iteration over ``t``."""
    ax.plot(t, first, color=_C_FIRST, lw=1.3, label=label_first)
    ax.plot(t, last, color=_C_LAST, lw=1.3, label=label_last)


def _finish_row(ax, ylabel: str, zero_line: bool = False) -> None:
    """Finish one axes of a two-column figure: optional zero line, y label, grid, legend."""
    if zero_line:
        ax.axhline(0.0, color='gray', lw=0.8)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(loc='best', fontsize=8)


def _finish_columns(fig, axes, path, left: str, right: str, title: str) -> Path:
    """Title the two columns and the figure, label the time axes, save the figure to ``path``."""
    axes[0, 0].set_title(left)
    axes[0, 1].set_title(right)
    for ax in axes[-1]:
        ax.set_xlabel('time  t  [s]')
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_stiffness_profiles(panels: Mapping, path, title: str = '') -> Path:
    """
    Plot the stiffness inputs d_i(t) per joint, one panel per setup (cf. Fig. 6).

    ``panels``: ``{setup label: (t (N,), d (N, J), joint labels)}``.
    """
    panels = dict(panels)
    n = max(len(panels), 1)
    fig, axes = plt.subplots(n, 1, figsize=(7, 2.4 * n + 0.6), squeeze=False, sharex=True)
    for ax, (label, (t, d, names)) in zip(axes[:, 0], panels.items()):
        d = _cols(d)
        for j in range(d.shape[1]):
            ax.plot(np.asarray(t, dtype=float), d[:, j], color=_SERIES_COLORS[j % 5], lw=1.5,
                    label=f'{names[j]}: d_{j + 1}(t)')
        ax.set_ylabel(f'{label}\nd  [rad]')
        ax.set_ylim(bottom=0.0)
        ax.grid(True, alpha=0.3)
        ax.legend(loc='best', fontsize=8)
    axes[-1, 0].set_xlabel('time  t  [s]')
    fig.suptitle(_title('Stiffness input d(t) per joint', title))
    fig.tight_layout()
    return save_figure(fig, path)


def plot_iteration_trajectories(t, qhat, curves: Mapping, path, joint: str = 'joint 1',
                                title: str = '') -> Path:
    """Plot qhat and the measured q at several iterations (cf. Fig. 10): ``{k: q (N,)}``."""
    fig, ax = _single_axes()
    t = np.asarray(t, dtype=float)
    ax.plot(t, np.asarray(qhat, dtype=float), color=_C_REF, lw=2.0, ls='--', label='desired  q̂')
    colors = (_C_FIRST, '#ff7f0e', '#2ca02c', _C_LAST, '#9467bd', '#8c564b')
    for (k, q), c in zip(curves.items(), colors * len(curves)):
        ax.plot(t, np.asarray(q, dtype=float), color=c, lw=1.3, label=f'q, iteration {k}')
    ax.set_xlabel('time  t  [s]')
    ax.set_ylabel(f'{joint}  position  [rad]')
    ax.set_title(_title('Trajectory over iterations', title))
    ax.grid(True, alpha=0.3)
    ax.legend(loc='best', fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_error_per_joint(iterations, path, joints: Sequence[str] | None = None,
                         title: str = '') -> Path:
    """Plot E_i(k) (26) of each joint over the iterations, not averaged (cf. Fig. 12)."""
    its = [it for it in iterations if it.per_joint.get('E')]
    fig, ax = _single_axes()
    if its:
        E = np.array([it.per_joint['E'] for it in its], dtype=float)
        ks = _ks(its)
        for j in range(E.shape[1]):
            name = joints[j] if joints is not None and j < len(joints) else f'joint {j + 1}'
            ax.plot(ks, E[:, j], color=_SERIES_COLORS[j % 5], lw=1.5, marker='.', ms=3,
                    label=f'{name}: E_{j + 1}(k)')
    return _finish_axes(fig, ax, path, 'iteration  k', 'error  E_i(k)  [rad]',
                        _title('Tracking error per joint (26)', title))


def _obstacle_patches(ax, obstacles, view: str, base_height: float) -> None:
    """Draw MuJoCo obstacle geoms (world frame) in the base frame: top (x, y) or side (y, z)."""
    from matplotlib.patches import Circle, Rectangle
    for ob in obstacles:
        x, y, z = float(ob.pos[0]), float(ob.pos[1]), float(ob.pos[2]) - base_height
        if ob.kind == 'cylinder':
            r, h = float(ob.size[0]), float(ob.size[1])
            patch = (Circle((x, y), r) if view == 'top'
                     else Rectangle((y - r, z - h), 2 * r, 2 * h))
        elif ob.kind == 'box':
            hx, hy, hz = (float(v) for v in ob.size)
            patch = (Rectangle((x - hx, y - hy), 2 * hx, 2 * hy) if view == 'top'
                     else Rectangle((y - hy, z - hz), 2 * hy, 2 * hz))
        else:
            continue
        patch.set(facecolor='0.75', edgecolor='0.3', lw=0.8)
        ax.add_patch(patch)
        label_xy = (x, y) if view == 'top' else (y, z + (h if ob.kind == 'cylinder' else hz))
        ax.annotate(ob.name, label_xy, fontsize=7, ha='center', va='bottom', color='0.25')


def plot_end_effector_paths(first, last, path, obstacles=(), base_height: float = 0.0,
                            desired=None, targets: Mapping | None = None,
                            title: str = '') -> Path:
    """
    Plot the tool-tip path of the first and last iteration over the obstacles (cf. Fig. 13).

    Top view (x, y) and side view (y, z) in the base frame of the Delta (m); ``first`` /
    ``last`` are TrialSeries with ``tip``; ``desired`` the desired tip path (N, 3);
    ``targets`` ``{name: (3,)}`` points.
    """
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    for ax, view in zip(axes, ('top', 'side')):
        _obstacle_patches(ax, obstacles, view, base_height)
        a, b = (0, 1) if view == 'top' else (1, 2)
        if desired is not None:
            d = np.asarray(desired, dtype=float)
            ax.plot(d[:, a], d[:, b], color=_C_REF, lw=1.5, ls='--', label='desired (tool tip)')
        for series, color in ((first, _C_FIRST), (last, _C_LAST)):
            if series is not None and series.tip is not None:
                ax.plot(series.tip[:, a], series.tip[:, b], color=color, lw=1.4,
                        label=f'iteration {int(series.k)}')
        for name, p in (targets or {}).items():
            ax.plot(p[a], p[b], 'o', color='red', ms=5)
            ax.annotate(name, (p[a], p[b]), fontsize=8, color='red', xytext=(3, 3),
                        textcoords='offset points')
        ax.set_xlabel('x  [m]' if view == 'top' else 'y  [m]')
        ax.set_ylabel('y  [m]' if view == 'top' else 'z  [m]')
        ax.set_title('top view' if view == 'top' else 'side view')
        curves = [np.asarray(x.tip, dtype=float) for x in (first, last)
                  if x is not None and x.tip is not None]
        if desired is not None:
            curves.append(np.asarray(desired, dtype=float))
        if curves:                              # the path, not the whole height of a column
            pts = np.concatenate(curves)
            pts = pts[np.all(np.isfinite(pts), axis=1)]
            if len(pts):
                lo, hi = pts.min(axis=0), pts.max(axis=0)
                pad = 0.25 * max(float(np.max(hi - lo)), 1e-3)
                ax.set_xlim(lo[a] - pad, hi[a] + pad)
                ax.set_ylim(lo[b] - pad, hi[b] + pad)
        ax.set_aspect('equal', adjustable='box')
        ax.grid(True, alpha=0.3)
        ax.legend(loc='best', fontsize=8)
    fig.suptitle(_title('End-effector path over the obstacles', title))
    fig.tight_layout()
    return save_figure(fig, path)


def plot_experiment(result, out_dir, joints: Sequence[str] | None = None,
                    comparison: dict | None = None, title: str = '') -> list[Path]:
    """
    All figures of an :class:`~soft_ilc_ros.experiment.runner.ExperimentResult` into ``out_dir``.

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
        out.append(plot_error(its, out_dir / ERROR_PNG,
                              baseline_E=float(free.result.E) if free else None, title=title))
        out.append(plot_feedback_rms(its, out_dir / FEEDBACK_PNG,
                                     baseline_rms=(float(free.result.feedback_rms) if free
                                                   else None),
                                     title=title))
    first, last = result.first, result.last
    if first is not None and last is not None:
        rows = tracking_rows(first.t, first.qhat, first.q, last.q, joints=joints,
                             k_first=int(first.k), k_last=int(last.k))
        out.append(plot_tracking(rows, out_dir / TRACKING_PNG, title=title))
        out.append(plot_commands(first, last, out_dir / COMMANDS_PNG, joints=joints, title=title))
    if 'ilc_impact' in comparison and 'pii_impact' in comparison:
        _, ilc = comparison['ilc_impact']
        pii = comparison['pii_impact'].series
        series = {f'ILC, inputs learned in {int(ilc.k) - 1} trials': (ilc.t, ilc.contact_force),
                  'PII feedback (28)': (pii.t, pii.contact_force)}
        out.append(plot_contact_force(series, out_dir / CONTACT_PNG, title=title))
    if its and len(its[0].per_joint.get('E') or ()) > 1:
        out.append(plot_error_per_joint(its, out_dir / ERROR_JOINTS_PNG, joints=joints,
                                        title=title))
    if first is not None and getattr(first, 'tip', None) is not None:
        scene = getattr(result, 'scene', None) or {}
        out.append(plot_end_effector_paths(first, last, out_dir / PATHS_PNG,
                                           obstacles=scene.get('obstacles', ()),
                                           base_height=scene.get('base_height', 0.0),
                                           desired=scene.get('desired_tip'),
                                           targets=scene.get('targets'), title=title))
        names = list(joints) if joints is not None else [f'joint {j + 1}' for j in
                                                         range(_cols(first.d).shape[1])]
        out.append(plot_stiffness_profiles({'d(t)': (first.t, first.d, names)},
                                           out_dir / STIFFNESS_PNG, title=title))
    return out
