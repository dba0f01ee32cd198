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
Real-time scheduling of a loop thread: ``SCHED_FIFO`` at a chosen priority, memory locked.

What ros2_control's controller_manager does with its ``thread_priority`` (realtime_tools'
``configure_sched_fifo``), for the threads of this package that keep a period: the drivers'
cycle threads and the controller's fast-path / trial thread (pure Python, no rclpy: the
hardware driver's logic uses it too).  :func:`make_realtime` is called by the loop thread
itself at its start; it asks the kernel for ``SCHED_FIFO`` ``priority`` for the calling thread
(Linux ``sched_setscheduler(0, ...)`` acts on the calling thread).  A thread at ``SCHED_FIFO``
runs as soon as it is runnable, ahead of every normal thread of the machine (batch jobs, a peer
process starting Python); the kernel's real-time throttling
(``/proc/sys/kernel/sched_rt_runtime_us``, 95 % by default) still leaves the other threads some
CPU if a loop ever spins.  Without the permission (no ``CAP_SYS_NICE`` and no ``rtprio`` limit:
``EPERM``) the thread keeps normal scheduling and the result says why, in one line for the log
and the diagnostics.

In CPython that alone is undone by what every thread of the process shares (measured in
sim_driver at 500 Hz, 2 cores, load 5-11, with only the loop at ``SCHED_FIFO``: loop periods of
7-15 ms):

* a full garbage collection (generation 2) holds the GIL 19-29 ms in whichever thread triggers
  it.  Once the priority is granted the heap is collected and frozen (:func:`freeze_heap`,
  ``gc.freeze()``, once per process): later collections scan only the objects made since;
* the GIL has no priority inheritance: a normal thread that holds it (the executor running
  Python code, the publisher thread building a message) and is preempted by other processes
  keeps the loop waiting until the fair scheduler runs it again.  The process's other threads
  therefore get ``SCHED_FIFO`` :data:`COMPANION_PRIORITY` = 1 (:func:`share_priority`): never
  preempted by normal work, and below every real-time thread.  That includes the middleware's
  threads, through which the commands and joint states reach the loop.  Threads they create
  later start at normal scheduling (``SCHED_RESET_ON_FORK``).  How long a thread may keep the
  GIL once another asks for it is the interpreter's switch interval, which the nodes lower to
  a small part of the period (:func:`soft_ilc_ros.nodes.ros_common.tighten_switch_interval`).

With ``lock`` the process's memory is also locked (``mlockall(MCL_CURRENT | MCL_FUTURE |
MCL_ONFAULT)`` through ctypes, once per process): no page of the loop is paged out and faulted
back in during a cycle.  ``MCL_ONFAULT`` locks pages as they are touched, so the middleware's
large reserved mappings (thread stacks, malloc arenas) are not committed up front; a kernel
without it (before 4.4) or a refused lock (``RLIMIT_MEMLOCK``) leaves the memory as it is and
is reported the same way.  Figures: bench/bench_peer_kill.py, bench/bench_dds_timing.py.
"""
from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
from dataclasses import dataclass
import errno
import gc
import os
import threading

#: Highest SCHED_FIFO priority on Linux.
PRIORITY_MAX = 99
#: SCHED_FIFO priority of the process's other threads while a loop thread is real time.
COMPANION_PRIORITY = 1
#: mlockall flags (linux/mman.h).
MCL_CURRENT, MCL_FUTURE, MCL_ONFAULT = 1, 2, 4

_MEMORY = {'done': False, 'locked': False, 'error': '', 'frozen': False}
_MEMORY_LOCK = threading.Lock()


@dataclass(frozen=True)
class RealtimeResult:
    """
    What :func:`make_realtime` obtained for one thread.

    Attributes
    ----------
    requested : int
        The priority asked for (0: normal scheduling asked).
    priority : int
        The ``SCHED_FIFO`` priority in effect (0: normal scheduling).
    thread : str
        Name of the thread.
    native_id : int
        Its kernel thread id (``/proc/<pid>/task/<native_id>``).
    memory_locked : bool
        Whether the process's memory is locked.
    companions : int
        How many other threads of the process were given :data:`COMPANION_PRIORITY`.
    error : str
        Why the request was not (fully) met; empty if it was.

    """

    requested: int
    priority: int
    thread: str
    native_id: int
    memory_locked: bool = False
    error: str = ''
    companions: int = 0

    @property
    def ok(self) -> bool:
        """Whether what was asked for is in effect."""
        return not self.error

    @property
    def policy(self) -> str:
        """``SCHED_FIFO`` or ``SCHED_OTHER``."""
        return 'SCHED_FIFO' if self.priority else 'SCHED_OTHER'

    def text(self) -> str:
        """One line for the log and the diagnostics."""
        if self.requested == 0:
            return f'{self.thread}: normal scheduling (realtime_priority 0)'
        if self.priority:
            mem = 'memory locked' if self.memory_locked else 'memory not locked'
            line = (f'{self.thread}: SCHED_FIFO priority {self.priority}, {mem}, '
                    f'{self.companions} other thread(s) at SCHED_FIFO {COMPANION_PRIORITY}')
            return f'{line} ({self.error})' if self.error else line
        return (f'{self.thread}: realtime_priority {self.requested} refused ({self.error}); '
                'normal scheduling')

    def as_dict(self) -> dict:
        """Plain values for reports (``~/timing``, diagnostics, replies)."""
        return {'realtime_priority': self.priority, 'realtime_requested': self.requested,
                'realtime_policy': self.policy, 'memory_locked': self.memory_locked,
                'realtime_companions': self.companions, 'realtime_error': self.error}


def _why(exc: OSError) -> str:
    code = errno.errorcode.get(exc.errno, str(exc.errno)) if exc.errno else ''
    text = exc.strerror or str(exc)
    if exc.errno == errno.EPERM:
        text += ': needs CAP_SYS_NICE or an rtprio limit (limits.conf: @realtime - rtprio 99)'
    return f'{code} {text}'.strip()


def lock_memory() -> tuple[bool, str]:
    """
    Lock the process's memory (once per process); return ``(locked, why not)``.

    ``mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT)``: present and future pages stay in
    memory once touched.
    """
    with _MEMORY_LOCK:
        if not _MEMORY['done']:
            _MEMORY['done'] = True
            try:
                libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
                ret = libc.mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT)
                err = ctypes.get_errno() if ret != 0 else 0
            except (OSError, AttributeError) as exc:
                ret, err = -1, 0
                _MEMORY['error'] = f'mlockall unavailable ({exc})'
            if ret == 0:
                _MEMORY['locked'] = True
            elif err:
                _MEMORY['error'] = f'mlockall: {_why(OSError(err, os.strerror(err)))}'
        return _MEMORY['locked'], _MEMORY['error']


def freeze_heap() -> bool:
    """
    Collect the garbage once, then move every object to the collector's permanent generation.

    Once per process (True the first time).  A full (generation 2) collection of a process
    with rclpy, numpy and the package loaded scans every container object and holds the GIL all
    the while: measured 19-25 ms in sim_driver, in whichever thread allocated last -- every
    thread of the process waits, a SCHED_FIFO loop too.  After ``gc.freeze()`` the collections
    scan only the objects made since (messages, samples), which reference counting frees anyway.
    """
    with _MEMORY_LOCK:
        if _MEMORY['frozen']:
            return False
        _MEMORY['frozen'] = True
    gc.collect()
    gc.freeze()
    return True


def _fifo(tid: int, priority: int) -> None:
    """SCHED_FIFO ``priority`` for thread ``tid``; threads it creates start at normal."""
    flag = getattr(os, 'SCHED_RESET_ON_FORK', 0)
    os.sched_setscheduler(tid, os.SCHED_FIFO | flag, os.sched_param(priority))


def process_threads() -> list[int]:
    """Return the kernel thread ids of this process (``/proc/self/task``)."""
    try:
        return sorted(int(t) for t in os.listdir('/proc/self/task'))
    except OSError:
        return [t.native_id for t in threading.enumerate() if t.native_id is not None]


def share_priority(threads=None, priority: int = COMPANION_PRIORITY) -> int:
    """
    Give the other threads of the process ``SCHED_FIFO`` ``priority``; return how many.

    The GIL has no priority inheritance: a real-time loop that wakes while a normal thread of
    its process holds the GIL waits until that thread runs again -- on a loaded machine, until
    the kernel's fair scheduler gives it the CPU back (measured: sim_driver loop periods of
    7-15 ms at 500 Hz with only the loop at SCHED_FIFO, load 5-11 on 2 cores).  At
    ``SCHED_FIFO`` 1 such a thread is never preempted by normal work while it holds the GIL,
    and every real-time thread still goes first.  The middleware's threads get it too: the
    commands a driver applies and the joint states the controller's fast path steps on come
    through them (measured: with only the Python threads raised, the controller's joint state
    -> command p99 was 13-15 ms at load 10-11 on 2 cores).  ``threads`` (threads or kernel
    thread ids; default: every other thread of the process, :func:`process_threads`) already
    above ``priority`` keep theirs; the threads they create start at normal scheduling
    (``SCHED_RESET_ON_FORK``), so a job thread started later does not inherit it.
    """
    me = threading.get_native_id()
    if threads is None:
        tids = process_threads()
    else:
        tids = [getattr(t, 'native_id', t) for t in threads]
    done = 0
    for tid in tids:
        if tid is None or tid == me:
            continue
        try:
            policy, prio = thread_policy(tid)
            if policy & ~getattr(os, 'SCHED_RESET_ON_FORK', 0) in (os.SCHED_FIFO, os.SCHED_RR) \
                    and prio >= priority:
                continue
            _fifo(tid, priority)
            done += 1
        except OSError:          # ended meanwhile, or not permitted
            continue
    return done


def make_realtime(priority: int, lock: bool = True, companions: bool = True) -> RealtimeResult:
    """
    Give the calling thread ``SCHED_FIFO`` ``priority`` (1..99); 0 leaves it as it is.

    Never raises for a refusal: the thread keeps normal scheduling and :attr:`RealtimeResult.
    error` says why (``EPERM``: no permission; no ``sched_setscheduler`` on this system).

    Parameters
    ----------
    priority : int
        0 (normal scheduling) or a ``SCHED_FIFO`` priority 1..99.
    lock : bool
        Also lock the process's memory (:func:`lock_memory`) and freeze the collector's heap
        (:func:`freeze_heap`, once per process) when the priority was granted.
    companions : bool
        Also give the process's other threads :data:`COMPANION_PRIORITY`
        (:func:`share_priority`) when the priority was granted.

    Raises
    ------
    ValueError
        ``priority`` outside 0..99 (the parameter's schema refuses it earlier).

    """
    priority = int(priority)
    if not 0 <= priority <= PRIORITY_MAX:
        raise ValueError(f'realtime_priority: must be in [0, {PRIORITY_MAX}], got {priority}')
    current = threading.current_thread()
    name, tid = current.name, threading.get_native_id()
    if priority == 0:
        return RealtimeResult(0, 0, name, tid)
    if not hasattr(os, 'sched_setscheduler'):
        return RealtimeResult(priority, 0, name, tid, error='no sched_setscheduler here')
    try:
        _fifo(0, priority)
    except OSError as exc:
        return RealtimeResult(priority, 0, name, tid, error=_why(exc))
    locked, why = lock_memory() if lock else (False, '')
    if lock:
        freeze_heap()
    companions = share_priority() if companions else 0
    return RealtimeResult(priority, priority, name, tid, memory_locked=locked, error=why,
                          companions=companions)


def thread_policy(native_id: int) -> tuple[int, int]:
    """``(policy, priority)`` of the kernel thread ``native_id`` (``os.SCHED_*``)."""
    return os.sched_getscheduler(native_id), os.sched_getparam(native_id).sched_priority


@contextlib.contextmanager
def realtime_section(priority: int, lock: bool = True):
    """
    Run the block with the calling thread at ``SCHED_FIFO`` ``priority``, then restore it.

    For a thread that keeps a period only for a while (the controller's trial thread steps the
    engine during a trial, then updates the learner at normal scheduling).  Yields the
    :class:`RealtimeResult`; the thread's previous policy and priority are restored on exit.
    """
    tid = threading.get_native_id()
    before = None
    if int(priority) and hasattr(os, 'sched_getscheduler'):
        before = thread_policy(tid)
    result = make_realtime(priority, lock=lock)
    try:
        yield result
    finally:
        if before is not None and result.priority:
            try:
                os.sched_setscheduler(0, before[0], os.sched_param(before[1]))
            except OSError:
                pass
