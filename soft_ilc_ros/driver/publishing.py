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
Publishing off the control loop: a one-slot "latest" mailbox drained by a publisher thread.

A driver's loop hands each cycle's sample to :meth:`LatestPublisher.offer`, which only swaps a
reference under a lock held for a few instructions and never waits: the loop cannot be held up by
the middleware (a reliable writer waiting for a reader, a transport health check, a slow
serializer).  The publisher thread takes the newest item and calls ``publish(item)``; an item not
yet taken when the next one arrives is replaced (the newest measurement is what a subscriber
wants) and counted in ``dropped``.  Every figure a node reports about it is in
:meth:`LatestPublisher.stats`.

``publish`` runs in the publisher thread only, so building the message may be done there too
(``offer`` takes any object).  An exception raised by ``publish`` is counted (``errors``) and
passed to ``on_error``; the thread goes on with the next item.  In CPython the loop is only safe
from a blocking ``publish`` if that releases the GIL while it waits (rclpy's ``publish()`` does
not; the drivers use :func:`soft_ilc_ros.nodes.ros_common.publish_releasing_gil`).
"""
from __future__ import annotations

import threading
import time
from typing import Any, Callable


class LatestPublisher:
    """
    Publish the newest offered item from a thread of its own; never block the caller.

    Parameters
    ----------
    publish : callable
        ``publish(item)``, called in the publisher thread.
    name : str
        Thread name.
    on_error : callable, optional
        ``on_error(exc)``, called in the publisher thread when ``publish`` raised.
    clock : callable
        Monotonic clock [s] for the publish durations.

    """

    def __init__(self, publish: Callable[[Any], None], name: str = 'publisher',
                 on_error: Callable[[BaseException], None] | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self._publish = publish
        self._on_error = on_error
        self._clock = clock
        self._cond = threading.Condition(threading.Lock())
        self._item = None
        self._full = False
        self._stop = False
        self._done = 0                           # number (offered) of the last item handled
        self.offered = 0
        self.published = 0
        self.dropped = 0
        self.errors = 0
        self.max_publish_time = 0.0
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def offer(self, item: Any, handoff: float = 0.0) -> bool:
        """
        Leave ``item`` for the publisher thread; False if it replaced an untaken item.

        ``handoff`` > 0: then wait until the publisher thread has published it (or failed
        to), at most ``handoff`` seconds.  The caller waits without the GIL, so the publisher
        thread runs at once instead of sharing the GIL with the caller's next Python code (in
        CPython the two would take turns, and the sample would go out only after both); the
        wait is bounded, so a publisher thread stuck in a send still cannot hold the caller up
        longer than that.
        """
        with self._cond:
            replaced = self._full
            self._item, self._full = item, True
            self.offered += 1
            seq = self.offered
            if replaced:
                self.dropped += 1
            self._cond.notify_all()
            if handoff > 0.0 and not self._stop:
                self._cond.wait_for(lambda: self._done >= seq or self._stop, handoff)
        return not replaced

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._full and not self._stop:
                    self._cond.wait()
                if self._stop:
                    return
                item, self._item, self._full = self._item, None, False
                seq = self.offered
            t0 = self._clock()
            try:
                self._publish(item)
            except Exception as exc:  # noqa: BLE001 - counted and reported, the thread goes on
                with self._cond:
                    self.errors += 1
                if self._on_error is not None:
                    self._on_error(exc)
            else:
                with self._cond:
                    self.published += 1
            dt = self._clock() - t0
            with self._cond:
                self.max_publish_time = max(self.max_publish_time, dt)
                self._done = seq
                self._cond.notify_all()          # an offer(handoff=...) waiting for it

    def stats(self) -> dict:
        """Counters since the start: offered, published, dropped, errors, max_publish_time [s]."""
        with self._cond:
            return {'offered': self.offered, 'published': self.published,
                    'dropped': self.dropped, 'errors': self.errors,
                    'max_publish_time': self.max_publish_time}

    @property
    def alive(self) -> bool:
        """Whether the publisher thread runs."""
        return self._thread.is_alive()

    def close(self, timeout: float = 1.0) -> None:
        """Stop the thread (an item not yet taken is discarded); wait at most ``timeout`` s."""
        with self._cond:
            self._stop = True
            self._item, self._full = None, False
            self._cond.notify()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)
