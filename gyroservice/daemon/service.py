"""The gyroservice daemon: input -> driver -> stationarity -> aligner -> publishers.

Two layers:

* :class:`Pipeline` is synchronous and owns the signal processing state (driver,
  stationarity monitor, aligner, state machine, counters). It is driven by data:
  every duration is counted in samples at ``rate_hz``, never on the wall clock.
  ``replay`` drives it directly from a file; the daemon drives it from the input task.
* :class:`GyroService` is the asyncio daemon around it: the input task (serial /
  CAN / file transports with reconnect + exponential backoff), the publisher poll
  task (20 Hz, loop time), the status socket, sd_notify READY/STATUS/WATCHDOG and
  clean shutdown on SIGTERM/SIGINT.

State machine (``AlignmentState`` names, as sent in the status PGN)::

    WAITING_STATIONARY --first stationary window--> ALIGNING --duration_s of
    stationary data--> ALIGNED ; any motion event --> MOTION --next stationary
    window--> ALIGNING ; input lost --> WAITING_STATIONARY (everything restarts)

Samples reach the aligner only once the stationarity monitor has judged the
window they belong to stationary (the pipeline holds at most one window back),
so motion never leaks into an alignment. Once ALIGNED the aligner keeps
accumulating (its state is running sums: refining, no memory growth) and the
published solution is recomputed every ``REFINE_EVERY_S`` of data; with
``alignment.realign_interval_s`` set, the aligner is restarted after that much
data while the previous heading stays published until the new window completes.
"""

from __future__ import annotations

import asyncio
import logging
import os
import signal
import threading
import time
from typing import Any

from .pipeline import ALIGNED, ALIGNING, FAULT, MOTION, WAITING, Pipeline  # noqa: F401  (re-exported)
from .transports import EndOfInput, InputLost

log = logging.getLogger("gyroservice.daemon")

POLL_PERIOD_S = 0.05  # publisher poll task, 20 Hz
# A live input that falls silent this long restarts the alignment: the unit may have
# been moved while nothing was seen, and sequence counters (7 bits on a KVH 1750 in
# Format A) cannot tell how long a longer gap was.
INPUT_SILENCE_RESTART_S = 2.0


class _RateMeter:
    """Input rate, samples per wall-clock second, over the last completed interval; before
    the first one completes, over the part seen so far (None before any sample)."""

    def __init__(self, interval_s: float = 1.0) -> None:
        self.interval_s = interval_s
        self._rate_hz: float | None = None
        self._t0: float | None = None
        self._t_last = 0.0
        self._n = 0

    @property
    def rate_hz(self) -> float | None:
        if self._rate_hz is not None:
            return self._rate_hz
        if self._t0 is not None and self._t_last > self._t0:
            return self._n / (self._t_last - self._t0)
        return None

    def add(self, n: int, now: float) -> None:
        if self._t0 is None:  # the first read opens the interval (it may hold a backlog)
            self._t0 = now
            return
        self._n += n
        self._t_last = now
        self.tick(now)

    def tick(self, now: float) -> None:
        if self._t0 is None:
            return
        dt = now - self._t0
        if dt >= self.interval_s:
            self._rate_hz = self._n / dt
            self._t0, self._n = now, 0


# ---------------------------------------------------------------- transports glue
def open_transport(cfg):
    from .transports import open_input

    return open_input(cfg)


class GyroService:
    """The asyncio daemon. ``await service.run()`` returns the exit code (0 on SIGTERM).

    ``publisher`` / ``writer0183`` may be injected (tests); by default they are built
    from ``cfg.output``. ``stop_on_eof``: a file transport ends the service at EOF.
    """

    def __init__(self, cfg, *, publisher=None, writer0183=None, stop_on_eof: bool = False,
                 install_signals: bool = True, status_socket: str | None | bool = True) -> None:
        self.cfg = cfg
        self.pipeline = Pipeline(cfg, on_state=self._state_changed)
        self._publisher = publisher
        self._writer0183 = writer0183
        self.stop_on_eof = stop_on_eof
        self.install_signals = install_signals
        if status_socket is True:
            self.status_path = cfg.status.socket
        else:
            self.status_path = status_socket or None
        self.rate = _RateMeter()
        self.reconnects = 0
        self.connected = False
        self.input_error: str | None = None
        self.started_monotonic = time.monotonic()
        self._stop: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._transport = None
        self._status_server = None
        self._stop_thread = threading.Event()

    # ---------------------------------------------------------------- outputs
    def _make_outputs(self) -> None:
        out = self.cfg.output
        if self._publisher is None and out.nmea2000.enabled:
            from ..output import Nmea2000Publisher
            from ..output.n2k_management import ProductInfo
            from ..output.publisher import name_from_config

            n = out.nmea2000
            # 126996: the IMU behind the heading is what a chartplotter's device list should show
            product = ProductInfo(model_version=f"{self.cfg.sensor_profile.name} ({self.cfg.input.driver})")
            self._publisher = Nmea2000Publisher(
                n.channel, n.interface, n.bitrate, source_address=n.source_address,
                name=name_from_config(n), priorities=n.priorities.model_dump(), log=n.log, product=product)
        if self._writer0183 is None and out.nmea0183.enabled:
            from ..output import Nmea0183Writer

            o = out.nmea0183
            self._writer0183 = Nmea0183Writer(o.url, o.baudrate, rate_hz=o.rate_hz, talker=o.talker)

    @property
    def publisher(self):
        return self._publisher

    # ---------------------------------------------------------------- status
    def status_dict(self) -> dict[str, Any]:
        p = self.pipeline
        sol = p.solution if p.state == ALIGNED else None
        return {
            "state": p.state,
            "state_reason": p.state_reason,
            "progress": round(p.progress, 1),
            "input_rate_hz": None if self.rate.rate_hz is None else round(self.rate.rate_hz, 2),
            "nominal_rate_hz": p.rate_hz,
            "samples": p.samples_in,
            "aligned_samples": p.aligned_samples,
            "needed_samples": p.needed_samples,
            "rejects": p.rejects(),
            "frames_ok": int(p.driver.stats.frames_ok),
            "bytes_skipped": int(p.driver.stats.bytes_skipped),
            "gaps": int(p.driver.stats.gaps),
            "heading_deg": None if sol is None else sol.heading_deg,
            "heading_sigma_deg": None if sol is None else sol.heading_sigma_deg,
            "roll_deg": None if sol is None else sol.roll_deg,
            "pitch_deg": None if sol is None else sol.pitch_deg,
            "motion_events": p.motion_events,
            "last_motion_reason": p.last_motion_reason,
            "restarts": getattr(p, "restarts", 0),
            "last_restart_reason": getattr(p, "last_restart_reason", None),
            "connected": self.connected,
            "input_error": self.input_error,
            "reconnects": self.reconnects,
            "uptime_s": round(time.monotonic() - self.started_monotonic, 3),
            "pid": os.getpid(),
        }

    def _state_changed(self, state: str, reason: str) -> None:
        from . import notify

        notify.status(self._status_line())

    def _status_line(self) -> str:
        p = self.pipeline
        if p.state == ALIGNED and p.solution is not None:
            return f"aligned: heading {p.solution.heading_deg:.2f} deg (1 sigma {p.solution.heading_sigma_deg:.2f})"
        if p.state == ALIGNING:
            return f"aligning: {p.aligned_samples / p.rate_hz:.0f} s of {p.needed_samples / p.rate_hz:.0f} s"
        if p.state == MOTION:
            return f"motion: {p.last_motion_reason}"
        return f"waiting: {p.state_reason}"

    # ---------------------------------------------------------------- lifecycle
    def request_stop(self) -> None:
        """Thread-safe: ask the service to stop."""
        self._stop_thread.set()
        if self._loop is not None and self._stop is not None and not self._loop.is_closed():
            try:
                self._loop.call_soon_threadsafe(self._stop.set)
            except RuntimeError:  # the loop closed in between: it has stopped already
                pass

    async def run(self) -> int:
        from . import notify

        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        if self._stop_thread.is_set():
            self._stop.set()
        if self.install_signals:
            for sig in (signal.SIGTERM, signal.SIGINT):
                try:
                    self._loop.add_signal_handler(sig, self._on_signal, sig)
                except (NotImplementedError, RuntimeError, ValueError):  # pragma: no cover
                    pass
        from ..config import heading_floor_warning

        warn = heading_floor_warning(self.cfg)
        if warn:
            log.warning(warn)
        self._make_outputs()
        if self.status_path:
            from .status import start_status_server

            try:
                self._status_server = await start_status_server(self.status_path, self.status_dict)
            except OSError as exc:
                log.error("cannot open status socket %s: %s", self.status_path, exc)
        tasks = [asyncio.create_task(self._input_task(), name="input"),
                 asyncio.create_task(self._poll_task(), name="poll")]
        wd = notify.watchdog_interval_s()
        if wd:
            tasks.append(asyncio.create_task(self._watchdog_task(wd), name="watchdog"))
        notify.ready(self._status_line())
        log.info("started", extra={"event": "start", "driver": self.cfg.input.driver,
                                   "transport": self.cfg.input.transport, "url": self.cfg.input.url})
        code = 0
        try:
            await self._stop.wait()
        finally:
            notify.stopping("stopping")
            log.info("stopping")
            self._stop_thread.set()
            for t in tasks:
                t.cancel()
            done = await asyncio.wait(tasks, timeout=1.0)
            for t in done[0]:
                if not t.cancelled() and t.exception() is not None:
                    log.error("task %s failed: %r", t.get_name(), t.exception())
            self._close()
            if self.install_signals:
                for sig in (signal.SIGTERM, signal.SIGINT):
                    try:
                        self._loop.remove_signal_handler(sig)
                    except Exception:  # pragma: no cover
                        pass
        return code

    def _on_signal(self, sig) -> None:
        log.info("signal %s received", signal.Signals(sig).name)
        self._stop.set()

    def _close(self) -> None:
        if self._status_server is not None:
            self._status_server.close()
            try:
                if self.status_path and os.path.exists(self.status_path):
                    os.unlink(self.status_path)
            except OSError:
                pass
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        for out in (self._publisher, self._writer0183):
            if out is not None:
                try:
                    out.close()
                except Exception as exc:  # pragma: no cover
                    log.warning("closing output: %s", exc)

    # ---------------------------------------------------------------- tasks
    async def _poll_task(self) -> None:
        from ..output.publisher import poll_delay_s

        loop = asyncio.get_running_loop()
        pub_fail_since: float | None = None
        backoff = self.cfg.input.reconnect_initial_s
        while True:
            now = loop.time()
            self.rate.tick(now)
            if self._publisher is not None:
                try:
                    self._publisher.poll(now)
                except Exception as exc:  # never crash on an output
                    log.warning("NMEA 2000 poll: %s", exc)
                if getattr(self._publisher, "in_failure", False):
                    if pub_fail_since is None:
                        pub_fail_since = now
                    elif now - pub_fail_since >= backoff:
                        log.info("reopening NMEA 2000 bus")
                        try:
                            ok = self._publisher.reopen()
                        except Exception as exc:
                            log.warning("NMEA 2000 reopen: %s", exc)
                            ok = False
                        pub_fail_since = now
                        backoff = self.cfg.input.reconnect_initial_s if ok else min(
                            backoff * 2, self.cfg.input.reconnect_max_s)
                else:
                    pub_fail_since = None
            if self._writer0183 is not None:
                try:
                    self._writer0183.poll(now)
                except Exception as exc:
                    log.warning("NMEA 0183 poll: %s", exc)
            # sleep to the next due send (the 100 ms grid), at most one poll period
            await asyncio.sleep(poll_delay_s((self._publisher, self._writer0183), loop.time(), POLL_PERIOD_S))

    async def _watchdog_task(self, period_s: float) -> None:
        from . import notify

        while True:
            notify.watchdog()
            await asyncio.sleep(period_s)

    def _deliver(self) -> None:
        p = self.pipeline
        if self._publisher is not None:
            p.publish_to(self._publisher)
        if self._writer0183 is not None:
            p.publish_0183(self._writer0183)

    def _publish_heading_now(self, now: float) -> None:
        """A heading just became available: send 127250/127251 now, not at the next
        100 ms slot of the poll task (the schedule continues from here)."""
        pub = self._publisher
        if pub is None:
            return
        kick = getattr(pub, "send_fix_now", None)
        try:
            if kick is not None:
                kick()
            pub.poll(now)
        except Exception as exc:  # never crash on an output
            log.warning("NMEA 2000 poll: %s", exc)

    async def _input_task(self) -> None:
        from .transports import open_input

        loop = asyncio.get_running_loop()
        inp = self.cfg.input
        delay = inp.reconnect_initial_s
        kind = self.pipeline.driver.kind
        pipe = self.pipeline
        first = True
        while not self._stop_thread.is_set():
            try:
                self._transport = await loop.run_in_executor(None, open_input, self.cfg)
            except InputLost as exc:
                if self.input_error != str(exc):
                    log.warning("input unavailable: %s; retrying in %.2f s", exc, delay)
                self.input_error = str(exc)
                await asyncio.sleep(delay)
                delay = min(delay * 2, inp.reconnect_max_s)
                continue
            if not first:
                self.reconnects += 1
            first = False
            self.connected = True
            self.input_error = None
            log.info("input connected: %s", self._transport.describe(), extra={"event": "connected"})
            read = self._transport.read
            sized = bool(getattr(self._transport, "sized_reads", False)) and kind != "can"
            live = inp.transport != "file"
            last_data_s = None
            try:
                while not self._stop_thread.is_set():
                    if sized:
                        data = await loop.run_in_executor(None, read, pipe.bytes_wanted())
                    else:
                        data = await loop.run_in_executor(None, read)
                    if not data:
                        continue
                    if live:
                        now = loop.time()
                        if last_data_s is not None and now - last_data_s > INPUT_SILENCE_RESTART_S and pipe.state != WAITING:
                            log.warning("input silent for %.1f s: restarting the alignment", now - last_data_s,
                                        extra={"event": "input_gap"})
                            pipe.restart(f"input silent for {now - last_data_s:.1f} s: the unit may have moved unseen")
                            self._deliver()
                        last_data_s = now
                    aligned_before = pipe.alignments
                    n = pipe.feed_can(data) if kind == "can" else pipe.feed_bytes(data)
                    if n:
                        now = loop.time()
                        self.rate.add(n, now)
                        delay = inp.reconnect_initial_s  # data flowed: reset the backoff
                        self._deliver()
                        if pipe.alignments != aligned_before and pipe.state == ALIGNED:
                            self._publish_heading_now(now)
            except EndOfInput:
                log.info("end of input file %s", inp.url)
                self._close_transport()
                self.connected = False
                if self.stop_on_eof:
                    self._stop.set()
                return
            except InputLost as exc:
                log.warning("input lost: %s; reconnecting in %.2f s", exc, delay,
                            extra={"event": "input_lost"})
                self.input_error = str(exc)
            self._close_transport()
            self.connected = False
            self.pipeline.restart("input lost")
            self._deliver()
            await asyncio.sleep(delay)
            delay = min(delay * 2, inp.reconnect_max_s)

    def _close_transport(self) -> None:
        if self._transport is not None:
            try:
                self._transport.close()
            finally:
                self._transport = None


def run_service(cfg, **kwargs) -> int:
    """Blocking entry point: run the daemon until SIGTERM/SIGINT; returns the exit code."""
    return asyncio.run(GyroService(cfg, **kwargs).run())
