"""The daemon as a process: SIGTERM -> exit 0 within 2 s; sd_notify READY/STATUS/STOPPING;
and the status socket (in-process), including reconnect to a file that appears late."""

from __future__ import annotations

import contextlib
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

import pytest

from gyroservice.config import load_config
from gyroservice.earth import Site
from gyroservice.sim import ImuErrors, Pose, simulate_static
from gyroservice.sim.stream import emit
from tests.helpers.daemon_proc import Notifications, wait_status
from tests.helpers.harness import DaemonThread, PortAdapter, PtyLink, write_config

RATE = 100.0


def _tmp() -> Path:
    return Path(tempfile.mkdtemp(prefix="gslc-", dir="/tmp"))


@pytest.mark.parametrize("with_data", [True, False], ids=["streaming", "device-missing"])
def test_sigterm_exits_0_within_2s(with_data):
    d = _tmp()
    link = PtyLink(str(d / "tty")) if with_data else None
    url = link.path if with_data else str(d / "no-such-tty")
    cfg_path = write_config(
        d,
        driver="fog100",
        url=url,
        rate_hz=RATE,
        channel=f"lc-{uuid.uuid4().hex[:6]}",
        duration_s=30.0,
        sensor="fog100",
        level="INFO",
        reconnect_max_s=5.0,
    )
    notes = Notifications(d / "notify.sock")  # read as they come: the queue holds only 10
    notify_path = notes.path
    env = dict(os.environ, NOTIFY_SOCKET=notify_path, WATCHDOG_USEC="400000", PYTHONUNBUFFERED="1")
    env.pop("WATCHDOG_PID", None)
    proc = subprocess.Popen(
        [sys.executable, "-m", "gyroservice", "run", "--config", str(cfg_path)],
        env=env,
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
    )
    stop = threading.Event()
    sender = None
    try:
        if with_data:
            cfg = load_config(cfg_path)
            pose = Pose(Site.from_deg(45, 7, 100), 0.0, 0.0, 1.0)
            blocks = simulate_static(
                pose, ImuErrors.from_profile(cfg.sensor_profile, None), RATE, 3600, block_s=0.1
            )
            sender = threading.Thread(target=lambda: _emit_quiet(blocks, link, stop), daemon=True)
            sender.start()
            wait_status(d / "status.sock", lambda s: s["samples"] > 200 and s["connected"], proc=proc)
        else:
            st = wait_status(d / "status.sock", lambda s: s["input_error"] is not None, proc=proc)
            assert not st["connected"] and "no-such-tty" in st["input_error"]
            time.sleep(1.0)  # into a longer backoff sleep
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=5.0)
        elapsed = time.monotonic() - t0
        assert rc == 0, proc.stderr.read()
        assert elapsed < 2.0
        assert not (d / "status.sock").exists()
        time.sleep(0.1)  # the last datagrams on their way to the reader thread
        msgs = notes.texts()
        joined = "\n".join(msgs)
        assert "READY=1" in joined and "STOPPING=1" in joined and "WATCHDOG=1" in joined
        assert msgs.index(next(m for m in msgs if "STOPPING=1" in m)) == len(msgs) - 1
    finally:
        stop.set()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if sender is not None:
            sender.join(2.0)
        if link is not None:
            link.close()
        notes.close()


def _emit_quiet(blocks, link, stop):
    with contextlib.suppress(OSError):
        emit(blocks, "fog100", RATE, port=PortAdapter(link), speed=5.0, stop=stop)


def test_status_socket_and_late_file():
    """File transport: the capture is missing at start (retry with backoff), appears, is
    read as fast as it goes; the status socket reports the result."""
    from gyroservice.drivers import make_driver

    d = _tmp()
    cap = d / "cap.bin"
    cfg = load_config(
        write_config(
            d,
            driver="fog100",
            url=str(cap),
            transport="file",
            rate_hz=RATE,
            channel=f"st-{uuid.uuid4().hex[:6]}",
            duration_s=30.0,
            sensor="fog100",
            level="WARNING",
        )
    )
    daemon = DaemonThread(cfg)
    try:
        sock = cfg.status.socket
        st = wait_status(sock, lambda s: s["input_error"] is not None, timeout_s=10)
        expected_keys = {
            "state",
            "progress",
            "input_rate_hz",
            "samples",
            "rejects",
            "heading_deg",
            "heading_sigma_deg",
            "last_motion_reason",
            "uptime_s",
            "motion_events",
            "connected",
        }
        assert expected_keys <= set(st)
        assert st["state"] == "WAITING_STATIONARY" and st["progress"] == 0 and st["samples"] == 0
        assert st["heading_deg"] is None and st["heading_sigma_deg"] is None and not st["connected"]
        # the capture appears: 40 s of FOG100 data at a known heading
        yaw = 211.0
        pose = Pose(Site.from_deg(45, 7, 100), math.radians(0.5), math.radians(-0.4), math.radians(yaw))
        err = ImuErrors.from_profile(cfg.sensor_profile, None)
        enc = make_driver("fog100", RATE, {})
        data = b"".join(enc.encode(b) for b in simulate_static(pose, err, RATE, 40.0, seed=4))
        (d / "cap.tmp").write_bytes(data[:-10] + b"\x00" * 10)  # the last frame is damaged
        os.replace(d / "cap.tmp", cap)  # appears atomically (an empty file would be a 0-byte capture)
        st = wait_status(sock, lambda s: s["samples"] >= 3999 and not s["connected"], timeout_s=15)
        assert st["samples"] == 3999
        assert st["state"] == "ALIGNED" and st["progress"] == 100
        assert st["rejects"] == {"crc": 1}
        assert abs((st["heading_deg"] - yaw + 180) % 360 - 180) < 3 * st["heading_sigma_deg"]
        assert 0 < st["heading_sigma_deg"] < 1
        assert st["motion_events"] == 0 and st["last_motion_reason"] is None
        assert st["uptime_s"] > 0 and st["input_rate_hz"] >= 0
        # the CLI client prints it too
        from gyroservice.cli import main

        assert main(["status", "--socket", sock, "--json"]) == 0
        assert main(["status", "--socket", str(d / "nothing.sock")]) == 1
    finally:
        assert daemon.stop() == 0
