"""The daemon's aiding inputs: NMEA 2000 frames and NMEA 0183 lines -> records on the
IMU data clock -> ``Pipeline.aid``; the aiding log the recorder keeps and ``replay``
reads back.

Time mapping: a frame or sentence is stamped with the ``t_s`` of the latest IMU sample
the pipeline has processed when it arrives (:class:`AidingFeed`, on the event loop, the
thread that feeds the pipeline). The IMU data the pipeline has seen lags the wall clock
by the IMU reader's latency: at most one serial read timeout
(``transports.SERIAL_READ_TIMEOUT_S``, 0.1 s) or one CAN read (``READ_TIMEOUT_S``,
0.05 s) plus the loop's scheduling, so a record's ``t_s`` is at most ~0.1 s earlier
than its arrival on the data clock, never later; the sender's own latency (a GNSS
fix is sent tens of ms after its epoch) comes on top and is the filter's to model.
Before the first IMU sample there is no data clock: such input is counted as
``no_imu_time`` and dropped (and not logged).

Rate limit (:class:`RateLimiter`, ``[aiding] max_rate_hz``): before anything else is done
with it (logging, decoding, the filter), each arrival is admitted or dropped per kind and
sender: a frame by its PGN and source address, a sentence by its talker and type
(``GPRMC`` and ``GNRMC`` are two). Admitted: at most ``max_rate_hz`` on average per kind
on the data clock, bursts of three; dropped ones are counted per record source
(``dropped_rate``) and not logged. A fast packet (129029) is admitted or dropped whole, by
its first frame (its sequence id then drops the rest of it), so the packets that pass are
reassembled as before.

Aiding log (sibling of the raw IMU recording, same directory and budget rules,
``aiding-<UTC start>.log``; a new file for every IMU session, so the raw file and the
aiding file of one session replay together). One line per frame or sentence::

    <t_s data clock> (<wall arrival, epoch s>) <channel> <ID>#<DATA>     NMEA 2000 frame
    <t_s data clock> (<wall arrival, epoch s>) 0183 $GPRMC,...*hh        NMEA 0183 sentence

``t_s`` is written as Python's ``repr`` of the float (the shortest text that reads
back to the same number), so a replay stamps its records with the live ``t_s`` bit
for bit.

Everything after the first field of a CAN line is a ``candump -L`` line
(``cut -d' ' -f2-`` gives a file canplayer and canboat read).
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING, Any, Protocol

from ..wire.nmea2000_aiding import FAST_PACKET_PGNS
from .n2k import N2kAidingDecoder
from .nmea0183 import Nmea0183AidingDecoder
from .records import DEFAULT_MAX_SPEED_KN, MPS_PER_KNOT, AidingRecord

if TYPE_CHECKING:
    import can
    import numpy as np

log = logging.getLogger("gyroservice.daemon.aiding")

NMEA0183_CHANNEL = "0183"
LOG_PREFIX = "aiding"
NO_IMU_TIME = "no_imu_time"
#: records per second per kind and sender the filter takes by default (``[aiding] max_rate_hz``)
DEFAULT_MAX_RATE_HZ = 10.0
#: arrivals a kind may send back to back (the token bucket's depth): a sender at the
#: limit rate loses none while its stamps scatter by up to (depth - 1) / rate (0.2 s at
#: 10 Hz: the data clock moves in IMU reads of up to 0.1 s, the loop adds its delays)
RATE_BURST = 3.0
_PDU1_PF_LIMIT = 240  # PDU format below this: the PS byte is a destination, not part of the PGN
#: kinds and senders the limit tells apart; arrivals under further keys (a port sending
#: garbage talkers, a bus of made-up PGNs) share one bucket, so memory stays bounded
RATE_MAX_KEYS = 4096
_OTHER_KEYS = ("other",)


class RateLimiter:
    """Admits at most ``max_rate_hz`` arrivals per key on average (data seconds), bursts
    of :data:`RATE_BURST`: a token bucket per key, one dict lookup and a few float
    operations per arrival. Keeping the first arrival once a token is there is keeping the
    freshest record the filter may take at that moment: nothing is held back (no timer,
    no added latency, no record that goes stale while it waits), and a dropped record is
    never decoded. Averaging the held ones was not chosen: it needs every record decoded
    (the cost the limit is there to avoid), consecutive high-rate records share their
    errors (the average is no better than one of them), and a mean of courses or positions
    over a turn is not a measurement at any one time.

    A data clock that goes back (a new IMU session) starts the key's bucket full again. At
    most :data:`RATE_MAX_KEYS` keys are told apart (the rest share one bucket)."""

    __slots__ = ("_keys", "rate_hz")

    def __init__(self, max_rate_hz: float = DEFAULT_MAX_RATE_HZ) -> None:
        if not (math.isfinite(max_rate_hz) and max_rate_hz > 0.0):
            raise ValueError(f"max_rate_hz must be finite and positive (got {max_rate_hz!r})")
        self.rate_hz = float(max_rate_hz)
        # key -> [tokens, t_s of the last arrival, dropped, fast-packet sequence being dropped
        # (-1: none), the record source the drops are counted under]
        self._keys: dict[object, list[Any]] = {}

    def admit(self, key: object, t_s: float, label: str, fast_frame: int = -1) -> bool:
        """Whether the arrival under ``key`` at data time ``t_s`` goes on; ``label``: the
        record source its drops count under (used at its key's first arrival);
        ``fast_frame``: a fast-packet frame's byte 0 (sequence << 5 | index), -1 for a
        single frame or a sentence: only a packet's first frame is judged, its other
        frames follow it."""
        st = self._keys.get(key)
        if st is None:
            if len(self._keys) >= RATE_MAX_KEYS and key is not _OTHER_KEYS:
                return self.admit(_OTHER_KEYS, t_s, label, fast_frame)
            self._keys[key] = [RATE_BURST - 1.0, t_s, 0, -1, label]
            return True
        if fast_frame >= 0 and fast_frame & 0x1F:
            # a later frame of a packet: dropped with its first frame (counted there)
            return bool(st[3] != fast_frame >> 5)
        dt = t_s - st[1]
        tokens = RATE_BURST if dt < 0.0 else min(RATE_BURST, st[0] + dt * self.rate_hz)
        st[1] = t_s
        if tokens >= 1.0:
            st[0] = tokens - 1.0
            st[3] = -1
            return True
        st[0] = tokens
        st[2] += 1
        st[3] = fast_frame >> 5 if fast_frame >= 0 else -1
        return False

    def dropped(self) -> dict[str, int]:
        """Arrivals dropped so far, per record source (summed over senders)."""
        out: Counter[str] = Counter()
        for st in self._keys.values():
            if st[2]:
                out[st[4]] += st[2]
        return dict(sorted(out.items()))

    def reset(self) -> None:
        self._keys.clear()


class AidedPipeline(Protocol):
    """What the aiding feed needs of the engine's pipeline: its data clock (the time of
    the last IMU sample, s; None before the first) and where records go."""

    @property
    def last_t_s(self) -> float | None: ...

    def aid(self, record: AidingRecord) -> None: ...


@dataclass
class AidingSource:
    """One aiding input and its counters (for the status)."""

    name: str  # "nmea2000" / "nmea0183"
    decoder: Any
    limiter: RateLimiter = field(default_factory=RateLimiter)
    arrived: int = 0  # frames / sentences stamped (admitted or dropped by the rate limit)
    connected: bool = False
    error: str | None = None
    reconnects: int = 0
    opened: bool = False  # opened once (a later open is a reconnect)
    received: Counter[str] = field(default_factory=Counter)  # records handed on, per record source

    def status(self) -> dict[str, Any]:
        d = self.decoder
        return {
            "connected": self.connected,
            "error": self.error,
            "reconnects": self.reconnects,
            "frames" if self.name == "nmea2000" else "sentences": self.arrived,
            "received": dict(sorted(self.received.items())),
            "dropped_rate": self.limiter.dropped(),
            "rejected": dict(sorted(d.rejects.copy().items())),
            **({"ignored": d.ignored} if hasattr(d, "ignored") else {}),
        }


_DEFAULT_MAX_SPEED_MPS = DEFAULT_MAX_SPEED_KN * MPS_PER_KNOT


def n2k_source(
    max_speed_mps: float = _DEFAULT_MAX_SPEED_MPS, max_rate_hz: float = DEFAULT_MAX_RATE_HZ
) -> AidingSource:
    return AidingSource("nmea2000", N2kAidingDecoder(max_speed_mps=max_speed_mps), RateLimiter(max_rate_hz))


def nmea0183_source(
    max_speed_mps: float = _DEFAULT_MAX_SPEED_MPS, max_rate_hz: float = DEFAULT_MAX_RATE_HZ
) -> AidingSource:
    return AidingSource("nmea0183", Nmea0183AidingDecoder(max_speed_mps), RateLimiter(max_rate_hz))


def _frame_admitted(src: AidingSource, msg: can.Message, t_s: float) -> bool:
    """The rate limit of one frame: by PGN and source address (frames that are no NMEA 2000
    go on, the decoder counts them)."""
    if not msg.is_extended_id or msg.is_error_frame:
        return True
    arb = msg.arbitration_id
    pgn = (arb >> 8) & (0x3FF00 if ((arb >> 16) & 0xFF) < _PDU1_PF_LIMIT else 0x3FFFF)
    data = msg.data
    fast = data[0] if pgn in FAST_PACKET_PGNS and data else -1
    return src.limiter.admit((pgn << 8) | (arb & 0xFF), t_s, _n2k_label(pgn), fast)


def _sentence_admitted(src: AidingSource, line: str, t_s: float) -> bool:
    """The rate limit of one sentence: by talker and type (``$GPRMC``: ``GPRMC``); a line
    too short to have them goes on (the decoder counts it)."""
    key = line[1:6]
    if len(key) < 5:
        return True
    return src.limiter.admit(key, t_s, f"0183:{key[2:]}")


@lru_cache(maxsize=1024)
def _n2k_label(pgn: int) -> str:
    return f"n2k:{pgn}"


class AidingFeed:
    """Stamps arrivals with the pipeline's data clock, logs them, decodes them and hands
    the records to ``pipeline().aid``. ``pipeline`` is a callable (the daemon replaces
    its pipeline on a reload). ``log_line(line)``: the aiding log (None: not recorded)."""

    def __init__(
        self,
        pipeline: Callable[[], AidedPipeline],
        log_line: Callable[[str], None] | None = None,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self._pipeline = pipeline
        self.log_line = log_line
        self._wall = wall_clock

    def frame(
        self, src: AidingSource, msg: can.Message, channel: str = "can0", t_s: float | None = None
    ) -> int:
        """One NMEA 2000 frame, stamped ``t_s`` (default: the pipeline's last sample);
        returns the records it gave. A frame the rate limit drops costs the stamp and the
        limit's dict lookup only."""
        pipe = self._pipeline()
        t = self._stamp(src, pipe, t_s)
        if t is None or not _frame_admitted(src, msg, t):
            return 0
        if self.log_line is not None:
            from ..wire.candump import format_line

            wall = msg.timestamp if msg.timestamp else self._wall()
            self.log_line(f"{t!r} {format_line(msg, channel, wall)}")
        return self._hand_on(src, pipe, src.decoder.decode(msg, t))

    def sentence(self, src: AidingSource, line: str, t_s: float | None = None) -> int:
        """One NMEA 0183 line (without CR LF), stamped as :meth:`frame`; returns the
        records it gave."""
        pipe = self._pipeline()
        t = self._stamp(src, pipe, t_s)
        if t is None or not _sentence_admitted(src, line, t):
            return 0
        if self.log_line is not None:
            self.log_line(f"{t!r} ({self._wall():.6f}) {NMEA0183_CHANNEL} {line}")
        return self._hand_on(src, pipe, src.decoder.decode_line(line, t))

    @staticmethod
    def _stamp(src: AidingSource, pipe: AidedPipeline, t_s: float | None) -> float | None:
        """The arrival's data time (``t_s``, or the pipeline's last sample); None before the
        first sample (counted as ``no_imu_time``: dropped, not logged)."""
        src.arrived += 1
        t = pipe.last_t_s if t_s is None else t_s
        if t is None:
            src.decoder.rejects[NO_IMU_TIME] += 1
        return t

    @staticmethod
    def _hand_on(src: AidingSource, pipe: AidedPipeline, records: list[AidingRecord]) -> int:
        for r in records:
            src.received[r.source] += 1
            pipe.aid(r)
        return len(records)


# ---------------------------------------------------------------- the log, read back
@dataclass(frozen=True)
class LoggedAid:
    """One line of an aiding log: ``t_s`` data clock; ``message`` a ``can.Message``
    (NMEA 2000) or ``sentence`` a str (NMEA 0183)."""

    t_s: float
    message: Any = None
    sentence: str | None = None


def read_aiding_log(
    path: str | os.PathLike[str], counts: dict[str, int] | None = None
) -> Iterator[LoggedAid]:
    """The entries of an aiding log in file order; malformed and over-long lines are
    counted in ``counts`` (``malformed``, ``too_long``) and skipped."""
    from ..safe_io import text_lines
    from ..wire.candump import MAX_LINE_BYTES, parse_line

    counts = counts if counts is not None else {}
    counts.setdefault("malformed", 0)
    counts.setdefault("too_long", 0)
    for line in text_lines(path, MAX_LINE_BYTES):
        if line is None:
            counts["too_long"] += 1
            continue
        text = line.strip()
        if not text:
            continue
        parts = text.split(" ", 3)
        try:
            t_s = float(parts[0])
            if len(parts) != 4 or not parts[1].startswith("(") or math.isnan(t_s):
                raise ValueError(text)
            if parts[2] == NMEA0183_CHANNEL:
                yield LoggedAid(t_s, sentence=parts[3])
            else:
                yield LoggedAid(t_s, message=parse_line(" ".join(parts[1:])))
        except (ValueError, IndexError):
            counts["malformed"] += 1


class ReplayedAiding:
    """Feeds a logged aiding stream to a pipeline during ``replay``: an entry goes
    through the same :class:`AidingFeed` path as live, with its logged ``t_s``, once the
    pipeline has processed the sample at that time. A stream replay cuts its blocks
    there (:meth:`split_at`), so the pipeline is exactly where it was live; a CAN IMU
    replay hands entries on after the batch that passes them (their ``t_s`` is the
    logged one all the same). The rate limit is the live one (``max_rate_hz``): a log the
    daemon wrote passes it whole again (what passed live passes again), an older or a
    foreign log at a higher rate is decimated as live."""

    def __init__(
        self,
        pipe: AidedPipeline,
        entries: Iterator[LoggedAid],
        channel: str = "can0",
        max_speed_mps: float = _DEFAULT_MAX_SPEED_MPS,
        max_rate_hz: float = DEFAULT_MAX_RATE_HZ,
    ) -> None:
        self.pipe = pipe
        self.feed = AidingFeed(lambda: pipe)
        self.sources = {
            "nmea2000": n2k_source(max_speed_mps, max_rate_hz),
            "nmea0183": nmea0183_source(max_speed_mps, max_rate_hz),
        }
        self._entries = iter(entries)
        self._next: LoggedAid | None = next(self._entries, None)
        self.channel = channel

    @property
    def next_t_s(self) -> float | None:
        """Data time of the next entry (None: the log is done)."""
        return None if self._next is None else self._next.t_s

    def split_at(self, t_s: np.ndarray) -> int:
        """How many leading samples of times ``t_s`` (sorted) come at or before the next
        entry (``len(t_s)`` when none is due in them)."""
        import numpy as np

        nxt = self.next_t_s
        return len(t_s) if nxt is None else int(np.searchsorted(t_s, nxt, side="right"))

    def deliver_due(self) -> int:
        """Hand on every entry at or before the pipeline's last sample; returns how many."""
        n = 0
        last = self.pipe.last_t_s
        while self._next is not None and last is not None and self._next.t_s <= last:
            self.deliver_next()
            n += 1
        return n

    def deliver_next(self) -> None:
        """Hand on the next entry now (one whose time no sample of the stream has)."""
        e, self._next = self._next, next(self._entries, None)
        if e is None:
            return
        if e.message is not None:
            self.feed.frame(self.sources["nmea2000"], e.message, self.channel, t_s=e.t_s)
        elif e.sentence is not None:  # a logged entry holds one or the other
            self.feed.sentence(self.sources["nmea0183"], e.sentence, t_s=e.t_s)

    def deliver_rest(self) -> None:
        """At the end of the IMU log: what the log holds beyond it (arrived after the
        last sample the recording kept)."""
        while self._next is not None:
            self.deliver_next()

    def status(self) -> dict[str, dict[str, Any]]:
        return {k: s.status() for k, s in self.sources.items() if s.decoder.rejects or s.received}
