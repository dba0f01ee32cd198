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
Resident memory of the controller node over many iterations of a 20 s, 3-joint task.

What is measured: one in-process ``ControllerNode`` (3 joints, paper Experiment 2 cosine, 20 s at
``--rate`` Hz, recording on, storage in a temp dir) runs ``--iterations`` trials through its real
code paths -- ``execute_trial`` (the trial engine, publishing command/reference/feedforward/
feedback, interpolation onto the grid, the applied-r reconstruction, ``finish_trial``, iteration
summary, MCAP bag via the background recorder) followed by ``execute_update`` (learner update +
atomic store).  Instead of waiting for real time, a feeder thread hands the node's own
``joint_states`` callback one synthetic stamped JointState per grid sample (q = qhat + small
error, stamps on the grid ahead of the clock) as soon as the trial thread has processed the
previous one, so a 20 s trial takes a few seconds.  ``homing_time`` is 0 (homing adds nothing
to memory).  RSS (psutil) is printed after iteration 1 and at the end; the goal is growth
<= 10 % and RSS < 300 MB.

Run: ``.venv/bin/python bench/bench_controller_memory.py [--iterations 100] [--rate 200]``
(default 25 iterations)
"""
import argparse
import os
import sys
import tempfile
import threading
import time

import numpy as np
import psutil

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(90 + os.getpid() % 10))

import rclpy  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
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
              'homing_time': 0.0, 'settle_time': 0.1, 'max_iterations': args.iterations + 1}
    node = ControllerNode(parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    ref, engine, dt = node.reference, node.engine, node.dt
    names = ([f'{d}_shaft_joint' for d in devices]
             + [f'{d}_motor_{m}_joint' for d in devices for m in (1, 2)])
    rng = np.random.default_rng(0)
    proc = psutil.Process()
    t_stamp = [node._now() + 1.0]

    def feed(idx):
        t_stamp[0] += dt
        msg = JointState()
        msg.header.stamp.sec = int(t_stamp[0])
        msg.header.stamp.nanosec = int((t_stamp[0] - int(t_stamp[0])) * 1e9)
        msg.name = names
        idx = min(max(idx, 0), len(ref.t) - 1)
        q = ref.q[idx] + 0.01 * np.sin(ref.t[idx]) + 1e-4 * rng.standard_normal(3)
        msg.position = list(q) + [0.0] * 6
        msg.velocity = [0.0] * 9
        node._on_joint_states(serialize_message(msg))    # the raw subscription's bytes

    def feeder(stop):
        """One state per grid sample, each once the trial thread took the previous one."""
        while not stop.is_set():
            if not engine.running or engine.done:
                time.sleep(1e-3)
                continue
            n = engine.next_idx
            feed(n)
            deadline = time.monotonic() + 5.0
            while engine.running and not engine.done and engine.next_idx == n \
                    and time.monotonic() < deadline:
                time.sleep(2e-5)

    feed(0)                                        # a fresh state for the start of the trial
    stop = threading.Event()
    thread = threading.Thread(target=feeder, args=(stop,), daemon=True)
    thread.start()
    rss, times = [], []
    for i in range(args.iterations):
        t0 = time.perf_counter()
        summary = node.execute_trial()
        if summary['aborted']:
            sys.exit(f'trial {summary["k"]} aborted: {summary["reason"]}')
        node.execute_update()
        times.append(time.perf_counter() - t0)
        rss.append(proc.memory_info().rss / 2**20)
        if i == 0 or (i + 1) % 10 == 0:
            print(f'iteration {summary["k"]:4d}: E = {summary["E"]:.5f} rad, '
                  f'RSS = {rss[-1]:7.1f} MB, '
                  f'{times[-1]:.2f} s per iteration', flush=True)
    stop.set()
    thread.join(2.0)
    node.destroy_node()
    rclpy.shutdown()
    growth = (rss[-1] - rss[0]) / rss[0] * 100.0
    n = len(ref.t)
    print(f'task: 3 joints, {ref.t[-1]:g} s at {args.rate:g} Hz ({n} samples), '
          f'{args.iterations} iterations, '
          f'bags + store in {storage}')
    print(f'RSS after iteration 1: {rss[0]:.1f} MB; '
          f'after iteration {args.iterations}: {rss[-1]:.1f} MB; '
          f'max {max(rss):.1f} MB; growth {growth:+.1f} % (goal <= 10 %, < 300 MB)')
    print(f'mean wall time per iteration (trial fed synthetic states + update + bag): '
          f'{np.mean(times):.2f} s')


if __name__ == '__main__':
    main()
