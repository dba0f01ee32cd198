"""ROS subcommands of ``soft-ilc``: talk to a running controller node, run the demo, draw reports.

::

    soft-ilc trial|learn|update|reset|abort [--ns NS] [--node controller] [--timeout S]
    soft-ilc demo [--iterations N] [--out DIR] [--config config/paper_exp1.yaml]
    soft-ilc report DIR

``trial`` ... ``abort`` call the controller's ``std_srvs/Trigger`` services exactly as
``ros2 service call /controller/run_trial std_srvs/srv/Trigger`` would and print the JSON reply
(exit status 0 on success, 1 when the node refused or the trial aborted, 2 when the service is
not there).  ``demo`` starts ``sim_driver`` and ``controller`` as processes (like a launch file),
learns paper Experiment 1 and writes bags and PNG plots.  ``report`` reads the bags of a run.
"""
from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from soft_ilc_ros.errors import ConfigError, SoftIlcError

SERVICES = {'trial': 'run_trial', 'learn': 'learn', 'update': 'update', 'reset': 'reset',
            'abort': 'abort'}
EXIT_OK, EXIT_REFUSED, EXIT_UNAVAILABLE = 0, 1, 2
DEFAULT_CONFIG = 'paper_exp1.yaml'


class ServiceUnavailable(SoftIlcError):
    """The controller's service did not appear in time."""


# ============================================================================ service calls
def service_name(ns: str, node: str, service: str) -> str:
    """Fully qualified name ``/ns/node/service`` of a controller service."""
    parts = [p for p in (ns or '').strip('/').split('/') if p] + [node.strip('/'), service]
    return '/' + '/'.join(parts)


class TriggerClient:
    """A private rclpy context + node to call ``std_srvs/Trigger`` services (no signal handlers).

    Use as a context manager; :meth:`call` returns ``(success, message)``.
    """

    def __init__(self, name: str = 'soft_ilc_cli'):
        import rclpy
        from rclpy.signals import SignalHandlerOptions

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f'{name}_{os.getpid()}_{random.randrange(1 << 16)}',
                                      context=self.context)
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._clients = {}

    def wait(self, service: str, timeout: float) -> None:
        """Wait until ``service`` is offered; raise :class:`ServiceUnavailable` after ``timeout`` s."""
        from std_srvs.srv import Trigger
        client = self._clients.get(service)
        if client is None:
            client = self._clients[service] = self.node.create_client(Trigger, service)
        if not client.wait_for_service(timeout_sec=timeout):
            raise ServiceUnavailable(f'service {service} (std_srvs/srv/Trigger) not available within '
                                     f'{timeout:g} s: is the controller running (ROS_DOMAIN_ID='
                                     f'{os.environ.get("ROS_DOMAIN_ID", "0")})?')
        return client

    def call(self, service: str, timeout: float | None = None, wait: float = 10.0) -> tuple[bool, str]:
        """Call ``service``; ``timeout`` (s) bounds the wait for the reply (None = forever)."""
        from std_srvs.srv import Trigger
        client = self.wait(service, wait)
        future = client.call_async(Trigger.Request())
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        if not future.done():
            future.cancel()
            raise ServiceUnavailable(f'{service}: no reply within {timeout:g} s')
        res = future.result()
        return bool(res.success), str(res.message)

    def close(self) -> None:
        try:
            self.executor.shutdown()
            self.node.destroy_node()
        finally:
            self._rclpy.try_shutdown(context=self.context)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _ensure_ros_env() -> None:
    """Loopback discovery and (if unset) a random domain id, for this process and its children."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if not os.environ.get('ROS_DOMAIN_ID'):
        os.environ['ROS_DOMAIN_ID'] = str(random.randint(1, 100))


def _print_reply(success: bool, message: str) -> None:
    try:
        text = json.dumps(json.loads(message), indent=2)
    except ValueError:
        text = message
    print(f'success: {str(success).lower()}')
    print(text)


def _cmd_service(args) -> int:
    service = service_name(args.ns, args.node, SERVICES[args.command])
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    try:
        with TriggerClient() as client:
            success, message = client.call(service, timeout=args.timeout, wait=args.wait)
    except ServiceUnavailable as exc:
        print(f'error: {exc}', file=sys.stderr)
        return EXIT_UNAVAILABLE
    _print_reply(success, message)
    return EXIT_OK if success else EXIT_REFUSED


# ============================================================================ report
def _bag_dirs(root: Path) -> list[Path]:
    """Complete bags under ``root`` (directories with metadata.yaml and no PARTIAL marker)."""
    from soft_ilc_ros.recording.bag import PARTIAL_MARKER, PARTIAL_SUFFIX
    out = []
    for meta in root.rglob('metadata.yaml'):
        d = meta.parent
        if d.name.endswith(PARTIAL_SUFFIX) or (d / PARTIAL_MARKER).exists():
            continue
        out.append(d)
    return sorted(out, key=lambda p: p.name)


def _topic(bag: dict, suffix: str):
    for topic, msgs in bag.items():
        if topic == suffix or topic.endswith('/' + suffix.lstrip('/')):
            return msgs
    return []


def load_run(root) -> dict:
    """Summaries and tracking data of every complete iteration bag under ``root``.

    Returns
    -------
    dict
        ``{node: [iteration dict, ...]}`` sorted by recording order; each iteration dict holds the
        JSON summary (``k, E, feedback_rms, ...``) plus ``bag`` (path) and, loaded lazily by
        :func:`tracking`, the time series.
    """
    from soft_ilc_ros.recording.bag import read_bag

    root = Path(root).expanduser()
    if not root.is_dir():
        raise ConfigError(f'report DIR: {root} is not a directory')
    runs: dict[str, list] = {}
    for path in _bag_dirs(root):
        bag = read_bag(path)
        summaries = _topic(bag, 'iteration')
        if not summaries:
            continue
        summary = json.loads(summaries[-1][1].data)
        summary['bag'] = str(path)
        runs.setdefault(summary.get('node', 'controller'), []).append(summary)
    return runs


def tracking(bag_path) -> dict:
    """Time series of one iteration bag: t, qhat (reference) and q (own shaft joints, on the stamps)."""
    import numpy as np

    from soft_ilc_ros.recording.bag import read_bag

    bag = read_bag(bag_path)
    ref = _topic(bag, 'reference')
    if not ref:
        raise ConfigError(f'{bag_path}: no reference topic recorded')
    names = list(ref[0][1].name)
    stamp = lambda m: m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec  # noqa: E731
    t0 = stamp(ref[0][1])
    t_ref = np.array([stamp(m) - t0 for _, m in ref])
    qhat = np.array([np.asarray(m.position, float) for _, m in ref])
    t_q, q = [], []
    for _, m in _topic(bag, 'joint_states'):
        idx = {n: i for i, n in enumerate(m.name)}
        if all(n in idx for n in names):
            t_q.append(stamp(m) - t0)
            q.append([float(m.position[idx[n]]) for n in names])
    fb = _topic(bag, 'feedback')
    return {'names': names, 't_ref': t_ref, 'qhat': qhat, 't_q': np.array(t_q),
            'q': np.array(q).reshape(len(t_q), len(names)),
            'r_fb': np.array([np.asarray(m.position, float) for _, m in fb])}


def write_report(root, out_dir=None) -> list[Path]:
    """Draw E(k), feedback RMS and first-vs-last tracking PNGs of the run in ``root``."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import numpy as np

    from soft_ilc_ros.atomic import atomic_write_bytes

    runs = load_run(root)
    if not runs:
        raise ConfigError(f'report DIR: no complete iteration bags under {root}')
    out_dir = Path(out_dir or Path(root) / 'plots')
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []

    def save(fig, name):
        path = out_dir / name
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    from matplotlib.ticker import MaxNLocator

    for key, ylabel, fname, title in (
            ('E', 'E(k) (26) [rad]', 'error_E.png', 'Tracking error per iteration'),
            ('feedback_rms', 'feedback RMS [rad]', 'feedback_rms.png', 'Feedback action per iteration')):
        fig, ax = plt.subplots(figsize=(6.4, 4))
        for node, its in sorted(runs.items()):
            good = [s for s in its if not s.get('aborted') and s.get(key) is not None]
            vals = [s[key] for s in good]
            line, = ax.plot([s['k'] for s in good], vals, 'o-', label=node)
            if len(vals) > 1:
                ax.annotate(f'{vals[0] / vals[-1]:.1f}x lower' if vals[-1] < vals[0] else '',
                            (good[-1]['k'], vals[-1]), textcoords='offset points', xytext=(-10, 8),
                            ha='right', color=line.get_color())
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylim(bottom=0.0)
        ax.set_xlabel('iteration k')
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
        ax.legend()
        save(fig, fname)

    rows = [(node, its) for node, its in sorted(runs.items())
            if any(not s.get('aborted') for s in its)]
    n_plots = sum(len(tracking_names(its)) for _, its in rows)
    n = max(n_plots, 1)
    fig, axes = plt.subplots(n, 2, figsize=(12, 3.2 * n), squeeze=False)
    row = 0
    for node, its in rows:
        good = [s for s in its if not s.get('aborted')]
        first, last = tracking(good[0]['bag']), tracking(good[-1]['bag'])
        for j, name in enumerate(first['names']):
            ax, ax_e = axes[row, 0], axes[row, 1]
            ax.plot(first['t_ref'], first['qhat'][:, j], 'k--', lw=1.2, label='reference qhat')
            for tr, s, style in ((first, good[0], '-'), (last, good[-1], '-')):
                ax.plot(tr['t_q'], tr['q'][:, j], style, label=f'q, k = {s["k"]}')
                # tracking error on the reference's grid (mrad)
                e = tr['qhat'][:, j] - np.interp(tr['t_ref'], tr['t_q'], tr['q'][:, j])
                ax_e.plot(tr['t_ref'], 1e3 * e, label=f'k = {s["k"]}: E = {s["E"]:.4f} rad')
            ax.set_title(f'{node}: {name}')
            ax.set_xlabel('t [s]')
            ax.set_ylabel('q [rad]')
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8)
            ax_e.axhline(0.0, color='k', lw=0.8)
            ax_e.set_title(f'{node}: {name} tracking error qhat - q')
            ax_e.set_xlabel('t [s]')
            ax_e.set_ylabel('error [mrad]')
            ax_e.grid(True, alpha=0.3)
            ax_e.legend(fontsize=8)
            row += 1
    save(fig, 'tracking_first_last.png')
    table = {node: [{k: s.get(k) for k in ('k', 'E', 'feedback_rms', 'max_abs_e', 'aborted', 'bag')}
                    for s in its] for node, its in runs.items()}
    summary = out_dir / 'iterations.json'
    atomic_write_bytes(summary, json.dumps(table, indent=1).encode())
    written.append(summary)
    return written


def tracking_names(its) -> list:
    good = [s for s in its if not s.get('aborted')]
    return list(good[0].get('joints', [])) if good else []


def _cmd_report(args) -> int:
    try:
        paths = write_report(args.dir, args.out)
    except SoftIlcError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    for p in paths:
        print(p)
    return EXIT_OK


# ============================================================================ demo
def find_config(name: str) -> Path:
    """A config file given as a path, or by name in the installed share dir or the source tree."""
    p = Path(name).expanduser()
    if p.is_file():
        return p.resolve()
    candidates = [Path(__file__).resolve().parents[1] / 'config' / p.name]
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.insert(0, Path(get_package_share_directory('soft_ilc_ros')) / 'config' / p.name)
    except Exception:   # not installed with colcon: the source tree is enough
        pass
    for c in candidates:
        if c.is_file():
            return c
    raise ConfigError(f'--config: {name} not found (looked in {", ".join(map(str, [p] + candidates))})')


def node_command(executable: str, module: str) -> list[str]:
    """The installed console script: next to this Python (``.venv/bin/controller``) or on PATH.

    Only when the script is missing (package not installed with its entry points) does it fall
    back to ``python -c`` of the module's ``main``, saying so on stderr.
    """
    exe = Path(sys.executable).with_name(executable)
    if exe.is_file() and os.access(exe, os.X_OK):
        return [str(exe)]
    found = shutil.which(executable)
    if found:
        return [found]
    print(f'soft-ilc: console script {executable!r} not found next to {sys.executable} nor on PATH '
          f'(install the package: pip install -e . or colcon build); running {module}.main with '
          f'python -c instead', file=sys.stderr)
    return [sys.executable, '-c', f'import sys; from {module} import main; sys.exit(main())']


#: Nice decrement given to the driver processes the demo starts (the controller raises its own).
DRIVER_NICE = 10


def raise_priority_preexec(increment: int = DRIVER_NICE):
    """A ``preexec_fn`` for :class:`subprocess.Popen` that lowers the child's nice value.

    The simulated driver is a real-time loop like the controller; on a machine shared with batch
    jobs it otherwise waits several ms for the CPU.  Silently does nothing without CAP_SYS_NICE
    or with ``SOFT_ILC_NO_PRIORITY=1``.
    """
    def preexec():
        if os.environ.get('SOFT_ILC_NO_PRIORITY'):
            return
        try:
            os.nice(-int(increment))
        except OSError:
            pass
    return preexec


def stop_process(proc: subprocess.Popen, timeout: float = 10.0) -> int:
    """SIGINT, then SIGTERM, then SIGKILL, each after ``timeout`` s; returns the exit code."""
    for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, timeout / 2), (signal.SIGKILL, timeout)):
        if proc.poll() is not None:
            break
        try:
            proc.send_signal(sig)
            proc.wait(timeout=wait)
        except subprocess.TimeoutExpired:
            continue
        except ProcessLookupError:
            break
    return proc.poll()


def _cmd_demo(args) -> int:
    _ensure_ros_env()
    try:
        config = find_config(args.config)
    except ConfigError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    out = Path(args.out).expanduser().resolve()
    out.mkdir(parents=True, exist_ok=True)
    (out / 'logs').mkdir(exist_ok=True)
    storage = out / 'storage'
    common = ['--ros-args', '--params-file', str(config)]
    ctrl_over = ['-p', f'storage_dir:={storage}', '-p', 'record:=true', '-p', 'auto_update:=true',
                 '-p', f'max_iterations:={max(args.iterations, 1)}']
    procs = {}
    print(f'soft-ilc demo: {config.name}, {args.iterations} iterations, ROS_DOMAIN_ID='
          f'{os.environ["ROS_DOMAIN_ID"]}, output {out}')
    from soft_ilc_ros.cli import ProgressBar
    bar = ProgressBar(args.iterations)
    ticker_stop = threading.Event()
    code = EXIT_OK
    try:
        for name, module, extra in (('sim_driver', 'soft_ilc_ros.nodes.sim_driver_node', []),
                                    ('controller', 'soft_ilc_ros.nodes.controller_node', ctrl_over)):
            log = open(out / 'logs' / f'{name}.log', 'w')
            pre = raise_priority_preexec() if name != 'controller' else None   # the controller raises its own
            procs[name] = (subprocess.Popen(node_command(name, module) + common + extra, stdout=log,
                                            stderr=subprocess.STDOUT, start_new_session=True,
                                            preexec_fn=pre), log)
        with TriggerClient('soft_ilc_demo') as client:
            service = service_name('', 'controller', 'run_trial')
            deadline = time.monotonic() + args.startup_timeout
            while True:
                for name, (p, _) in procs.items():
                    if p.poll() is not None:
                        raise ServiceUnavailable(f'{name} exited with status {p.returncode} at start-up; '
                                                 f'see {out / "logs" / (name + ".log")}')
                try:
                    client.wait(service, 1.0)
                    break
                except ServiceUnavailable:
                    if time.monotonic() > deadline:
                        raise
            threading.Thread(target=lambda: [bar.show() for _ in iter(lambda: ticker_stop.wait(0.5), True)],
                             daemon=True).start()
            for i in range(args.iterations):
                bar.text = f'trial {i + 1} running'
                success, message = client.call(service, timeout=args.trial_timeout)
                reply = json.loads(message)
                if not success:
                    bar.clear()
                    print(f'trial refused/aborted: {reply.get("error") or reply.get("reason")}', file=sys.stderr)
                    code = EXIT_REFUSED
                    break
                bar.update(i + 1, f'E({reply["k"]}) = {reply["E"]:.5f} rad')
                if not bar.enabled:
                    print(f'iteration {reply["k"]}: E = {reply["E"]:.5f} rad, feedback rms = '
                          f'{reply["feedback_rms"]:.5f} rad, bag {reply.get("bag")}')
    except KeyboardInterrupt:
        print('\ninterrupted: stopping the nodes', file=sys.stderr)
        code = 130
    except (SoftIlcError, ValueError) as exc:
        bar.clear()
        print(f'error: {exc}', file=sys.stderr)
        code = 2
    finally:
        ticker_stop.set()
        bar.close()
        for name, (p, log) in reversed(list(procs.items())):
            stop_process(p)
            log.close()
    if code in (EXIT_OK, EXIT_REFUSED):
        try:
            for p in write_report(storage, out / 'plots'):
                print(f'wrote {p}')
        except SoftIlcError as exc:
            print(f'error: report: {exc}', file=sys.stderr)
            code = code or 2
        print(f'bags under {storage}; node logs under {out / "logs"}')
    return code


# ============================================================================ argparse
def register(subparsers) -> None:
    """Add ``demo trial learn update reset abort report`` to the ``soft-ilc`` parser."""
    helps = {'trial': 'run one trial (~/run_trial), with auto_update also the update',
             'learn': 'trials + updates until error_threshold or max_iterations (~/learn)',
             'update': 'off-line update from the last trial (~/update)',
             'reset': 'forget the learned feed-forward, back to r0 (~/reset)',
             'abort': 'stop the running trial and hold position (~/abort)'}
    for cmd, text in helps.items():
        p = subparsers.add_parser(cmd, help=text, description=text)
        p.add_argument('--ns', default='', help='namespace of the controller node (default: none)')
        p.add_argument('--node', default='controller', help='controller node name (default: controller)')
        p.add_argument('--timeout', type=float, default=None,
                       help='seconds to wait for the reply (default: forever)')
        p.add_argument('--wait', type=float, default=10.0,
                       help='seconds to wait for the service to appear (default: 10)')
        p.set_defaults(func=_cmd_service, command=cmd)
    p = subparsers.add_parser('demo', help='sim_driver + controller learning paper Experiment 1',
                              description='Start sim_driver and controller, learn, write bags and plots.')
    p.add_argument('--iterations', type=int, default=10, help='number of trials (default 10)')
    p.add_argument('--out', default='soft_ilc_demo', help='output directory (default ./soft_ilc_demo)')
    p.add_argument('--config', default=DEFAULT_CONFIG, help=f'params YAML (default {DEFAULT_CONFIG})')
    p.add_argument('--startup-timeout', type=float, default=60.0, help='s to wait for the nodes')
    p.add_argument('--trial-timeout', type=float, default=300.0, help='s to wait for one trial')
    p.set_defaults(func=_cmd_demo)
    p = subparsers.add_parser('report', help='plots of a run from its bags',
                              description='Read the iteration bags under DIR; draw E(k), feedback RMS, tracking.')
    p.add_argument('dir', help='directory holding the bags (searched recursively)')
    p.add_argument('--out', default=None, help='where to write the PNGs (default DIR/plots)')
    p.set_defaults(func=_cmd_report)
