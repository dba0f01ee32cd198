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
``soft-ilc``: the command-line front end.

Offline subcommands (this module, no ROS needed)::

    soft-ilc simulate CONFIG [--iterations K] [--R R] [--delta D] [--set NODE.NAME=VALUE]
                             [--out DIR]
    soft-ilc gains    CONFIG [--R R] [--delta D] [--set NODE.NAME=VALUE] [--json]
    soft-ilc teach    --out DIR [--sim CONFIG --waypoints|--cartesian ... | --from-recording CSV]
                                [--duration S] [--mode hold|follow] [fit options]
    soft-ilc paper-figures OUTDIR [--quick] [--iterations K] [--only EXP ...]
    soft-ilc identify CONFIG [--set ...] [--out DIR] [--json]   (simulated robot, offline)
    soft-ilc identify --bag BAG [--out DIR] [--json]            (refit a recording)
    soft-ilc identify --node controller [--ns NS]               (the ~/identify service, ROS)

The ROS subcommands (``demo trial learn update reset abort report``) live in
:mod:`soft_ilc_ros.cli_ros`, imported only when one of them (or the help) is asked for:
``cli_ros.register(subparsers)`` adds its parsers, each with ``set_defaults(func=handler)``
where ``handler(args) -> int``.  This module never imports rclpy.

Every error the user can cause (bad config, infeasible trajectory, unwritable output) prints
one line ``error: <message>`` on stderr and exits with status 2, without a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import math
import os
from pathlib import Path
import sys
import time

from soft_ilc_ros.atomic import atomic_write_text
from soft_ilc_ros.errors import ConfigError, SoftIlcError
from soft_ilc_ros.progress import ProgressBar

ROS_COMMANDS = ('demo', 'trial', 'learn', 'update', 'reset', 'abort', 'report')
EXIT_USAGE = 2


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------
def _overrides(args) -> list[tuple]:
    from soft_ilc_ros.params.ros_yaml import parse_override
    out = [parse_override(s) for s in (args.set or [])]
    if getattr(args, 'R', None) is not None:
        if not (args.R > 0.0 and math.isfinite(args.R)):
            raise ConfigError(f'--R: must be a finite number > 0, got {args.R!r}')
        out += [('controller', 'R', float(args.R)), ('controller', 'R_joints', []),
                ('controller', 'delta', 0.0)]
    if getattr(args, 'delta', None) is not None:
        if not (args.delta > 0.0 and math.isfinite(args.delta)):
            raise ConfigError('--delta: must be a finite stiffness budget > 0 (N m/rad), got '
                              f'{args.delta!r}')
        out.append(('controller', 'delta', float(args.delta)))
    return out


def _r_text(R) -> str:
    """``3`` or ``[3, 10, 10]`` (per-joint R_joints)."""
    if isinstance(R, (list, tuple)):
        return '[' + ', '.join(format(float(r), 'g') for r in R) + ']'
    return format(float(R), 'g')


def _int_at_least(lo: int):
    """Make an argparse type: an integer >= ``lo``."""
    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'must be an integer >= {lo}, got {text!r}') from None
        if n < lo:
            raise argparse.ArgumentTypeError(f'must be an integer >= {lo}, got {n}')
        return n
    return parse


_positive_int = _int_at_least(1)
_nonneg_int = _int_at_least(0)


def _float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'must be a number, got {text!r}') from None


def _json_default(obj):
    import numpy as np
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f'not JSON serialisable: {type(obj).__name__}')


# --------------------------------------------------------------------------------------------
# gains
# --------------------------------------------------------------------------------------------
def gains_report(exp) -> list[dict]:
    """
    Per-joint summary of the synthesised gains: R, max |K_on|, delta, conditions (16), (21).

    The worst case of (16) is taken over [0, t_f): K_on(t_f) = 0 by S(t_f) = 0 of (19), so
    (16) is marginal (= 1) at the terminal sample by construction (see ilc/gains.py).
    """
    import numpy as np

    from soft_ilc_ros.ilc.factory import make_gains
    ctrl = exp.controller
    gains = make_gains(ctrl)
    rows = []
    for name, g in zip(ctrl.joints, gains):
        K_on = np.asarray(g.K_on)
        m16, m21 = float(g.margin16), float(g.margin21)
        rows.append({
            'joint': name,
            'R': float(g.R),
            'max_abs_K_on': float(np.max(np.linalg.norm(K_on, axis=1))),
            'max_abs_K_pon': float(np.max(np.abs(K_on[:, 0]))),
            'max_abs_K_don': float(np.max(np.abs(K_on[:, 1]))),
            'delta': float(g.delta),
            'delta_budget': ctrl.delta,
            'sigma_range': [float(np.min(g.sigma)), float(np.max(g.sigma))],
            'cond16_max': 1.0 - m16, 'cond16_margin': m16, 'cond16_ok': bool(m16 > 0.0),
            'cond21_max': 1.0 - m21, 'cond21_margin': m21, 'cond21_ok': bool(m21 > 0.0),
        })
    return rows


def cmd_gains(args) -> int:
    from soft_ilc_ros.params.configs import load_experiment
    exp = load_experiment(args.config, _overrides(args))
    rows = gains_report(exp)
    if args.json:
        print(json.dumps({'config': exp.path, 'fingerprint': exp.fingerprint, 'joints': rows},
                         indent=2))
        return 0
    c = exp.controller
    mode = f'R = {_r_text(c.R)}' if c.R is not None \
        else f'delta budget = {c.delta:g} N m/rad (R chosen)'
    print(f'gains for {exp.path}: {mode}, Q = {c.Q.tolist()}, epsilon = {c.epsilon:g}')
    head = (f'{"joint":<12} {"R":>9} {"max|K_on|":>10} {"max|K_pon|":>10} {"delta":>9}   '
            f'{"(16) max":>9} {"margin":>7} {"":<8}  {"(21) max":>9} {"margin":>7} {"":<8}')
    print(head)
    print('-' * len(head))
    for r in rows:
        print(f'{r["joint"]:<12} {r["R"]:9.4g} {r["max_abs_K_on"]:10.4g} '
              f'{r["max_abs_K_pon"]:10.4g} {r["delta"]:9.4f}   {r["cond16_max"]:9.4f} '
              f'{r["cond16_margin"]:7.4f} {"OK" if r["cond16_ok"] else "VIOLATED":<8}  '
              f'{r["cond21_max"]:9.4f} {r["cond21_margin"]:7.4f} '
              f'{"OK" if r["cond21_ok"] else "VIOLATED":<8}')
    print('delta = max_t sigma(t)|K_pon(t)| in N m/rad, (9)/(10).  (16) = |1/(1 + K_on B)| over '
          '[0, t_f) and (21) = |1 - K_off B| over [0, t_f]: worst case, must be < 1.')
    return 0


# --------------------------------------------------------------------------------------------
# simulate
# --------------------------------------------------------------------------------------------
def _trial_dict(tr, metrics: dict | None = None) -> dict:
    out = {'k': int(tr.k), 'E': float(tr.E), 'feedback_rms': float(tr.feedback_rms),
           'max_abs_e': float(tr.max_abs_e)}
    if len(tr.per_joint.get('E') or ()) > 1:
        out['E_per_joint'] = [float(x) for x in tr.per_joint['E']]
    out.update(metrics or {})          # contacts and, for Exp. 4, task_success (runner)
    return out


def build_results(exp, result, iterations_requested: int, wall_time: float,
                  comparison=None) -> dict:
    """
    Build the content of ``results.json``.

    ``comparison`` (optional) holds ``pii_free`` (BaselineResult without the obstacle) and, for
    an obstacle config, ``pii_impact`` (BaselineResult) and ``ilc_impact`` ((TrialResult,
    TrialSeries) of the learned inputs replayed with the obstacle).
    """
    metrics = list(getattr(result, 'task', None) or [])
    its = [_trial_dict(tr, metrics[i] if i < len(metrics) else None)
           for i, tr in enumerate(result.iterations)]
    E = [it['E'] for it in its]
    ctrl = exp.controller
    out = {
        'config': exp.path,
        'fingerprint': exp.fingerprint,
        'joints': list(ctrl.joints),
        'R': [float(r) for r in result.R],
        'delta': [float(x) for x in result.delta],
        'delta_budget': ctrl.delta,
        'Q': ctrl.Q.tolist(),
        'epsilon': ctrl.epsilon,
        'alpha': ctrl.alpha,
        'control_rate': ctrl.control_rate,
        'iterations_requested': iterations_requested,
        'iterations': its,
        'E_first': E[0] if E else None,
        'E_last': E[-1] if E else None,
        'E_min': min(E) if E else None,
        'reduction_percent': (100.0 * (E[0] - E[-1]) / E[0]) if E and E[0] > 0 else None,
        'aborted': bool(result.iterations and getattr(result.iterations[-1], 'aborted', False)),
        'wall_time_s': round(wall_time, 3),
        # the learning law in force (robust.mode and every robust.* option) and the synthesis
        'robust': dict(getattr(result, 'robust', {}) or {}),
        'gains': [g.summary() for g in result.gains],
    }
    task = getattr(result.learner, 'task_definition', None)
    # the learning task's fingerprint, as ilc/store.py keys it
    if callable(task):
        from soft_ilc_ros.ilc.store import task_fingerprint
        out['task_fingerprint'] = task_fingerprint(task())
    if comparison:
        free = comparison['pii_free']
        out['baseline'] = {
            'controller': 'pii (28)', 'kp': ctrl.pii_kp, 'ki': ctrl.pii_ki, 'kii': ctrl.pii_kii,
            'E': float(free.result.E), 'feedback_rms': float(free.result.feedback_rms),
            'max_abs_e': float(free.result.max_abs_e), 'delta': [float(x) for x in free.delta]}
        if 'pii_impact' in comparison:
            res, series = comparison['ilc_impact']
            pii = comparison['pii_impact']
            out['impact'] = {
                'ilc_k': int(series.k), 'ilc_peak_force': float(series.peak_contact_force),
                'ilc_E': float(res.E), 'pii_peak_force': float(pii.series.peak_contact_force),
                'pii_E': float(pii.result.E)}
    return out


def cmd_simulate(args) -> int:
    from soft_ilc_ros.experiment import plots
    from soft_ilc_ros.experiment.runner import (replay_trial, run_baseline_pii, run_experiment,
                                                without_obstacle)
    from soft_ilc_ros.params.configs import load_experiment

    exp = load_experiment(args.config, _overrides(args))
    ctrl, sim = exp
    impact = _has_obstacle(sim)
    iterations = args.iterations or ctrl.max_iterations
    out_dir = Path(args.out if args.out else Path('results') / Path(args.config).stem)
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError(f'--out: {out_dir} exists and is not a directory')

    bar = ProgressBar(iterations, enabled=None if not args.no_progress else False)
    header = f'{"k":>4} {"E(k) [rad]":>12} {"RMS fb [rad]":>13} {"max|e| [rad]":>13}'
    print(f'simulate {exp.path}: {iterations} iterations, joints {", ".join(ctrl.joints)}, '
          + (f'R = {_r_text(ctrl.R)}' if ctrl.R is not None else f'delta = {ctrl.delta:g}'))
    print(header)
    print('-' * len(header))
    sys.stdout.flush()

    def progress(tr):
        bar.clear()
        flag = '  (aborted: ' + tr.reason + ')' if getattr(tr, 'aborted', False) else ''
        print(f'{tr.k:4d} {tr.E:12.5f} {tr.feedback_rms:13.5f} {tr.max_abs_e:13.5f}{flag}',
              flush=True)
        bar.update(text=f'E={tr.E:.4g}')

    t0 = time.monotonic()
    bar.show()
    try:
        learn_sim = without_obstacle(sim) if impact else sim
        result = run_experiment(ctrl, learn_sim, iterations, progress=progress,
                                command_delay=getattr(args, 'command_delay', 0))
    finally:
        bar.close()
    comparison = None
    if impact or ctrl.baseline == 'pii':
        print('baseline: the PII feedback (28) on the same robot'
              + (', and the learned ILC inputs replayed with the obstacle in place' if impact
                 else ''),
              flush=True)
        comparison = {'pii_free': run_baseline_pii(ctrl, learn_sim)}
        if impact:
            comparison['pii_impact'] = run_baseline_pii(ctrl, sim)
            res, series = replay_trial(result.learner, sim, settle_time=ctrl.settle_time)
            comparison['ilc_impact'] = (res, series)
    wall = time.monotonic() - t0
    results = build_results(exp, result, iterations, wall, comparison)
    # samples (0: the ideal loop)
    results['command_delay'] = int(getattr(args, 'command_delay', 0))

    # everything is computed: only now does the output directory get files (each atomically,
    # results.json last, so its presence means a complete run)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        pngs = [] if args.no_plots else plots.plot_experiment(result, out_dir, joints=ctrl.joints,
                                                              comparison=comparison,
                                                              title=_plot_title(args, results))
        results['plots'] = [p.name for p in pngs]
        # plots of an earlier run that this run did not make
        for name in plots.PLOT_FILES:
            if name not in results['plots'] and (out_dir / name).is_file():
                (out_dir / name).unlink()
        text = json.dumps(results, indent=2, default=_json_default, allow_nan=False) + '\n'
        atomic_write_text(out_dir / 'results.json', text)
    except OSError as exc:
        raise ConfigError(
            f'--out: cannot write results to {out_dir}: {exc.strerror or exc}') from exc

    red = results['reduction_percent']
    print(f'E(1) = {results["E_first"]:.5f} rad -> E({len(result.iterations)}) = '
          f'{results["E_last"]:.5f} rad'
          + (f'  ({red:.1f} % reduction)' if red is not None else ''))
    print('delta per joint: ' + ', '.join(f'{j} {d:.3f} N m/rad (R = {r:.4g})' for j, d, r in
                                          zip(ctrl.joints, results['delta'], results['R'])))
    if 'baseline' in results:
        b = results['baseline']
        print(f'PII feedback (28): E = {b["E"]:.5f} rad, RMS feedback = {b["feedback_rms"]:.4f} '
              f'rad, delta = {", ".join(f"{x:.2f}" for x in b["delta"])} N m/rad')
        if 'impact' in results:
            im = results['impact']
            print(f'impact with the obstacle: peak contact force {im["ilc_peak_force"]:.3f} N '
                  f'with the ILC inputs learned in {im["ilc_k"] - 1} trials vs '
                  f'{im["pii_peak_force"]:.3f} N with the PII feedback')
    print(f'wrote {out_dir / "results.json"}' + (f' and {len(pngs)} plots' if pngs else '')
          + f' in {wall:.1f} s')
    return 0


def _plot_title(args, results) -> str:
    R = ', '.join(f'{r:.3g}' for r in results['R'])
    delta = ', '.join(f'{d:.2f}' for d in results['delta'])
    return f'{Path(args.config).stem}:  R = {R},  delta = {delta} N m/rad'


def _has_obstacle(sim) -> bool:
    """Tell whether the simulated robot has an (enabled) obstacle (the impact protocol)."""
    obstacle = getattr(sim.robot, 'obstacle', None)
    return bool(obstacle is not None and getattr(obstacle, 'enabled', True))


# --------------------------------------------------------------------------------------------
# teach
# --------------------------------------------------------------------------------------------
def _points(option: str, text: str) -> list:
    """Parse ``"a,b;c,d;..."`` into a list of float lists (one per waypoint)."""
    try:
        pts = [[float(x) for x in p.split(',')] for p in text.split(';') if p.strip()]
    except ValueError:
        raise ConfigError(f'{option}: expected numbers like "0.1,0.2;0.3,0.4", got {text!r}') \
            from None
    if len(pts) < 2 or len({len(p) for p in pts}) != 1:
        raise ConfigError(f'{option}: need at least 2 waypoints of equal size, got {text!r}')
    return pts


def _scripted_hand(args, robot_cfg):
    """Build the simulated hand of ``soft-ilc teach --sim`` from --waypoints / --cartesian."""
    from soft_ilc_ros.experiment.teach import cartesian_path, planar_ik, ScriptedHand, \
        waypoint_path
    if bool(args.waypoints) == bool(args.cartesian):
        raise ConfigError("teach --sim: give the hand's path, either --waypoints (joint space, "
                          'rad) or --cartesian (end-effector, m)')
    if args.waypoints:
        path = waypoint_path(_points('--waypoints', args.waypoints), args.segment_time)
    else:
        pts = _points('--cartesian', args.cartesian)
        geometry = getattr(robot_cfg, 'geometry', None)
        if geometry is not None:                                  # the qbdelta
            from soft_ilc_ros.model.delta import inverse_kinematics

            def ik(p):
                return inverse_kinematics(p, geometry)
        elif robot_cfg.n_joints == 2:
            lengths = robot_cfg.link_length

            def ik(p):
                return planar_ik(p, lengths, elbow=args.elbow)
        else:
            raise ConfigError('--cartesian: inverse kinematics only for a 2-link chain or the '
                              f'qbdelta; this robot has {robot_cfg.n_joints} joints (use '
                              '--waypoints)')
        path = cartesian_path(waypoint_path(pts, args.segment_time), ik)
    return ScriptedHand(path, stiffness=args.hand_stiffness, damping=args.hand_damping)


def cmd_teach(args) -> int:
    from soft_ilc_ros.ilc.demonstration import (fit_demonstration, read_recording,
                                                RECORDING_CSV, write_demonstration,
                                                write_recording, write_task_config)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f'--out: {out} exists and is not a directory')
    template = args.config
    if args.from_recording:
        t, q, joints = read_recording(args.from_recording)
        source = f'refit of {args.from_recording}'
    elif args.sim:
        from soft_ilc_ros.experiment.teach import teach_in_simulation
        from soft_ilc_ros.params.configs import load_experiment
        exp = load_experiment(args.sim, _overrides(args))
        hand = _scripted_hand(args, exp.sim.robot)
        print(f'teach (simulation) {exp.path}: scripted hand for {hand.duration:.2f} s, joints at '
              f'd = {args.d_min:g} rad, motors {args.mode}', flush=True)
        touched = {}
        t, q = teach_in_simulation(exp.sim, hand, mode=args.mode, d_min=args.d_min,
                                   rate=args.rate, stats=touched)
        if 'peak_contact_force' in touched:
            by = touched.get('peak_force_by_obstacle') or {}
            print(f"demonstration contact: peak {touched['peak_contact_force']:.2f} N"
                  + ''.join(f', {name} {f:.2f} N' for name, f in sorted(by.items())), flush=True)
        joints = list(exp.controller.joints)
        template = template or args.sim
        source = f'simulated hand on {Path(args.sim).name}'
    else:
        cli_ros = _load_cli_ros()
        if cli_ros is None:
            raise ConfigError("'teach' over ROS needs soft_ilc_ros.cli_ros (not installed); use "
                              '--sim CONFIG or --from-recording FILE')
        stop = ('Ctrl-C' if args.duration is None else f'{args.duration:g} s or Ctrl-C')
        what = (f'softening the joints to d = {args.d_min:g} rad, then switching the motors off '
                "(the driver's ~/set_motors; on again at the end)" if args.mode == 'off' else
                f'holding the joints at d = {args.d_min:g} rad (motors {args.mode})')
        print(f'teach: {what}; move the robot, recording joint_states until {stop}', flush=True)
        t, q, joints = cli_ros.record_demonstration(
            ns=args.ns, devices=args.devices, duration=args.duration, mode=args.mode,
            d_min=args.d_min, rate=args.command_rate, wait=args.wait, driver=args.driver)
        source = 'recorded over ROS'
    if len(t) == 0:
        raise ConfigError('teach: nothing was recorded')
    try:
        out.mkdir(parents=True, exist_ok=True)
        if not args.from_recording:
            write_recording(out / RECORDING_CSV, t, q, joints)
    except OSError as exc:
        raise ConfigError(f'--out: cannot write to {out}: {exc.strerror or exc}') from exc
    print(f'recorded {len(t)} samples over {t[-1]:.2f} s of {", ".join(joints)}', flush=True)
    demo = fit_demonstration(t, q, rate=args.rate, knot_spacing=args.knot_spacing,
                             smoothing=args.smoothing, motion_threshold=args.motion_threshold,
                             hold=args.hold, d_rest=args.d_rest, d_move=args.d_move,
                             ramp=args.ramp)
    traj, stiff = write_demonstration(demo, out, joints=joints, source=source)
    print(f'motion {demo.motion[0]:.2f} .. {demo.motion[1]:.2f} s of a {demo.duration:.2f} s '
          'rest-to-rest trajectory; fit RMS '
          + ', '.join(f'{x * 1e3:.2f}' for x in demo.fit_rms) + ' mrad, max '
          + ', '.join(f'{x * 1e3:.2f}' for x in demo.fit_max) + ' mrad')
    print(f'wrote {traj} and {stiff}')
    if template:
        task = write_task_config(template, out, joints=joints)
        print(f'wrote {task}: learn it with  soft-ilc simulate {task}  (or the controller node)')
    return 0


def _identify_table(joints, truth=None) -> str:
    head = f'{"joint":10} {"I kg m^2":>11} {"beta N m s":>11} {"F_c N m":>9} {"Delta N m":>10} ' \
           f'{"residual":>9}'
    lines = [head]
    for i, j in enumerate(joints):
        lines.append(f'{j.joint:10} {j.inertia:11.5g} {j.damping:11.4g} {j.coulomb:9.3g} '
                     f'{j.load_torque:10.4g} {j.residual:9.2g}')
        if truth is not None:
            tr = truth[i]
            lines.append(f'{"  truth":10} {tr["inertia"]:11.5g} {tr["damping"]:11.4g} '
                         f'{tr["coulomb"]:9.3g} {tr["load_torque"]:10.4g}')
    return '\n'.join(lines)


def cmd_identify(args) -> int:
    """``soft-ilc identify``: offline on CONFIG's simulated robot, from a bag, or over ROS."""
    from soft_ilc_ros.experiment.identify import (identify_bag, relative_errors,
                                                  run_identification, true_model, write_bag)
    from soft_ilc_ros.ilc.identification_engine import overlay_yaml
    if args.node:
        cli_ros = _load_cli_ros()
        if cli_ros is None:
            raise ConfigError('identify --node needs the ROS part of soft-ilc '
                              '(soft_ilc_ros.cli_ros), which is not installed')
        return cli_ros.cmd_identify(args)
    if (args.config is None) == (args.bag is None):
        raise ConfigError('identify: give CONFIG (the simulated robot), --bag BAG (a recording) '
                          'or --node NAME (the ~/identify service)')
    truth = None
    if args.bag is not None:
        outcome = identify_bag(args.bag)
        source = f'soft-ilc identify --bag {args.bag}'
    else:
        from soft_ilc_ros.params.configs import load_experiment
        exp = load_experiment(args.config, overrides=_overrides(args))
        outcome = run_identification(exp.controller, exp.sim, command_delay=args.command_delay)
        if outcome.aborted:
            raise ConfigError(f'identification aborted: {outcome.reason}')
        truth = true_model(exp.controller, exp.sim)
        source = f'soft-ilc identify {args.config}'
    reply = outcome.to_dict()
    if truth is not None:
        reply['truth'] = truth
        reply['relative_error'] = relative_errors(outcome.joints, truth)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        if args.bag is None:
            stamp = time.strftime('%Y%m%d-%H%M%S')
            reply['bag'] = str(write_bag(outcome, out, f'identification_{stamp}'))
        atomic_write_text(out / 'identified.yaml', overlay_yaml(args.node_name, outcome.joints,
                                                                source=source))
        reply['overlay'] = str(out / 'identified.yaml')
        atomic_write_text(out / 'identification.json',
                          json.dumps(reply, indent=1, default=_json_default) + '\n')
    if args.json:
        print(json.dumps(reply, default=_json_default))
        return 0
    print(_identify_table(outcome.joints, truth))
    if truth is not None:
        for row in reply['relative_error']:
            print(f'{row["joint"]}: error ' + ', '.join(
                f'{k} {"n/a (truth 0)" if v is None else f"{100 * v:+.1f} %"}'
                for k, v in row.items() if k != 'joint'))
    for key in ('bag', 'overlay'):
        if key in reply:
            print(f'{key}: {reply[key]}')
    if 'overlay' in reply:
        print(f'run with it: --ros-args --params-file EXPERIMENT.yaml --params-file '
              f'{reply["overlay"]}')
    return 0


# --------------------------------------------------------------------------------------------
# paper-figures
# --------------------------------------------------------------------------------------------
def cmd_paper_figures(args) -> int:
    from soft_ilc_ros.experiment.figures import make_paper_figures
    t0 = time.monotonic()
    run = make_paper_figures(args.outdir, config_dir=args.config_dir, iterations=args.iterations,
                             quick=args.quick, only=args.only,
                             log=lambda line: print(line, flush=True))
    for note in run.notes:
        print(f'note: {note}')
    out = Path(args.outdir)
    print(f'wrote {len(run.files)} figures and {out / "summary.md"} in '
          f'{time.monotonic() - t0:.1f} s:')
    for path in run.files.values():
        print(f'  {path}')
    return 0


# --------------------------------------------------------------------------------------------
# Parser and entry point
# --------------------------------------------------------------------------------------------
def _add_config_options(p: argparse.ArgumentParser) -> None:
    p.add_argument('config',
                   help='ROS 2 parameters YAML with "controller" and "sim_driver" sections')
    p.add_argument('--R', type=_float, default=None, metavar='R',
                   help='LQ input weight R > 0 (overrides controller.R, clears '
                        'controller.R_joints and controller.delta)')
    p.add_argument('--delta', type=_float, default=None, metavar='D',
                   help='stiffness budget delta > 0 in N m/rad: R is chosen so that max '
                        'sigma|K_pon| <= D')
    p.add_argument('--set', action='append', metavar='NODE.NAME=VALUE',
                   help='override a parameter, value in YAML syntax, e.g. '
                        '--set controller.stiffness.value=[0.17] (repeatable)')


def build_parser(with_ros: bool | str = False) -> argparse.ArgumentParser:
    """
    Build the ``soft-ilc`` parser; ``with_ros`` adds those of :mod:`soft_ilc_ros.cli_ros`.

    With ``with_ros='required'`` failing to load them is an error, else they are left out.
    """
    parser = argparse.ArgumentParser(
        prog='soft-ilc',
        description='Decentralized iterative learning control for soft robots (Angelini et al., '
                    'T-RO 2018).')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')

    p = sub.add_parser('simulate',
                       help='learn offline on the simulated robot; write results.json and plots',
                       description='Run the learning offline on the simulated robot of CONFIG.')
    _add_config_options(p)
    p.add_argument('--iterations', '-k', type=_positive_int, default=None, metavar='K',
                   help='number of trials (default: controller.max_iterations)')
    p.add_argument('--command-delay', type=_nonneg_int, default=0, metavar='L',
                   help='control periods between a measurement and the action of its command, as '
                        'in a real loop (the ROS drivers: 1); default 0 = the ideal loop')
    p.add_argument('--out', '-o', default=None, metavar='DIR',
                   help='output directory (default: results/<config name>)')
    p.add_argument('--no-plots', action='store_true', help='write results.json only')
    p.add_argument('--no-progress', action='store_true', help='no progress bar on stderr')
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser('teach',
                       help='record a demonstration (joints soft) -> trajectory and d(t) CSVs',
                       description='Teaching by demonstration: hold the joints at minimum '
                                   'stiffness, record the joint states while the robot is moved '
                                   '(over ROS, or by a scripted hand on the simulated robot), fit '
                                   'a rest-to-rest trajectory; write recording.csv, '
                                   'trajectory.csv, stiffness.csv and task.yaml into OUT.')
    p.add_argument('--out', '-o', required=True, metavar='DIR', help='output directory')
    src = p.add_argument_group('source (default: a driver over ROS)')
    src.add_argument('--sim', metavar='CONFIG', default=None,
                     help='the simulated robot of CONFIG, moved by a scripted hand')
    src.add_argument('--from-recording', metavar='CSV', default=None,
                     help='refit a recording.csv written earlier (no robot)')
    src.add_argument('--config', metavar='TEMPLATE', default=None,
                     help='params file to copy into task.yaml, pointed at the CSVs (default with '
                          '--sim: CONFIG)')
    ros = p.add_argument_group('over ROS')
    ros.add_argument('--ns', default='', help='namespace of the driver (default: none)')
    ros.add_argument('--devices', nargs='+', default=None, metavar='D',
                     help='devices to record (default: every D_shaft_joint of joint_states)')
    ros.add_argument('--duration', type=_float, default=None, metavar='S',
                     help='seconds to record (default: until Ctrl-C)')
    ros.add_argument('--command-rate', type=_float, default=50.0, metavar='HZ',
                     help='rate of the hold command (default 50)')
    ros.add_argument('--wait', type=_float, default=10.0, metavar='S',
                     help='seconds to wait for joint_states (default 10)')
    ros.add_argument('--driver', default=None, metavar='NODE',
                     help='--mode off: the driver node whose ~/set_motors to call (default: the '
                          'only one offering it in --ns)')
    p.add_argument('--mode', choices=('hold', 'follow', 'off'), default='hold',
                   help='motors hold r where they are (default), follow the shaft, or off: '
                        'softened to --d-min, then switched off through ~/set_motors of the '
                        'driver and on again at the end')
    p.add_argument('--d-min', type=_float, default=0.0, metavar='D',
                   help='stiffness input while teaching, rad (default 0: minimum stiffness)')
    sim = p.add_argument_group('simulated hand (--sim)')
    sim.add_argument('--waypoints', default=None, metavar='"q1,q2;..."',
                     help='joint-space waypoints of the hand, rad')
    sim.add_argument('--cartesian', default=None, metavar='"x,y;..."',
                     help='end-effector waypoints, m (2-link chain: x,y; qbdelta: x,y,z), via IK')
    sim.add_argument('--segment-time', type=_float, default=1.5, metavar='S',
                     help='seconds per waypoint segment (default 1.5)')
    sim.add_argument('--elbow', type=_float, default=1.0, help='2-link IK elbow sign (+1/-1)')
    sim.add_argument('--hand-stiffness', type=_float, default=20.0, metavar='K',
                     help="the hand's joint stiffness, N m/rad (default 20)")
    sim.add_argument('--hand-damping', type=_float, default=0.3, metavar='B',
                     help="the hand's joint damping, N m s/rad (default 0.3)")
    sim.add_argument('--set', action='append', metavar='NODE.NAME=VALUE',
                     help='override a parameter of CONFIG (repeatable)')
    fit = p.add_argument_group('fit')
    fit.add_argument('--rate', type=_float, default=100.0, metavar='HZ',
                     help='samples per second of trajectory.csv (and of the simulated '
                          'recording) (default 100)')
    fit.add_argument('--knot-spacing', type=_float, default=0.1, metavar='S',
                     help='spline knot interval, s (default 0.1)')
    fit.add_argument('--smoothing', type=_float, default=1e-4, metavar='L',
                     help='third-difference penalty of the fit (default 1e-4)')
    fit.add_argument('--motion-threshold', type=_float, default=0.01, metavar='RAD',
                     help='displacement from rest that counts as motion (default 0.01 rad)')
    fit.add_argument('--hold', type=_float, default=0.5, metavar='S',
                     help='rest before and after the motion, s (default 0.5)')
    fit.add_argument('--d-rest', type=_float, default=0.1, metavar='D',
                     help='d(t) template at rest, rad (default 0.1)')
    fit.add_argument('--d-move', type=_float, default=0.0, metavar='D',
                     help='d(t) template while moving, rad (default 0)')
    fit.add_argument('--ramp', type=_float, default=0.3, metavar='S',
                     help='d(t) transition time, s (default 0.3)')
    p.set_defaults(func=cmd_teach, R=None, delta=None)

    p = sub.add_parser('paper-figures',
                       help="regenerate the paper's figures (Exps 1-3, 4 if configured) in "
                            'simulation, with summary.md',
                       description="Run the paper's experiments offline on the simulated robots "
                                   'and draw Figs. 3-10 (and 12 with config/paper_exp4_delta.yaml)'
                                   ' into OUTDIR, with summary.md comparing the numbers to the '
                                   "paper's.")
    p.add_argument('outdir', metavar='OUTDIR', help='output directory')
    p.add_argument('--iterations', '-k', type=_positive_int, default=None, metavar='K',
                   help="iterations of every experiment (default: the paper's, 100/150/150)")
    p.add_argument('--quick', action='store_true',
                   help='short settings: 3 iterations, shortened Exp. 2/3 trials (for tests)')
    p.add_argument('--only', nargs='+', default=None, metavar='EXP',
                   choices=('exp1', 'exp2', 'exp3', 'exp4'), help='run only these experiments')
    p.add_argument('--config-dir', default=None, metavar='DIR',
                   help="folder of the paper_exp*.yaml configs (default: the package's config/)")
    p.set_defaults(func=cmd_paper_figures)

    p = sub.add_parser('gains',
                       help='print the synthesised gains, delta and conditions (16), (21)',
                       description='Synthesise the gains of CONFIG and check the convergence '
                                   'conditions.')
    _add_config_options(p)
    p.add_argument('--json', action='store_true', help='machine-readable output')
    p.set_defaults(func=cmd_gains)

    p = sub.add_parser('identify',
                       help='identify I, beta, Coulomb friction and Delta per joint (r steps)',
                       description='The identification experiment: r steps around qhat(0), one '
                                   'joint at a time while the others hold; fit I, beta, F_c and '
                                   'Delta. On the simulated robot of CONFIG (offline, compared '
                                   'with its truth), from a recorded bag (--bag), or over ROS by '
                                   "the controller's ~/identify (--node).")
    p.add_argument('config', nargs='?', default=None,
                   help='ROS 2 parameters YAML (controller and sim_driver sections)')
    p.add_argument('--bag', default=None, metavar='BAG',
                   help='fit the identification bag BAG again (from ~/identify or --out)')
    p.add_argument('--set', action='append', metavar='NODE.NAME=VALUE',
                   help='override a parameter of CONFIG (repeatable)')
    p.add_argument('--command-delay', type=_nonneg_int, default=1, metavar='L',
                   help='offline: control periods from a measurement to its command acting '
                        '(default 1, as over ROS)')
    p.add_argument('--out', '-o', default=None, metavar='DIR',
                   help='write identified.yaml (the params overlay), identification.json and, '
                        'offline, the bag into DIR')
    p.add_argument('--node-name', default='controller',
                   help='controller node name the overlay is written for (default controller)')
    p.add_argument('--json', action='store_true', help='machine-readable output')
    ros = p.add_argument_group('over ROS (the ~/identify service)')
    ros.add_argument('--node', action='append', default=None,
                     help='controller node to call (repeatable)')
    ros.add_argument('--ns', default='', help='namespace of the controller node (default: none)')
    ros.add_argument('--timeout', type=float, default=None,
                     help='seconds to wait for the reply (default: forever)')
    ros.add_argument('--wait', type=float, default=10.0,
                     help='seconds to wait for the service to appear (default: 10)')
    p.set_defaults(func=cmd_identify, R=None, delta=None)

    if with_ros:
        try:
            cli_ros = _load_cli_ros()
        except ImportError as exc:
            if with_ros == 'required':
                raise ConfigError(f'the ROS subcommands cannot be loaded: {exc}') from exc
            cli_ros = None               # plain help still works without the ROS part
        if cli_ros is not None:
            cli_ros.register(sub)
    return parser


def _load_cli_ros():
    """Import the ROS subcommands module; None when it is not there."""
    if importlib.util.find_spec('soft_ilc_ros.cli_ros') is None:
        return None
    return importlib.import_module('soft_ilc_ros.cli_ros')


def _wants_ros(argv: list[str]) -> bool | str:
    first = next((a for a in argv if not a.startswith('-')), None)
    if first in ROS_COMMANDS:
        return 'required'
    return first is None or first == 'help'


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``soft-ilc``; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    first = next((a for a in argv if not a.startswith('-')), None)
    try:
        if first in ROS_COMMANDS and importlib.util.find_spec('soft_ilc_ros.cli_ros') is None:
            raise ConfigError(f"'{first}' needs the ROS part of soft-ilc (soft_ilc_ros.cli_ros), "
                              'which is not installed')
        parser = build_parser(with_ros=_wants_ros(argv))
    except SoftIlcError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return EXIT_USAGE
    args = parser.parse_args(argv)
    if not getattr(args, 'func', None):
        parser.print_help()
        return EXIT_USAGE
    try:
        return int(args.func(args) or 0)
    except SoftIlcError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print('error: interrupted', file=sys.stderr)
        return 130
    except BrokenPipeError:
        try:
            sys.stdout = open(os.devnull, 'w')
        except OSError:
            pass
        return 1


if __name__ == '__main__':
    sys.exit(main())
