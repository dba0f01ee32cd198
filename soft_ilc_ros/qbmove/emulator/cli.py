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

"""Console script ``qbmove_emulator``: emulated qbmove devices on a pty or python-can."""
from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading

from soft_ilc_ros.errors import ConfigError

from .firmware import Faults, QbmoveEmulator
from .plants import default_plant, Plant, SimRobotPlant, SteppedPlant
from .servers import serve_can, serve_pty
from ..errors import QbmoveConnectionError

__all__ = ['cli_plant', 'main', 'parser']


def _cli_plant(args) -> Plant | None:
    """Build the plant the CLI options ask for (None: the emulator's default); ConfigError."""
    ids = list(args.ids)
    if args.q0 is not None and args.robot is None and args.plant != 'sim':
        raise ConfigError(f'--q0: needs --robot PRESET or --plant sim, got --plant {args.plant}')
    if args.q0 is not None and len(args.q0) != len(ids):
        raise ConfigError(f'--q0: expected {len(ids)} values (one per device of --ids {ids}), got '
                          f'{len(args.q0)}')
    if args.q0 is not None and not all(math.isfinite(q) for q in args.q0):
        raise ConfigError(f'--q0: must be finite (rad), got {args.q0}')
    plant = None
    if args.robot is not None:
        if args.plant == 'first-order':
            raise ConfigError(f'--robot {args.robot}: simulates the robot, incompatible with '
                              '--plant first-order')
        from soft_ilc_ros.sim.backends import make_simulated_robot
        from soft_ilc_ros.sim.presets import robot_preset
        config = robot_preset(args.robot)
        # a serial preset on the planar chain, the qbdelta (qbdelta, qbdelta_exp4) on MuJoCo
        robot = make_simulated_robot(config)
        if robot.n_joints != len(ids):
            raise ConfigError(f'--ids: preset {args.robot!r} has {robot.n_joints} joint(s), one '
                              f'device each; got {len(ids)} ids {ids}')
        plant = SimRobotPlant(robot, q0=args.q0)
    elif args.q0 is not None:                                  # --plant sim
        plant = SimRobotPlant.from_config(len(ids), q0=args.q0)
    if args.min_step != 0.0:
        plant = SteppedPlant(plant if plant is not None else default_plant(len(ids), args.plant),
                             args.min_step)
    return plant


def parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``qbmove_emulator`` (see :func:`main`)."""
    ap = argparse.ArgumentParser(prog='qbmove_emulator',
                                 description='qbmove firmware v6 emulator (pty or python-can)')
    ap.add_argument('--ids', type=int, nargs='+', default=[1],
                    help='device IDs on the bus (default: 1)')
    ap.add_argument('--link', default=None,
                    help='symlink pointing to the pty slave (e.g. /tmp/qbmove_pty)')
    ap.add_argument('--can', metavar='CHANNEL', default=None,
                    help='serve on python-can instead of a pty')
    ap.add_argument('--can-interface', default='virtual',
                    help='python-can interface (default: virtual)')
    ap.add_argument('--plant', choices=('auto', 'sim', 'first-order'), default='auto')
    ap.add_argument('--robot', metavar='PRESET', default=None,
                    help='simulated robot preset of soft_ilc_ros.sim.presets (e.g. exp2_3dof; '
                         'qbdelta or qbdelta_exp4: the MuJoCo Delta, 3 devices), one device per '
                         'joint')
    ap.add_argument('--q0', type=float, nargs='+', metavar='Q', default=None,
                    help='initial shaft positions (rad), one per device (with --robot or --plant '
                         'sim)')
    ap.add_argument('--min-step', type=float, default=0.0, metavar='S',
                    help='advance the plant in steps of at least S seconds (SteppedPlant; default '
                         '0 = every tick)')
    ap.add_argument('--nice', type=int, default=0, metavar='N',
                    help='lower the nice value by N at start (needs privileges; a notice if '
                         'refused)')
    ap.add_argument('--ready-file', default=None, metavar='PATH',
                    help='once serving, write the serving path (link, pty slave or CAN '
                         'interface:channel) to PATH')
    ap.add_argument('--drop', type=float, default=0.0, help='probability of dropping a reply')
    ap.add_argument('--corrupt', type=float, default=0.0,
                    help='probability of corrupting each reply byte')
    ap.add_argument('--delay', type=float, default=0.0, help='extra delay (s) of delayed replies')
    ap.add_argument('--delay-prob', type=float, default=0.0,
                    help='probability of delaying a reply')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--faults-after', type=float, default=0.0, metavar='S',
                    help='inject the faults only S seconds after start (lets a host configure '
                         'first)')
    ap.add_argument('--watchdog-action', choices=('off', 'hold'), default='off',
                    help="on firmware watchdog expiry: 'off' switches the motors off (the "
                         "firmware, main.c); 'hold' holds the present motor positions")
    return ap


def cli_plant(argv) -> Plant | None:
    """
    Build the plant that ``qbmove_emulator ARGV`` serves (None: the emulator's default).

    The same options and checks as :func:`main` (``--ids``, ``--plant``, ``--robot``, ``--q0``,
    ``--min-step``); raises ConfigError.
    """
    return _cli_plant(parser().parse_args(argv))


def _write_ready_file(path: str, text: str) -> None:
    """Write ``text`` to ``path`` atomically (temporary file in its directory + os.replace)."""
    tmp = f'{path}.tmp{os.getpid()}'
    try:
        with open(tmp, 'w') as f:
            f.write(text)
        os.replace(tmp, path)
    except OSError:
        if os.path.lexists(tmp):
            os.unlink(tmp)
        raise


def _remove_ready_file(path: str, text: str | None = None) -> None:
    """Remove ``path`` (only if it holds ``text``, when given); leave missing/unreadable ones."""
    try:
        if text is not None:
            with open(path) as f:
                if f.read() != text:
                    return
        os.unlink(path)
    except OSError:
        pass


def main(argv=None) -> int:
    """
    Run the console script ``qbmove_emulator``: devices ``--ids`` on a pty or python-can.

    Usage::

        qbmove_emulator [--ids ID [ID ...]] [--link PATH | --can CHANNEL [--can-interface IF]]
                        [--plant {auto,sim,first-order}] [--robot PRESET] [--q0 Q [Q ...]]
                        [--min-step S] [--nice N] [--ready-file PATH] [--drop P] [--corrupt P]
                        [--delay S] [--delay-prob P]
                        [--seed N] [--faults-after S] [--watchdog-action {off,hold}]

    ``--faults-after S`` starts the injected faults S seconds after serving (so a host can
    configure first: the 1201-byte parameter list rarely survives a per-byte corruption).
    ``--robot PRESET`` backs the devices with
    ``SimRobotPlant(make_simulated_robot(robot_preset(PRESET)), q0)`` (one device per joint,
    ``--q0`` the initial shaft positions in rad): a serial preset on the planar chain, the qbdelta
    presets ``qbdelta`` and ``qbdelta_exp4`` on MuJoCo (three devices, one per actuator A1-A3; by
    default at rest with the arms horizontal, q = ``joint_offset``); ``--min-step S`` wraps the
    plant in :class:`SteppedPlant`.
    Prints ``qbmove_emulator: devices ... serving on ...`` when up, then writes the serving path to
    ``--ready-file`` (a stale one is removed at start, ours at exit), and prints
    ``qbmove_emulator: stopped; active devices: [...]`` (IDs with the motors on) on SIGTERM /
    SIGINT.

    Returns
    -------
    int
        0 after a signal; 2 on a configuration or startup error (one ``qbmove_emulator: ...`` line
        on stderr).

    """
    args = parser().parse_args(argv)
    if args.nice:
        try:
            os.nice(-args.nice)
        # PermissionError included: keep running at the current value
        except OSError as exc:
            print(f'qbmove_emulator: --nice {args.nice}: not applied ({exc}); running at nice '
                  f'{os.nice(0)}',
                  file=sys.stderr, flush=True)
    if args.ready_file:
        # stale file of an earlier run: not ready yet
        _remove_ready_file(args.ready_file)
    try:
        plant = _cli_plant(args)
        if not (math.isfinite(args.faults_after) and args.faults_after >= 0):
            raise ConfigError('--faults-after: must be a number of seconds >= 0, got '
                              f'{args.faults_after!r}')
        faults = Faults(drop_prob=args.drop, corrupt_prob=args.corrupt, delay=args.delay,
                        delay_prob=args.delay_prob)
        faults.validate()
        emu = QbmoveEmulator(ids=args.ids, plant=plant, plant_kind=args.plant, seed=args.seed,
                             watchdog_action=args.watchdog_action,
                             faults=faults if args.faults_after == 0 else Faults())
    except (ConfigError, OSError, QbmoveConnectionError) as exc:
        print(f'qbmove_emulator: {exc}', file=sys.stderr, flush=True)
        return 2
    try:
        if args.can:
            server = serve_can(emu, interface=args.can_interface, channel=args.can)
            where = f'CAN {args.can_interface}:{args.can}'
            ready = f'{args.can_interface}:{args.can}'
        else:
            server = serve_pty(emu, args.link)
            where = server.slave_path + (f' (link {args.link})' if args.link else '')
            ready = server.port
    except (ConfigError, OSError, QbmoveConnectionError) as exc:
        print(f'qbmove_emulator: {exc}', file=sys.stderr, flush=True)
        return 2
    stop = threading.Event()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
    try:
        plant_name = type(emu.plant).__name__
        if isinstance(emu.plant, SteppedPlant):
            plant_name = f'{type(emu.plant.plant).__name__}, min step {emu.plant.min_step:g} s'
        print(f'qbmove_emulator: devices {args.ids} ({plant_name}) serving on {where}', flush=True)
        if args.ready_file:
            try:
                _write_ready_file(args.ready_file, ready)
            except OSError as exc:
                print(f'qbmove_emulator: --ready-file {args.ready_file}: {exc}', file=sys.stderr,
                      flush=True)
                return 2
        try:
            if args.faults_after > 0 and not stop.wait(args.faults_after):
                with emu.lock:
                    emu.faults = faults
                print(f'qbmove_emulator: faults on: {faults}', flush=True)
            while not stop.wait(0.5):
                pass
        except KeyboardInterrupt:
            pass
        with emu.lock:
            active = sorted(d.id for d in emu.devices.values() if d.active)
        print(f'qbmove_emulator: stopped; active devices: {active}', flush=True)
    finally:
        server.stop()
        if args.ready_file:
            _remove_ready_file(args.ready_file, ready)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0
