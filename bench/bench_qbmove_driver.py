"""Loop rate of the qbmove hardware driver against the firmware emulator on a real pty (no ROS).

Prints, for 3 devices at the requested rate: achieved loop rate, overruns, worst cycle time and the
bus counters, without faults and with 5 % dropped replies + 1 % corrupted bytes.  The emulator runs
in this process (it shares the GIL with the loop, so the figures are pessimistic).

    .venv/bin/python bench/bench_qbmove_driver.py [--seconds 4] [--rate 200] [--timeout 0.005]
"""
import argparse
import logging
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

from soft_ilc_ros.driver.qbmove_hw import QbmoveDriverSettings, QbmoveHardware  # noqa: E402
from soft_ilc_ros.qbmove.emulator import Faults, FirstOrderPlant, QbmoveEmulator  # noqa: E402

IDS = (1, 2, 3)


def run(seconds, rate, timeout, faults):
    emu = QbmoveEmulator(ids=IDS, plant=FirstOrderPlant(len(IDS)))
    link = os.path.join(tempfile.mkdtemp(prefix='bench_qbmove_'), 'ttyQB0')
    server = emu.serve_pty(link)
    hw = QbmoveHardware(QbmoveDriverSettings(device_ids=IDS, serial_port=link, rate=rate, timeout=timeout,
                                             command_timeout=0.0))
    try:
        hw.configure()
        n = [0]
        hw.activate(lambda smp: n.__setitem__(0, n[0] + 1))
        emu.faults = faults
        hw.loop_stats()                                  # start the measuring window
        time.sleep(seconds)
        stats = hw.loop_stats()
        counters = {k: sum(hw.counters(i)[k] for i in IDS) for k in ('transactions', 'retries', 'timeouts',
                                                                       'lost_replies', 'corrupted_replies')}
        lost = [h.name for h in hw.health if h.state != 'ok']
    finally:
        hw.close()
        server.stop()
    return stats, counters, n[0], lost


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--seconds', type=float, default=4.0)
    ap.add_argument('--rate', type=float, default=200.0)
    ap.add_argument('--timeout', type=float, default=0.005)
    a = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)          # per-cycle read warnings would flood the output
    print(f'qbmove driver loop, {len(IDS)} devices on one pty, nominal {a.rate:g} Hz, reply timeout {a.timeout:g} s')
    for label, faults in (('no faults', Faults()),
                          ('5% dropped + 1%/byte corrupted', Faults(drop_prob=0.05, corrupt_prob=0.01))):
        stats, c, samples, lost = run(a.seconds, a.rate, a.timeout, faults)
        print(f'  {label:32s} achieved {stats["achieved_rate"]:7.1f} Hz  overruns {stats["overruns"]:5d}  '
              f'worst cycle {1e3 * stats["max_cycle_time"]:6.2f} ms  samples {samples}  '
              f'transactions {c["transactions"]}  retries {c["retries"]}  lost {c["lost_replies"]}  '
              f'corrupted {c["corrupted_replies"]}  timeouts {c["timeouts"]}  devices lost {lost or "none"}')


if __name__ == '__main__':
    main()
