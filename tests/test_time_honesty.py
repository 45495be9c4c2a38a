"""Time honesty: after a stall (the process stopped, a disk blocked, a VM suspended) longer
than the publish interval, the first outputs do not carry the pre-freeze heading as valid;
they are invalid until fresh samples have come, and the status says how old the heading is
(``heading_age_s``). A real daemon process, SIGSTOP / SIGCONT, the bus read back from the
candump log of every NMEA 2000 frame it sent; and the data clock's rule on its own."""

from __future__ import annotations

import os
import signal
import time
import uuid

import pytest

from gyroservice.daemon.input import STALL_AFTER_S, DataClock
from gyroservice.daemon.status import query_status
from gyroservice.wire.candump import parse_line
from gyroservice.wire.nmea2000 import PGN_VESSEL_HEADING, decode_fix, parse_can_id
from tests.helpers.daemon_proc import DaemonProc, FogFeeder, wait_status
from tests.helpers.harness import PtyLink, write_config

STOP_S = 2.0


def _headings(log_path) -> list[tuple[float, float | None]]:
    """(wall time s, heading rad or None) of every 127250 in a candump log."""
    out = []
    for line in log_path.read_text().splitlines():
        try:
            msg = parse_line(line)
        except ValueError:
            continue  # a line being written
        if parse_can_id(msg.arbitration_id).pgn != PGN_VESSEL_HEADING:
            continue
        fix = decode_fix(msg.arbitration_id, bytes(msg.data))
        if fix is not None:
            out.append((msg.timestamp, fix.values["heading"]))
    return out


def test_the_first_heading_after_a_stall_is_not_valid(short_dir):
    link = PtyLink(str(short_dir / "tty"))
    log = short_dir / "n2k.log"
    cfg = write_config(
        short_dir,
        driver="fog100",
        url=link.path,
        rate_hz=100.0,
        channel=f"th-{uuid.uuid4().hex[:8]}",
        duration_s=5.0,
        n2k_log=str(log),
    )
    sock = short_dir / "status.sock"
    daemon = DaemonProc(cfg, short_dir)
    feeder = FogFeeder(link, speed=1.0)  # real time: the unit keeps sending while the daemon is stopped
    try:
        st = wait_status(sock, lambda s: s["ths_mode"] == "A" and s["heading_deg"] is not None, 60.0, daemon)
        assert st["heading_age_s"] is not None and st["heading_age_s"] < STALL_AFTER_S, st
        time.sleep(0.5)
        before = [h for _, h in _headings(log)]
        assert before and before[-1] is not None  # the heading went out before the stall
        t_stop = time.time()
        os.kill(daemon.proc.pid, signal.SIGSTOP)
        time.sleep(STOP_S)
        os.kill(daemon.proc.pid, signal.SIGCONT)
        first = query_status(str(sock))  # the first status after the stall
        assert first["ths_mode"] != "A" and first["heading_deg"] is None, first
        assert first["heading_age_s"] is not None, first  # (how much backlog is read by then varies)
        # fresh samples: the heading back, and young again
        again = wait_status(
            sock, lambda s: s["ths_mode"] == "A" and s["heading_deg"] is not None, 20.0, daemon
        )
        assert again["heading_age_s"] < STALL_AFTER_S, again
        # the stall is not an input silence: the alignment went on (no restart, same state)
        assert again["restarts"] == st["restarts"] and again["state"] == st["state"], again
        time.sleep(0.3)
        after = [(t, h) for t, h in _headings(log) if t > t_stop + STOP_S / 2]  # sent after SIGCONT
        assert after, "no 127250 after the stall"
        assert after[0][1] is None, after[:5]  # the first one: heading not available
        assert any(h is not None for _, h in after), after  # and valid again once fresh samples came
        daemon.proc.send_signal(signal.SIGTERM)
        assert daemon.wait() == 0
    finally:
        feeder.halt()
        daemon.close()
        link.close()
    assert "Traceback" not in daemon.stderr
    assert "stalled for" in daemon.stderr
    assert any("STATUS=stalled " in m for m in daemon.notes.texts())  # sd_notify said so too


def test_data_clock_stall_rule():
    """The rule alone, on made-up times (host s, data s): a poll gap or a read lagging the
    data's pace by more than STALL_AFTER_S starts a stall; a current read ends it."""
    c = DataClock()
    for k in range(10):  # reads that come as their data does, polls every 50 ms
        t = 100.0 + 0.1 * k
        c.tick(t)
        assert not c.read(t - 0.09, t, t - 50.0)
    assert c.stall_s(100.95) is None and c.age_s(100.95, 100.9 - 50.0) == pytest.approx(0.05)
    # frozen 2 s: overdue at once, a stall at the next poll round
    assert c.stall_s(102.95) == pytest.approx(2.05)
    assert c.tick(102.95) == pytest.approx(2.05)
    # the backlog comes at once (no wait) and lags: still stalled
    assert not c.read(102.95, 102.951, 51.0)
    assert c.stall_s(102.96) is not None
    # a read that had to wait for the port, started after the stall was seen: fresh, even
    # though samples were lost in the stall (its data still 1 s behind the old pace)
    assert c.read(102.97, 103.05, 52.0) and c.stall_s(103.06) is None
    assert c.age_s(103.06, 52.0) == pytest.approx(0.01)
    # a file has no pace: never stalled
    f = DataClock(live=False)
    f.tick(0.0)
    f.read(0.0, 0.001, 10.0)
    assert f.tick(5.0) is None and f.stall_s(10.0) is None


def test_a_source_slower_than_the_host_clock_is_not_stalled_for_ever():
    """A source whose data runs 20 % slower than the host's clock (a player on a loaded
    machine) lags more and more against any fixed mapping without being behind: reads come
    as its data does (no backlog). It may be judged stalled for a moment, never for longer
    than the rule's own bound (STALL_AFTER_S after its lag stopped shrinking, plus a read)."""
    c = DataClock()
    longest = stalled_since = 0.0
    was = False
    for k in range(600):  # 60 s of reads every 0.1 s of host time, 0.08 s of data each
        t = 100.0 + 0.1 * k
        c.tick(t)
        c.read(t - 0.001, t, 0.08 * k)  # no wait: the read's data was there when it came
        now = c.stall_s(t) is not None
        if now and not was:
            stalled_since = t
        if now:
            longest = max(longest, t - stalled_since)
        was = now
    assert longest <= STALL_AFTER_S + 0.1 + 1e-9, longest
