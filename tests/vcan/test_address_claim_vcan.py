"""Two daemons on one NMEA 2000 bus, on the kernel's CAN stack (vcan): address-claim contention.

Two ``gyroservice run`` processes with the same preferred source address (128) and NAMEs
that differ only in the unique number start together on one bus (vcan1), both reading
the same can-imu recording from vcan0. ISO 11783-5: both claim 128 (60928); the lower NAME
keeps it and re-asserts, the higher one claims the next free address (129). A raw socket
watches the bus: the claims are decoded here from the 8 data bytes (the NAME is the frame's
little-endian 64-bit payload, its low 21 bits the unique number), not with our codec.

Afterwards both keep publishing 127250 from their own address, and nothing is lost: over
a window after the last claim each source's 127250 SIDs are consecutive (the publisher
increments the SID once per 127250 it sends, so a gap is a frame sent and not received),
and each source sends at its configured 10 Hz (100 ms grid) within what a loaded TCG guest
allows.
"""

from __future__ import annotations

import itertools
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import can
import pytest

from tests.vcan.test_daemon_vcan import (  # noqa: F401  (imu_log: a fixture used by name)
    REPO,
    Player,
    imu_log,
    wait_for,
    write_config,
)

pytestmark = pytest.mark.vcan

PGN_ADDRESS_CLAIM = 60928
PGN_VESSEL_HEADING = 127250
PREFERRED = 128
UNIQUE = {"low": 1001, "high": 1002}  # the lower NAME keeps the preferred address
HEADING_RATE_HZ = 10.0  # 127250 every 100 ms
WINDOW_S = 6.0
SID_CYCLE = 253  # SIDs cycle 0..252
STARTUP_TIMEOUT_S = 180.0  # two daemons importing numpy in a TCG guest


def _pgn(can_id: int) -> int:
    pf = (can_id >> 16) & 0xFF
    pgn = (can_id >> 8) & 0x3FFFF
    return pgn & 0x3FF00 if pf < 240 else pgn  # PDU1: the PS byte is a destination


class BusWatch:
    """Every 60928 and 127250 on ``channel`` (kernel filters), with monotonic receive times."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(
            interface="socketcan",
            channel=channel,
            can_filters=[
                {"can_id": PGN_ADDRESS_CLAIM << 8, "can_mask": 0x3FF00 << 8, "extended": True},
                {"can_id": PGN_VESSEL_HEADING << 8, "can_mask": 0x3FFFF << 8, "extended": True},
            ],
        )
        from gyroservice.canbus import enlarge_rcvbuf

        enlarge_rcvbuf(self.bus)
        self.claims: list[tuple[float, int, int]] = []  # (t, source, NAME)
        self.headings: list[tuple[float, int, int]] = []  # (t, source, SID)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bus-watch", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(0.1)
            if msg is None or not msg.is_extended_id:
                continue
            pgn, src, t = _pgn(msg.arbitration_id), msg.arbitration_id & 0xFF, time.monotonic()
            if pgn == PGN_ADDRESS_CLAIM and len(msg.data) == 8:
                self.claims.append((t, src, int.from_bytes(bytes(msg.data), "little")))
            elif pgn == PGN_VESSEL_HEADING and len(msg.data) >= 1:
                self.headings.append((t, src, msg.data[0]))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.bus.shutdown()

    def last_claim_by_unique(self) -> dict[int, int]:
        """unique number -> the source address of its latest claim."""
        out: dict[int, int] = {}
        for _, src, name in self.claims:
            out[name & 0x1FFFFF] = src
        return out


def _config(d: Path, vcan0: str, vcan1: str, sock_dir: Path, unique: int) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    p = write_config(d, input_channel=vcan0, output_channel=vcan1, sock_dir=sock_dir)
    text = p.read_text()
    assert "bitrate = 250000\n" in text
    p.write_text(
        text.replace(
            "bitrate = 250000\n",
            f"bitrate = 250000\nsource_address = {PREFERRED}\nunique_number = {unique}\n",
        )
    )
    return p


def test_two_daemons_with_one_preferred_address_settle_on_two_and_lose_nothing(
    imu_log,  # noqa: F811  (the fixture imported above)
    vcan0,
    vcan1,
    tmp_path,
):
    # the status sockets under $TMPDIR (the VM's tmpfs): a unix socket cannot be bound on
    # the 9p file system the VM shares /tmp over
    sock_root = Path(tempfile.mkdtemp(prefix="gs-"))
    cfgs = {k: _config(tmp_path / k, vcan0, vcan1, sock_root / k, u) for k, u in UNIQUE.items()}
    for k in UNIQUE:
        (sock_root / k).mkdir()
    watch = BusWatch(vcan1)
    procs: dict[str, subprocess.Popen[str]] = {}
    player = None
    try:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        env.pop("NOTIFY_SOCKET", None)
        for k, cfg in cfgs.items():  # started together: both claim 128 within the settle time
            procs[k] = subprocess.Popen(
                [sys.executable, "-m", "gyroservice", "run", "--config", str(cfg)],
                cwd=REPO,
                env=env,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
        player = Player(imu_log, vcan0).start()

        def settled() -> bool:
            last = watch.last_claim_by_unique()
            sources = {src for _, src, _ in watch.headings}
            return len(last) == 2 and len(set(last.values())) == 2 and set(last.values()) <= sources

        def settled_or_exited() -> bool:
            return settled() or any(p.poll() is not None for p in procs.values())

        wait_for(settled_or_exited, STARTUP_TIMEOUT_S)
        startup = (
            watch.claims,
            sorted({src for _, src, _ in watch.headings}),
            {k: p.poll() for k, p in procs.items()},
        )
        ok_start = settled()
        if ok_start:
            t_settled = max(t for t, _, _ in watch.claims)
            time.sleep(1.0 + WINDOW_S)
        running = {k: p.poll() for k, p in procs.items()}
        claims, headings = list(watch.claims), list(watch.headings)
    finally:
        if player is not None:
            player.stop()
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        outs = {k: p.communicate(timeout=60) for k, p in procs.items()}
        watch.close()
        shutil.rmtree(sock_root, ignore_errors=True)

    errs = {k: out[1][-3000:] for k, out in outs.items()}
    assert ok_start, (startup, errs)
    assert all(code is None for code in running.values()), (running, errs)  # both ran to the end
    for k, p in procs.items():
        assert p.returncode == 0, (k, p.returncode, errs[k])
        assert "Traceback" not in outs[k][1], outs[k][1][-3000:]

    # the contention happened on the bus: both NAMEs claimed 128 ...
    by_unique = {u: [src for _, src, name in claims if name & 0x1FFFFF == u] for u in UNIQUE.values()}
    assert PREFERRED in by_unique[UNIQUE["low"]] and PREFERRED in by_unique[UNIQUE["high"]], claims
    # ... and settled on two: the lower NAME keeps 128, the higher one took the next free address
    last = {u: srcs[-1] for u, srcs in by_unique.items()}
    assert last == {UNIQUE["low"]: PREFERRED, UNIQUE["high"]: PREFERRED + 1}, claims
    # no claim since the window began (nothing kept fighting)
    window_start = t_settled + 1.0
    assert all(t < window_start for t, _, _ in claims)

    # both publish 127250 from their own address, consecutive SIDs, at the configured rate
    in_window = [(t, src, sid) for t, src, sid in headings if window_start <= t <= window_start + WINDOW_S]
    assert {src for _, src, _ in in_window} == {PREFERRED, PREFERRED + 1}, sorted(
        {s for _, s, _ in in_window}
    )
    t_first_claim = min(t for t, _, _ in claims)
    print(  # the figures for the report (pytest -rP shows them)
        f"claims: {[(src, name & 0x1FFFFF) for _, src, name in claims]}, settled "
        f"{t_settled - t_first_claim:.2f} s after the first; 127250 in {WINDOW_S} s: "
        + ", ".join(f"{src}: {sum(s == src for _, s, _ in in_window)}" for src in (PREFERRED, PREFERRED + 1))
    )
    for src in (PREFERRED, PREFERRED + 1):
        sids = [sid for _, s, sid in in_window if s == src]
        gaps = [(a, b) for a, b in itertools.pairwise(sids) if b != (a + 1) % SID_CYCLE]
        assert gaps == [], (src, gaps, sids)
        expected = HEADING_RATE_HZ * WINDOW_S
        # the 100 ms grid, with room for a loaded TCG guest's stalls (which delay, not drop)
        assert 0.7 * expected <= len(sids) <= expected + 2, (src, len(sids), expected)
