"""The aiding rate limit (gyroservice.aiding.inputs.RateLimiter, ``[aiding] max_rate_hz``):
each kind and sender (a PGN from one source address, one talker's sentence type) is
admitted at most at the limit rate on the data clock, before it is logged or decoded; the
dropped ones are counted per record source (``dropped_rate``); a sender at the limit rate
with jittered stamps loses nothing; a fast packet is admitted or dropped whole, so the
ones that pass are reassembled; a log the limited feed wrote replays whole."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyroservice.aiding.inputs import (
    AidingFeed,
    RateLimiter,
    ReplayedAiding,
    n2k_source,
    nmea0183_source,
    read_aiding_log,
)
from gyroservice.aiding.records import Position, SpeedCourse
from gyroservice.config import ConfigError, load_config
from gyroservice.wire.nmea0183 import sentence
from tests.helpers.aiding import CANBOAT_GNSS_FRAMES, CANBOAT_GNSS_ID, FakePipe, aiding_config_path, frame
from tests.test_e2e_nav_pty import cog_sog_frame


def _cog_sog_from(source: int, sid: int):
    msg = cog_sog_frame(0.5, 3.0, sid)
    msg.arbitration_id = (msg.arbitration_id & ~0xFF) | source
    return msg


def _feed(rate_hz: float = 10.0):
    pipe = FakePipe(0.0)
    lines: list[str] = []
    feed = AidingFeed(lambda: pipe, log_line=lines.append, wall_clock=lambda: 1.7e9)
    return pipe, feed, lines, n2k_source(max_rate_hz=rate_hz), nmea0183_source(max_rate_hz=rate_hz)


@pytest.mark.parametrize("limit_hz", [10.0, 2.5])
def test_a_flood_of_one_kind_is_decimated_and_counted(limit_hz):
    pipe, feed, lines, src, _ = _feed(limit_hz)
    duration_s, rate_hz = 20.0, 250.0
    n = int(duration_s * rate_hz)
    for i in range(n):
        feed.frame(src, cog_sog_frame(0.0, 0.0, i), "can0", t_s=i / rate_hz)
    got = len(pipe.records)
    # a token bucket of depth 3: at most 3 + rate x duration, and none lost below it
    assert limit_hz * duration_s - 1 <= got <= limit_hz * duration_s + 3
    st = src.status()
    assert st["frames"] == n
    assert st["received"] == {"n2k:129026": got}
    assert st["dropped_rate"] == {"n2k:129026": n - got}
    assert len(lines) == got  # dropped frames are not logged
    assert src.decoder.frames == got  # ... nor decoded
    gaps = np.diff([r.t_s for r in pipe.records])
    assert gaps[3:].min() >= 1.0 / limit_hz - 1.0 / rate_hz - 1e-9  # evenly spread after the first burst


def test_a_sender_at_the_limit_with_jittered_stamps_loses_nothing():
    pipe, feed, _, src, _ = _feed(10.0)
    rng = np.random.default_rng(3)
    # 10 Hz, each stamped 0 to 190 ms late (the data clock moves in IMU reads of up to 0.1 s)
    t = np.maximum.accumulate(np.arange(600) * 0.1 + rng.uniform(0.0, 0.19, 600))
    for i, t_s in enumerate(t):
        feed.frame(src, cog_sog_frame(0.0, 1.0, i), "can0", t_s=float(t_s))
    assert len(pipe.records) == 600
    assert src.status()["dropped_rate"] == {}


def test_kinds_and_senders_are_limited_apart():
    pipe, feed, _, src, src0183 = _feed(10.0)
    for i in range(1000):  # 100 Hz for 10 s from two senders, and two talkers' RMC
        t_s = i / 100.0
        feed.frame(src, _cog_sog_from(0x23, i), "can0", t_s=t_s)
        feed.frame(src, _cog_sog_from(0x24, i), "can0", t_s=t_s)
        for talker in ("GP", "GN"):
            feed.sentence(
                src0183,
                sentence(f"{talker}RMC,123519,A,4807.038,N,01131.000,E,000.0,084.4,230394,003.1,W"),
                t_s=t_s,
            )
    n2k = [r for r in pipe.records if r.source == "n2k:129026"]
    rmc = [r for r in pipe.records if r.source == "0183:RMC"]
    assert 2 * 99 <= len(n2k) <= 2 * 103  # each sender its own 10 Hz
    assert 2 * 2 * 99 <= len(rmc) <= 2 * 2 * 103  # each talker its own, two records per RMC
    assert src.status()["dropped_rate"] == {"n2k:129026": 2000 - len(n2k)}
    assert src0183.status()["dropped_rate"] == {"0183:RMC": 2000 - len(rmc) // 2}


def _gnss_packet(seq: int):
    """The canboat 129029 packet (7 frames) with sequence id ``seq``."""
    out = []
    for hexdata in CANBOAT_GNSS_FRAMES:
        data = bytearray.fromhex(hexdata)
        data[0] = (seq << 5) | (data[0] & 0x1F)
        out.append(frame(CANBOAT_GNSS_ID, data.hex()))
    return out


def test_fast_packets_are_admitted_or_dropped_whole():
    pipe, feed, _, src, _ = _feed(10.0)
    packets = 500  # 50 Hz of 129029 for 10 s, interleaved with 129026 at 50 Hz
    for k in range(packets):
        t_s = k / 50.0
        for j, msg in enumerate(_gnss_packet(k % 8)):
            feed.frame(src, msg, "can0", t_s=t_s)
            if j == 3:
                feed.frame(src, cog_sog_frame(0.0, 1.0, k), "can0", t_s=t_s)
    fixes = [r for r in pipe.records if isinstance(r, Position)]
    assert 99 <= len(fixes) <= 103
    assert all(
        r.latitude_rad == pytest.approx(math.radians(42.4913166), abs=1e-9) and r.height_m is not None
        for r in fixes
    )
    rejects = src.decoder.rejects
    assert not [k for k in rejects if "fast_packet" in k], rejects  # no packet cut up
    assert src.status()["dropped_rate"]["n2k:129029"] == packets - len(fixes)  # counted once per packet
    assert 99 <= sum(isinstance(r, SpeedCourse) for r in pipe.records) <= 103


def test_a_new_data_clock_starts_the_bucket_again():
    lim = RateLimiter(1.0)
    assert [lim.admit("k", t, "x") for t in (100.0, 100.1, 100.2, 100.3)] == [True, True, True, False]
    assert lim.admit("k", 0.0, "x")  # a new session's clock from 0
    assert lim.dropped() == {"x": 1}


def test_made_up_kinds_share_one_bucket():
    """A port sending ever new talkers (or a bus of made-up PGNs) cannot grow the limit's
    table without bound: past RATE_MAX_KEYS kinds the rest share one bucket."""
    from gyroservice.aiding.inputs import RATE_MAX_KEYS

    lim = RateLimiter(10.0)
    admitted = sum(lim.admit(f"K{i:06d}", 1.0, "0183:XXX") for i in range(RATE_MAX_KEYS + 1000))
    assert len(lim._keys) == RATE_MAX_KEYS + 1
    assert admitted == RATE_MAX_KEYS + 3  # each known key its first; the shared bucket its burst
    assert lim.dropped() == {"0183:XXX": 997}


def test_a_log_the_limited_feed_wrote_replays_whole(tmp_path):
    pipe, feed, lines, src, _ = _feed(10.0)
    for i in range(2000):
        feed.frame(src, cog_sog_frame(0.1, 2.0, i), "can0", t_s=i / 200.0)
    path = tmp_path / "aiding.log"
    path.write_text("".join(f"{ln}\n" for ln in lines))
    replay_pipe = FakePipe(None)
    rep = ReplayedAiding(replay_pipe, read_aiding_log(path), max_rate_hz=10.0)
    rep.deliver_rest()
    assert [r.t_s for r in replay_pipe.records] == [r.t_s for r in pipe.records]
    assert "nmea2000" not in rep.status() or not rep.status()["nmea2000"]["dropped_rate"]


@pytest.mark.parametrize("value", ["0.0", "51.0", "true", '"10"'])
def test_max_rate_is_a_bounded_number(tmp_path, value):
    cfg = aiding_config_path(tmp_path, "rl", f"[aiding]\nmax_rate_hz = {value}\n")
    with pytest.raises(ConfigError, match="max_rate_hz"):
        load_config(cfg)


def test_max_rate_reaches_the_readers(tmp_path):
    from gyroservice.daemon.aiding import AidingReaders

    cfg = load_config(
        aiding_config_path(
            tmp_path,
            "rl",
            "[aiding]\nmax_rate_hz = 2.0\n[aiding.nmea2000]\nenabled = true\n",
            n2k_enabled=False,
        )
    )
    readers = AidingReaders(cfg, lambda: FakePipe(0.0))
    assert readers.sources["nmea2000"].limiter.rate_hz == 2.0
