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
The controller's fast path: joint states served by an EventsExecutor, side work off the hot path.

``executor: events`` (controller parameter) moves the ``joint_states`` subscription of a
:class:`~soft_ilc_ros.nodes.controller_node.ControllerNode` onto a second, internal rclpy node
``<node name>_loop`` in the same namespace, spun by ``rclpy.experimental.EventsExecutor`` (the
C++ events executor of rclpy 7.1) in a thread of its own (:class:`FastPath`), together with the
main node's ``/clock`` subscription (``use_sim_time``: states and clock in order).  The services,
parameters, timers and the other subscriptions stay on the main node and its
SingleThreadedExecutor, whose coroutine services the EventsExecutor cannot run.  The subscription
is made on the topic name the MAIN node resolves (its remappings and namespace apply), and the
internal node ignores the process's global ROS arguments, so ``-r __node:=controller_j2`` renames
the main node only.

On that path the joint_states callback steps the trial engine and publishes the command; what is
not needed by the driver (``~/reference``, ``~/feedforward``, ``~/feedback`` and the bag
records) is handed to :class:`SideWork`, a FIFO drained by a thread of its own that publishes
with :func:`~soft_ilc_ros.nodes.ros_common.publish_releasing_gil` (a blocked DataWriter there
cannot stop the hot path).  Nothing is dropped: :meth:`SideWork.flush` waits until everything
queued is done (the node calls it before it closes a trial's bag).

Real-time priority: the owner's ``realtime_priority`` parameter (0 = normal scheduling, the
default) gives the fast-path thread ``SCHED_FIFO`` at that priority and locks the process's
memory (:func:`soft_ilc_ros.realtime.make_realtime`; needs CAP_SYS_NICE, e.g. root: otherwise one
warning and normal scheduling).  ``SOFT_ILC_RT_PRIORITY=N`` in the environment, the former
opt-in, still applies when the parameter is 0.
"""
from __future__ import annotations

from collections import deque
import os
import threading
from typing import Callable

from rclpy.node import Node
from rclpy.parameter import Parameter
from soft_ilc_ros.nodes.ros_common import publish_releasing_gil
from soft_ilc_ros.realtime import make_realtime, PRIORITY_MAX, RealtimeResult

#: Suffix of the internal node's name.
LOOP_NODE_SUFFIX = '_loop'
#: Environment variable of the SCHED_FIFO priority of the fast-path thread when the owner's
#: ``realtime_priority`` is 0 (the former opt-in).
RT_PRIORITY_ENV = 'SOFT_ILC_RT_PRIORITY'
#: Longest wait of one spin of the fast-path executor (s): how soon close() is seen.
SPIN_TIMEOUT = 0.1


def env_priority() -> int:
    """Return :data:`RT_PRIORITY_ENV` as a priority 0..99 (unset, empty, not such an int: 0)."""
    text = os.environ.get(RT_PRIORITY_ENV, '').strip()
    try:
        priority = int(text) if text else 0
    except ValueError:
        return 0
    return priority if 0 <= priority <= PRIORITY_MAX else 0


def owner_priority(owner: Node) -> int:
    """Return the owner's ``realtime_priority`` parameter, else :func:`env_priority`."""
    value = 0
    if owner.has_parameter('realtime_priority'):
        value = int(owner.get_parameter('realtime_priority').value or 0)
    return value or env_priority()


class SideWork:
    """
    Run queued jobs in order in a thread of its own; the caller never waits.

    Parameters
    ----------
    name : str
        Thread name.
    on_error : callable, optional
        ``on_error(exc)`` when a job raised (the thread goes on with the next one).

    """

    def __init__(self, name: str = 'side-work',
                 on_error: Callable[[BaseException], None] | None = None):
        self._jobs: deque = deque()
        self._cond = threading.Condition(threading.Lock())
        self._pending = 0
        self._stop = False
        self._on_error = on_error
        self.errors = 0
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, job: Callable[[], None]) -> None:
        """Queue ``job()`` (runs after every job queued before it)."""
        with self._cond:
            self._jobs.append(job)
            self._pending += 1
            self._cond.notify_all()

    def flush(self, timeout: float = 5.0) -> bool:
        """Wait until every job queued so far has run; False after ``timeout`` s."""
        with self._cond:
            return self._cond.wait_for(lambda: self._pending == 0 or self._stop, timeout)

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._jobs and not self._stop:
                    self._cond.wait()
                if self._stop:
                    return
                job = self._jobs.popleft()
            try:
                job()
            except Exception as exc:  # noqa: BLE001 - counted and reported, the thread goes on
                self.errors += 1
                if self._on_error is not None:
                    self._on_error(exc)
            with self._cond:
                self._pending -= 1
                self._cond.notify_all()

    def close(self, timeout: float = 2.0) -> None:
        """Run what is queued (at most ``timeout`` s), then stop the thread."""
        self.flush(timeout)
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)


class FastPath:
    """
    A subscription served by an EventsExecutor on an internal node, in a thread of its own.

    Parameters
    ----------
    owner : rclpy.node.Node
        The main node: its context, namespace and name (``<name>_loop``) are used.
    msg_type : type
        Message type of the subscription.
    topic : str
        Fully qualified topic name (resolved by ``owner``, so its remappings apply).
    callback : callable
        ``callback(msg)``, called in the fast-path thread.
    qos : rclpy.qos.QoSProfile
        QoS of the subscription.
    executor_factory : callable, optional
        ``executor_factory(context=...)``; default ``rclpy.experimental.EventsExecutor``.
    thread_name : str
        Name of the fast-path thread.
    raw : bool
        Hand the callback the serialized bytes (rclpy builds no message).

    """

    def __init__(self, owner: Node, msg_type, topic: str, callback, qos,
                 executor_factory=None, thread_name: str = 'ilc-fast-path', raw: bool = False):
        if executor_factory is None:
            from rclpy.experimental import EventsExecutor as executor_factory
        sim_time = owner.get_parameter('use_sim_time').value
        self.node = Node(owner.get_name() + LOOP_NODE_SUFFIX, namespace=owner.get_namespace(),
                         context=owner.context, use_global_arguments=False,
                         start_parameter_services=False, enable_rosout=False,
                         parameter_overrides=[Parameter('use_sim_time', value=bool(sim_time))])
        self._move_clock(owner)
        self.node.create_subscription(msg_type, topic, callback, qos, raw=raw)
        self.executor = executor_factory(context=owner.context)
        self.executor.add_node(self.node)
        self._priority = owner_priority(owner)
        self._log = owner.get_logger()
        #: what the priority request obtained (set by the fast-path thread at its start)
        self.realtime: RealtimeResult | None = None
        self._started = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name=thread_name, daemon=True)
        self._thread.start()
        self._started.wait(2.0)

    @property
    def rt_priority(self) -> int:
        """Return the SCHED_FIFO priority of the fast-path thread (0: normal scheduling)."""
        return self.realtime.priority if self.realtime is not None else 0

    def _move_clock(self, owner: Node) -> None:
        """
        Let the fast-path thread also update the owner's ROS clock from ``/clock``.

        With ``use_sim_time`` the joint states are stamped on ``/clock``; served by another
        executor than the clock, a state could be handled before the ``/clock`` message that
        precedes it.  The owner's TimeSource is moved onto the internal node (its ``/clock``
        subscription with it), so both are handled in order in one thread; setting
        ``use_sim_time`` on the owner still switches it.
        """
        source = getattr(owner, '_time_source', None)     # rclpy has no public accessor
        if source is None:
            return
        active = source.ros_time_is_active
        source.attach_node(self.node)                     # drops the owner's /clock subscription
        source.ros_time_is_active = False                 # re-subscribe on the internal node
        source.ros_time_is_active = active

    def _spin(self) -> None:
        # spin_once in a loop: EventsExecutor.spin() outside the main thread delivers nothing and
        # its shutdown() never returns (measured with rclpy 7.1)
        self.realtime = rt = make_realtime(self._priority)
        self._started.set()
        if rt.requested:
            (self._log.info if rt.ok else self._log.warning)(rt.text())
        try:
            while not self._stop.is_set() and self.node.context.ok():
                self.executor.spin_once(timeout_sec=SPIN_TIMEOUT)
        except Exception:  # noqa: BLE001 - the context was shut down (Ctrl-C / SIGTERM)
            if self.node.context.ok() and not self._stop.is_set():
                raise
        finally:
            self.executor.shutdown()

    def close(self, timeout: float = 2.0) -> None:
        """Stop the executor thread and destroy the internal node."""
        if self._stop.is_set():
            return
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)
        self.node.destroy_node()


def publish_off_loop(publisher, msg) -> None:
    """Publish ``msg`` from :class:`SideWork` (the GIL is released while DDS sends)."""
    publish_releasing_gil(publisher, msg)
