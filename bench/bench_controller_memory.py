"""Resident memory of the controller node over many iterations of a 20 s, 3-joint task.

What is measured: one in-process ``ControllerNode`` (3 joints, paper Experiment 2 cosine, 20 s at
``--rate`` Hz, recording on, storage in a temp dir) runs ``--iterations`` trials through its real
code paths -- ``execute_trial`` (OnlineController law, publishing command/reference/feedforward/
feedback, stamped-state buffer, interpolation onto the grid, ``finish_trial``, iteration summary,
MCAP bag via the background recorder) followed by ``execute_update`` (learner update + atomic
store).  Instead of waiting for real time, each control tick is paced by feeding one synthetic
stamped JointState (q = qhat + small error) into the node's own ``joint_states`` callback, so a
20 s trial takes well under a second.  No homing (it adds nothing to memory).  RSS (psutil) is
printed after iteration 1 and at the end; the goal is growth <= 10 % and RSS < 300 MB.

Run: ``.venv/bin/python bench/bench_controller_memory.py [--iterations 100] [--rate 200]`` (default 25)
"""
import argparse
import os
import sys
import tempfile
import time

import numpy as np
import psutil

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(90 + os.getpid() % 10))

import rclpy  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from soft_ilc_ros.nodes.controller_node import ControllerNode  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--iterations', type=int, default=25,
                    help='trials (default 25, ~1 min; the acceptance figure uses 100)')
    ap.add_argument('--rate', type=float, default=200.0)
    args = ap.parse_args()
    storage = tempfile.mkdtemp(prefix='bench_ctrl_mem_')
    rclpy.init()
    devices = ['qbmove1', 'qbmove2', 'qbmove3']
    params = {'joints': devices, 'trajectory.type': 'paper_exp2', 'trajectory.duration': 20.0,
              'stiffness.type': 'constant', 'stiffness.value': [0.0], 'control_rate': args.rate,
              'storage_dir': storage, 'record': True, 'state_timeout': 5.0, 'abort_error': 5.0,
              'max_iterations': args.iterations + 1}
    node = ControllerNode(parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    ref = node.reference
    names = [f'{d}_shaft_joint' for d in devices] + [f'{d}_motor_{m}_joint' for d in devices for m in (1, 2)]
    rng = np.random.default_rng(0)
    proc = psutil.Process()

    def feed(idx, t_stamp):
        msg = JointState()
        msg.header.stamp.sec = int(t_stamp)
        msg.header.stamp.nanosec = int((t_stamp - int(t_stamp)) * 1e9)
        msg.name = names
        q = ref.q[idx] + 0.01 * np.sin(ref.t[idx]) + 1e-4 * rng.standard_normal(3)
        msg.position = list(q) + [0.0] * 6
        msg.velocity = [0.0] * 9
        node._on_joint_states(msg)

    feed(0, node._now())                           # a fresh state for the start of the trial
    rss, times = [], []
    for i in range(args.iterations):
        t0 = time.perf_counter()
        summary = node.execute_trial(pace=feed, home=False)
        if summary['aborted']:
            sys.exit(f'trial {summary["k"]} aborted: {summary["reason"]}')
        node.execute_update()
        times.append(time.perf_counter() - t0)
        rss.append(proc.memory_info().rss / 2**20)
        if i == 0 or (i + 1) % 10 == 0:
            print(f'iteration {summary["k"]:4d}: E = {summary["E"]:.5f} rad, RSS = {rss[-1]:7.1f} MB, '
                  f'{times[-1]:.2f} s per iteration', flush=True)
    node.destroy_node()
    rclpy.shutdown()
    growth = (rss[-1] - rss[0]) / rss[0] * 100.0
    n = len(ref.t)
    print(f'task: 3 joints, {ref.t[-1]:g} s at {args.rate:g} Hz ({n} samples), {args.iterations} iterations, '
          f'bags + store in {storage}')
    print(f'RSS after iteration 1: {rss[0]:.1f} MB; after iteration {args.iterations}: {rss[-1]:.1f} MB; '
          f'max {max(rss):.1f} MB; growth {growth:+.1f} % (goal <= 10 %, < 300 MB)')
    print(f'mean wall time per iteration (trial paced by synthetic states + update + bag): '
          f'{np.mean(times):.2f} s')


if __name__ == '__main__':
    main()
