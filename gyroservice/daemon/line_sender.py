"""The thread that sends the line outputs faster than the poll task (TSS1 at 100 Hz, NMEA 0183
over UDP / TCP at 50 Hz).

One thread for all of them sleeps (``time.sleep``) to the earliest due time and polls every
output due then: on this machine a thread's wake-up costs a fraction of an asyncio loop's
(docs/guide/outputs.md, "Cost"), and the event loop, the input's reads and the slower outputs
no longer wake at the line rate. The records go out on the writer's own drift-free schedule,
each at its due time (late by the thread's wake-up, not by the loop's work).

The outputs handed here are polled only from this thread; everything else that touches them
(their ``update``, ``reopen``, ``close``, the alerts their ``extra`` sentences read) runs
under :attr:`LineSender.lock`, which the thread holds for each round. A writer's
``poll`` never waits for a reader (non-blocking sockets; a serial port's write is bounded by
its write timeout). What the thread raises (a bug) is kept in :attr:`LineSender.error` for
the poll task to raise.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager
from typing import Any

log = logging.getLogger("gyroservice.daemon")

_EPS_S = 1e-4  # s: a wake-up a hair early for a due time still sends


def line_period_s(out: Any) -> float | None:
    """The period of a line output that may be polled from a thread (its ``line_period_s``),
    None for any other output."""
    period = getattr(out, "line_period_s", None)
    return period if isinstance(period, int | float) else None


class LineSender:
    """Polls ``outputs`` at their due times from one thread (``clock``: the loop's time, s),
    each round under :attr:`lock`; at most ``max_sleep_s`` between two rounds (a stop is
    seen within that)."""

    def __init__(
        self,
        outputs: Sequence[Any],
        lock: AbstractContextManager[Any],
        clock: Callable[[], float] = time.monotonic,
        max_sleep_s: float = 0.05,
    ) -> None:
        self.outputs = tuple(outputs)
        self.lock = lock
        self._clock = clock
        self._max_sleep_s = max_sleep_s
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None
        self.rounds = 0

    def start(self) -> None:
        """Start the thread (once)."""
        if self._thread is None and self.outputs:
            self._thread = threading.Thread(target=self._run, name="gyroservice-lines", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Stop the thread and wait for it (at most one sleep and one round)."""
        self._stopping.set()
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join()

    def _round(self) -> float:
        """Poll every output due now; the seconds to sleep to the next due time."""
        with self.lock:
            now = self._clock()
            earliest = now + self._max_sleep_s
            for out in self.outputs:
                due = out.next_due_s()
                if due is None or due <= now + _EPS_S:
                    out.poll(now)
                    due = out.next_due_s()
                if due is not None:
                    earliest = min(earliest, due)
            self.rounds += 1
        return earliest - self._clock()

    def _run(self) -> None:
        stopping = self._stopping
        try:
            while not stopping.is_set():
                delay_s = self._round()
                if delay_s > 0:
                    time.sleep(delay_s)
        except BaseException as exc:  # a bug in an output: the poll task raises it
            self.error = exc
            log.debug("line sender stopped by %r", exc)


__all__ = ["LineSender", "line_period_s"]
