"""The start at sea through the daemon: a ship already under way at the first sample (PyPI
``python-ins`` truth, :func:`voyage.ship_truth` from rest with the speed-up done long before
the daemon's data begins), KVH 1750 frames at 1 kHz on a pty in lockstep with the daemon
(tests/test_e2e_nav_pty.py ``nav_rig``), GNSS aiding at 1 Hz with the start-at-sea noise
(:func:`start_at_sea.aiding_records`: SOG sigma 0.05 m/s, COG sigma 0.3 deg, fixes 2 m) sent
either as NMEA 2000 (129026 SOG/COG and 129025 position rapid update on the daemon's CAN bus)
or as NMEA 0183 (RMC and GGA on a second pty), and every 127250 decoded by canboat's
``nmea2000`` (the listener of tests/test_e2e_sway_pty.py).

:func:`run_at_sea` feeds and aids a run and returns a :class:`SeaRun`; :func:`check_sea_start`
checks it against the truth. Angles in rad unless the name says deg; times in s.
"""

from __future__ import annotations

import bisect
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gyroservice.output.publisher import STALE_AFTER_S

from .start_at_sea import COG_SIGMA_DEG, POSITION_SIGMA_M, SOG_SIGMA_MPS, aiding_records
from .voyage import Turns, ship_truth

RATE_HZ = 1000.0
LSB_RAD = 1e-4  # 127250's resolution
#: the navigation filter told the aiding's noise, as an integrator would configure it
FILTER_CONFIG = (
    f"[navigation.filter]\nsog_sigma_mps = {SOG_SIGMA_MPS}\ncog_sigma_deg = {COG_SIGMA_DEG}\n"
    f"position_sigma_m = {POSITION_SIGMA_M}\n"
)


def sea_truth(duration_s: float, turns: Turns) -> Any:
    """The ship (5 m/s from 60 s on, heading 30 deg, 45 N, sway 4 / 1.5 deg) for ``duration_s``
    of voyage time at 1 kHz, ``turns`` at absolute voyage times (3 deg/s peak)."""
    return ship_truth(RATE_HZ, duration_s, start_s=0.0, speed_up_s=60.0, turns=turns, turn_rate_dps=3.0)


def _ddmm(angle_deg: float, hemispheres: str, width: int) -> tuple[str, str]:
    a = abs(angle_deg)
    d = int(a)
    return f"{d:0{width}d}{(a - d) * 60.0:09.6f}", hemispheres[0] if angle_deg >= 0 else hemispheres[1]


def rmc_gga(records: list[Any], sec: int) -> bytes:
    """An RMC (fix, SOG, COG) and a GGA (the same fix, height 0 above the ellipsoid) from the
    :func:`aiding_records` of one second (a SpeedCourse and a Position)."""
    from gyroservice.aiding.records import MPS_PER_KNOT, Position, SpeedCourse
    from gyroservice.wire.nmea0183 import sentence

    sc = next(r for r in records if isinstance(r, SpeedCourse))
    fix = next(r for r in records if isinstance(r, Position))
    lat, ns = _ddmm(math.degrees(fix.latitude_rad), "NS", 2)
    lon, ew = _ddmm(math.degrees(fix.longitude_rad), "EW", 3)
    hms = f"12{sec // 60 % 60:02d}{sec % 60:02d}.00"
    sog_kn = sc.sog_mps / MPS_PER_KNOT
    cog_deg = math.degrees(sc.cog_rad) % 360.0
    rmc = sentence(f"GPRMC,{hms},A,{lat},{ns},{lon},{ew},{sog_kn:.3f},{cog_deg:.2f},251226,,,A")
    gga = sentence(f"GPGGA,{hms},{lat},{ns},{lon},{ew},1,10,0.8,0.0,M,0.0,M,,")
    return (rmc + gga).encode()


def n2k_aid(bus: Any) -> Callable[[list[Any], int], int]:
    """Sends one second's records on ``bus`` as 129026 and 129025; returns the records the
    daemon makes of them."""
    from gyroservice.aiding.records import Position, SpeedCourse
    from tests.test_e2e_nav_pty import cog_sog_frame
    from tests.test_replay_aiding_nav import position_frame

    def send(records: list[Any], sec: int) -> int:
        for r in records:
            if isinstance(r, SpeedCourse):
                bus.send(cog_sog_frame(r.cog_rad, r.sog_mps, sec))
            elif isinstance(r, Position):
                bus.send(position_frame(r.latitude_rad, r.longitude_rad))
        return 2

    return send


def nmea0183_aid(link: Any) -> Callable[[list[Any], int], int]:
    """Writes one second's records into the GNSS pty as RMC + GGA; returns the records the
    daemon makes of them (RMC: fix and speed/course, GGA: fix)."""

    def send(records: list[Any], sec: int) -> int:
        link.write(rmc_gga(records, sec))
        return 3

    return send


@dataclass
class SeaRun:
    """``seconds``: per second of data fed, (samples fed before, samples fed, monotonic time
    before the feed, monotonic time after the request, status after, requested 127250 heading
    or None); ``frames``: every 127250 received (monotonic, heading or None); ``k0`` the
    truth's index of the first sample sent; ``stalls``: when the daemon said it withdrew the
    heading, its data behind the clock or its input silent (monotonic; its time honesty
    withdraws the heading until fresh samples: a lockstep feed on a slow machine pauses
    between its seconds); ``pauses``: the feed's own silences longer than the publishers'
    staleness limit (monotonic, from the last second's samples counted to the next write);
    ``verdicts``: every change of the daemon's integrity verdict (monotonic, verdict, reason,
    state), for the failure messages; ``updates``: when the daemon handed its outputs a
    solution (monotonic): a publisher not handed one for its staleness limit sends "not
    available" (the feed on a slow machine pauses between its seconds, and the daemon's
    first hand-over after the pause waits for its read and the engine)."""

    truth: Any
    k0: int
    seconds: list[tuple[int, int, float, float, dict[str, Any], float | None]] = field(default_factory=list)
    frames: list[tuple[float, float | None]] = field(default_factory=list)
    final: dict[str, Any] = field(default_factory=dict)
    stalls: list[float] = field(default_factory=list)
    pauses: list[tuple[float, float]] = field(default_factory=list)
    verdicts: list[tuple[float, str, str | None, str]] = field(default_factory=list)
    updates: list[float] = field(default_factory=list)

    def stale_at(self, t: float) -> bool:
        """Whether the daemon's outputs had no solution within the staleness limit at ``t``."""
        k = bisect.bisect_right(self.updates, t)
        return k > 0 and t - self.updates[k - 1] > STALE_AFTER_S - STALE_SLACK_S

    def verdicts_near(self, t0: float, t1: float, margin_s: float = 2.0) -> list[Any]:
        """The verdict changes from ``margin_s`` before ``t0`` to ``margin_s`` after ``t1``."""
        return [v for v in self.verdicts if t0 - margin_s <= v[0] <= t1 + margin_s]

    def withdrawal_explained(self, t0: float, t1: float, withdrawn: list[float]) -> bool:
        """Whether the headings "not available" at ``withdrawn`` between the valid ones at
        ``t0`` and ``t1`` (monotonic) have a cause: a withdrawal the daemon reported, a pause
        of the feed, or the outputs' solution stale at each of them."""
        return (
            any(t0 <= s <= t1 for s in self.stalls)
            or any(a < t1 and b > t0 for a, b in self.pauses)
            or all(self.stale_at(t) for t in withdrawn)
        )


#: the publisher's staleness is judged on the loop's clock a little after the frame's own
#: time stamp on the bus (s)
STALE_SLACK_S = 0.005
#: the daemon's log events that withdraw the heading (gyroservice/daemon/input.py)
WITHDRAWALS = ("stall", "input_silent")
#: a feed pause this long (s) may let the publishers' staleness limit (1 s) run out: the
#: daemon's publisher is updated a little before the test sees the samples counted
PAUSE_S = 0.9 * STALE_AFTER_S


def _record_verdicts(daemon: Any, into: list[tuple[float, str, str | None, str]]) -> None:
    """Wraps the daemon's integrity judgement to note each change of verdict in ``into``."""
    outs = daemon.service.outputs
    judge = outs.judge

    def noted(*args: Any, **kw: Any) -> bool:
        before = outs.integrity
        told = judge(*args, **kw)
        if outs.integrity != before:
            v = outs.integrity
            into.append((time.monotonic(), v.verdict.value, v.reason, str(daemon.service.pipeline.state)))
        return bool(told)

    outs.judge = noted


def _record_updates(daemon: Any, into: list[float]) -> None:
    """Wraps the daemon's hand-over of a solution to its outputs to note its time in ``into``."""
    outs = daemon.service.outputs
    update = outs.update

    def noted(*args: Any, **kw: Any) -> None:
        update(*args, **kw)
        into.append(time.monotonic())

    outs.update = noted


def _received(daemon: Any) -> int:
    return int(sum(daemon.service.pipeline.aid_received.values()))


class _Stalls(logging.Handler):
    """The daemon's warnings that withdraw the heading (WITHDRAWALS), with their monotonic time."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.at: list[float] = []

    def emit(self, record: logging.LogRecord) -> None:
        if getattr(record, "event", None) in WITHDRAWALS:
            self.at.append(time.monotonic())


def run_at_sea(
    tr: Any,
    k0: int,
    data: bytes,
    link: Any,
    listener: Any,
    daemon: Any,
    aid: Callable[[list[Any], int], int],
    data_s: float,
    seed: int = 0,
) -> SeaRun:
    """Feeds ``data_s`` of the capture (its first sample the truth's ``k0``) a second at a
    time; after each second, the GNSS records of the truth at the last sample fed (``aid``),
    waited for until the daemon has taken them (so they are stamped with that sample), then
    an ISO Request for 127250 (the heading after that sample) and the status."""
    from tests.test_e2e_sway_pty import _feed_to

    rng = np.random.default_rng(seed + 1000)
    run = SeaRun(tr, k0)
    stalls = _Stalls()
    logging.getLogger("gyroservice.daemon").addHandler(stalls)
    _record_verdicts(daemon, run.verdicts)
    _record_updates(daemon, run.updates)
    try:
        sent, expected = 0, _received(daemon)
        t_fed: float | None = None
        for sec in range(1, int(data_s) + 1):
            n_before = sent
            t_before = time.monotonic()
            if t_fed is not None and t_before - t_fed > PAUSE_S:
                run.pauses.append((t_fed, t_before))
            sent = _feed_to(link, daemon, data, sent, int(round(sec * RATE_HZ)))
            t_fed = time.monotonic()
            # the pause between two seconds of data kept short: the aid, the request, the status
            expected += aid(aiding_records(tr, (k0 + sent) / RATE_HZ, rng), sec)
            heading = listener.request(127250)["heading"]
            end = time.monotonic() + 5.0
            while _received(daemon) < expected:
                assert time.monotonic() < end, f"the daemon did not take the aiding: {expected}"
                time.sleep(0.002)
            st = daemon.service.status_dict()
            run.seconds.append((n_before, sent, t_before, time.monotonic(), st, heading))
        run.frames = [(t, f["heading"]) for t, p, f in list(listener.got) if p == 127250]
        run.final = daemon.service.status_dict()
    finally:
        logging.getLogger("gyroservice.daemon").removeHandler(stalls)
    run.stalls = stalls.at
    return run


def heading_errors_rad(tr: Any, k: np.ndarray, heading_rad: float) -> np.ndarray:
    """The heading minus the truth's at the truth's samples ``k``, wrapped to [-pi, pi)."""
    return (heading_rad - tr.rph_rad[k, 2] + math.pi) % (2 * math.pi) - math.pi


def check_sea_start(
    run: SeaRun, *, first_within_s: float = 60.0, first_error_deg: float = 2.0
) -> dict[str, Any]:
    """The start under way as the daemon shows it (module docstring of the e2e test):
    ALIGNING_UNDER_WAY seen and nothing published before the hand-over; the first heading
    within ``first_within_s`` of data and ``first_error_deg`` of the truth; every 127250 after
    it within 3 sigma (the status's) of the truth, "not available" only where
    :meth:`SeaRun.withdrawal_explained` finds a cause (at least half of the seconds checked);
    the status names the start "under way" and the hand-over. Returns numbers to print."""
    tr, k0 = run.truth, run.k0
    secs = run.seconds
    states = [st["state"] for *_, st, _h in secs]
    # the first second has no speed yet (an aid needs the data clock): the still methods' MOTION
    uw0 = states.index("ALIGNING_UNDER_WAY")
    assert uw0 <= 2 and set(states[:uw0]) <= {"WAITING", "ALIGNING", "MOTION"}, states[: uw0 + 1]
    assert not {"MOTION", "FAULT", "WAITING", "ALIGNING"} & set(states[uw0:]), states
    # nothing published before the hand-over: no heading, no sigma, the request "not available"
    first = next(i for i, (*_, st, _h) in enumerate(secs) if st["navigation"]["under_way"]["handover"])
    for _nb, n, _ta, _tb, st, h in secs[:first]:
        assert h is None and st["heading_sigma_deg"] is None, (n, st["state"], h)
    t_first_frame = secs[first][2]  # before this second's feed: every 127250 "not available"
    assert all(h is None for t, h in run.frames if t < t_first_frame)
    # the first heading on the bus within the hand-over's second (before it, in that second's
    # feed, the frames are rightly "not available": the engine has not reached the hand-over
    # yet, which a slow machine shows with periodic frames sent while it works through it)
    later = [(t, h) for t, h in run.frames if t >= t_first_frame]
    k = next((n for n, (_t, h) in enumerate(later) if h is not None), None)
    assert k is not None, "no heading after the hand-over"
    assert later[k][0] <= secs[min(first + 1, len(secs) - 1)][3], (later[k][0] - t_first_frame, k)
    # from the first heading on, "not available" only while the daemon said its data was
    # stalled or its input silent, or the feed paused, or the outputs' solution was stale:
    # every run of them has one of these between the valid headings around it
    later = later[k:]
    withdrawn = 0
    i = 0
    while i < len(later):
        if later[i][1] is not None:
            i += 1
            continue
        j = i
        while j < len(later) and later[j][1] is None:
            j += 1
        t0 = later[i - 1][0]  # later[0] is a heading
        t1 = later[j][0] if j < len(later) else math.inf
        na = [t for t, _h in later[i:j]]
        assert run.withdrawal_explained(t0, t1, na), (
            "127250 not available, no stall, pause or stale solution",
            later[i][0] - t0,
            later[j - 1][0] - t0,
            [round(t - max((u for u in run.updates if u <= t), default=-math.inf), 3) for t in na],
            run.verdicts_near(t0, t1),
            [s - t0 for s in run.stalls],
        )
        withdrawn += j - i
        i = j
    usable = [r for r in secs[first:] if r[5] is not None and r[4]["heading_sigma_deg"] is not None]
    assert len(usable) >= max(10, 0.5 * (len(secs) - first)), (
        len(usable),
        len(secs) - first,
        len(run.stalls),
    )
    # the first heading: within a minute of data and 2 deg of the truth
    first_heading_s = secs[first][4]["first_heading_t_s"]
    assert secs[first][1] <= first_within_s * RATE_HZ, secs[first][1] / RATE_HZ
    assert first_heading_s is not None and first_heading_s <= first_within_s, first_heading_s
    _nb, n, _ta, _tb, st, h = usable[0]
    first_err_deg = math.degrees(float(heading_errors_rad(tr, np.array([k0 + n]), h)[0]))
    assert abs(first_err_deg) < first_error_deg, first_err_deg
    # every requested 127250 after it: within 3 sigma at the sample it follows
    ratios = []
    for _nb, n, _ta, _tb, st, h in usable:
        sigma = math.radians(st["heading_sigma_deg"])
        e = abs(float(heading_errors_rad(tr, np.array([k0 + n]), h)[0]))
        ratios.append(e / sigma)
        assert e <= 3 * sigma + LSB_RAD, (n / RATE_HZ, math.degrees(e), st["heading_sigma_deg"])
    # and every periodic one: within 3 sigma of the truth at some sample of the second it came in
    periodic = 0
    for i in range(first, len(secs)):
        nb, n, ta, _tb, st, _h = secs[i]
        tb = secs[i + 1][2] if i + 1 < len(secs) else math.inf
        sigmas = [secs[j][4]["heading_sigma_deg"] for j in (i - 1, i, i + 1) if first <= j < len(secs)]
        sig = math.radians(max((x for x in sigmas if x is not None), default=math.nan))
        k = k0 + np.arange(nb, n + 1)
        for t, hdg in run.frames:
            if ta <= t < tb and hdg is not None and not math.isnan(sig):
                e = np.abs(heading_errors_rad(tr, k, hdg)).min()
                assert e <= 3 * sig + LSB_RAD, (n / RATE_HZ, math.degrees(e), math.degrees(sig))
                periodic += 1
    assert periodic >= len(usable)  # 10 Hz on the wall clock, the requested ones among them
    fin = run.final
    assert fin["start"] == "under way", fin["start"]
    hand = fin["navigation"]["under_way"]["handover"]
    assert hand is not None and hand["aligning_s"] <= first_within_s, hand
    return {
        "first_heading_s": first_heading_s,
        "first_error_deg": first_err_deg,
        "max_err_over_sigma": max(ratios),
        "handover": hand,
        "frames_checked": periodic,
        "withdrawn_in_stalls": withdrawn,
        "stalls": len(run.stalls),
        "pauses": len(run.pauses),
    }


# ---------------------------------------------------------------- the restart at sea
#: the restart's voyage (tests/test_e2e_nav_pty.py's ship, continued): still for 40 s, then
#: 5 m/s, turns of +90 at 60 s and -60 at 100 s; the first daemon from the quay to 95 s (before
#: the -60), the second from ``RESTART_S`` (the -60 done meanwhile), a +45 turn 20 s in
RESTART_S = 130.0
RESTART_DATA_S = 75.0
FIRST_RUN_S = 95.0


def restart_truth() -> Any:
    """The restart's voyage (above), 1 kHz, the nav e2e's ship (no sway, 6 deg/s turns)."""
    from tests.test_e2e_nav_pty import TURNS

    return ship_truth(
        RATE_HZ,
        RESTART_S + RESTART_DATA_S + 1.0,
        start_s=40.0,
        speed_up_s=15.0,
        turns=(*TURNS, (45.0, RESTART_S + 20.0)),
        turn_rate_dps=6.0,
        roll_deg=0.0,
        pitch_deg=0.0,
    )


def restart_at_sea(d: Any, interface: str = "virtual", channel: str | None = None) -> dict[str, Any]:
    """A daemon with ``[state] directory`` set aligns at the quay (it writes its state
    there), leaves and navigates under way (tests/test_e2e_nav_pty.py ``run_under_way``), and
    is stopped at sea; a second one, on the same ship 35 s later (it has turned by -60 deg
    meanwhile), starts under way: the saved state is refused (the base moves), it aligns under
    way (:func:`check_sea_start`). Returns the numbers, the second run and the saved state."""
    import uuid

    from gyroservice.engine.hot_start import SavedSolution
    from gyroservice.state_file import read_state
    from tests.test_e2e_nav_pty import nav_rig, run_under_way

    tr = restart_truth()
    state_dir = d / "state"
    state_dir.mkdir()
    ch = channel or f"e2e-restart-{uuid.uuid4().hex[:8]}"
    extra = f'[state]\ndirectory = "{state_dir}"\n'
    stop = int(round(FIRST_RUN_S * RATE_HZ))
    with nav_rig(d, interface=interface, channel=ch, truth=tr, stop=stop, extra=extra) as rig:
        run_under_way(*rig, t_end_s=FIRST_RUN_S)
        first = rig[4].service.status_dict()
    saved_read = read_state(state_dir)
    assert saved_read.payload is not None, f"no state written: {first['state_file']}, {saved_read.problem}"
    saved = SavedSolution.from_payload(saved_read.payload)
    k0 = int(round(RESTART_S * RATE_HZ))
    extra += FILTER_CONFIG
    with nav_rig(d, interface=interface, channel=ch, truth=tr, start=k0, extra=extra, align_s=120.0) as rig:
        _tr, data, link, listener, daemon = rig
        run = run_at_sea(tr, k0, data, link, listener, daemon, n2k_aid(listener.bus), RESTART_DATA_S)
    got = check_sea_start(run)
    return {"first": first, "saved": saved, "run": run, "got": got}
