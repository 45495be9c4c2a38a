"""End to end: simulator -> pty (KVH 1750 Format A) -> GyroService -> CAN (python-can
virtual) -> independent ``nmea2000`` decoder.

The daemon opens a *symlink* to the pty slave; unplug/replug closes the master and
re-points the symlink at a new pty (a new pty has a new /dev/pts/N name).
"""

from __future__ import annotations

import logging
import math
import threading
import time
import uuid

import numpy as np
import pytest

pytest.importorskip("nmea2000.decoder")

from gyroservice.config import load_config
from gyroservice.drivers import make_driver
from gyroservice.earth import Site
from gyroservice.sim import ImuErrors, Pose, simulate_static
from gyroservice.sim.stream import emit
from tests.helpers.harness import (
    DaemonThread,
    HeadingListener,
    PortAdapter,
    PtyLink,
    angle_diff_deg,
    write_config,
)

RATE = 200.0
DURATION = 20.0  # alignment window, s of data
SPEED = 20.0
TRUE = (0.8, -1.2, 147.5)  # roll, pitch, heading deg
QUANT_DEG = math.degrees(1e-4)  # 127250 heading resolution


@pytest.fixture
def rig(low_noise_dir):
    ALIGNED_SIGMAS.sigmas_deg.clear()
    daemon_log = logging.getLogger("gyroservice.daemon")
    level = daemon_log.level
    daemon_log.setLevel(logging.INFO)  # the aligned record is INFO
    daemon_log.addHandler(ALIGNED_SIGMAS)
    tmp = low_noise_dir  # short path: AF_UNIX limit
    link = PtyLink(str(tmp / "ttyKVH"))
    channel = f"e2e-{uuid.uuid4().hex[:8]}"
    cfg = load_config(
        write_config(
            tmp,
            driver="kvh1750",
            url=link.path,
            rate_hz=RATE,
            channel=channel,
            duration_s=DURATION,
            sensor="lownoise.toml",
            level="WARNING",
            extra='[input.kvh1750]\nformat = "A"\n',
        )
    )
    listener = HeadingListener(channel)
    daemon = DaemonThread(cfg)
    # pyserial flushes the tty's input on open: bytes sent before that are lost (counted frames go missing)
    end = time.monotonic() + 10.0
    while not daemon.service.status_dict()["connected"] and time.monotonic() < end:
        time.sleep(0.02)
    assert daemon.service.status_dict()["connected"], "the daemon never opened the pty"
    yield cfg, link, listener, daemon
    daemon_log.removeHandler(ALIGNED_SIGMAS)
    daemon_log.setLevel(level)
    assert daemon.stop() == 0
    listener.close()
    link.close()


def pose():
    return Pose(Site.from_deg(45.0, 7.0, 100.0), *np.radians(TRUE))


def errors(cfg):
    return ImuErrors.from_profile(cfg.sensor_profile, None)  # noise only: the truth is the pose


class Sender:
    """Streams stationary KVH frames into the pty at SPEED x real time until stopped."""

    def __init__(self, cfg, link, seed=1, data=None):
        self.stop = threading.Event()
        self.error = None
        if data is None:
            blocks = simulate_static(pose(), errors(cfg), RATE, 3600.0, seed=seed, block_s=0.1)

            def target() -> None:
                emit(blocks, "kvh1750", RATE, port=PortAdapter(link), speed=SPEED, stop=self.stop)
        else:

            def target() -> None:
                self._raw(link, data)

        self.t = threading.Thread(target=self._wrap(target), daemon=True)
        self.t.start()

    def _wrap(self, fn):
        def run():
            try:
                fn()
            except OSError as exc:  # pty closed under us (replug)
                self.error = exc

        return run

    def _raw(self, link, data, frame=36):
        per = int(RATE * 0.05) * frame  # 50 ms of data per write
        t0 = time.monotonic()
        for k in range(0, len(data), per):
            if self.stop.is_set():
                return
            due = t0 + (k / frame / RATE) / SPEED
            dt = due - time.monotonic()
            if dt > 0:
                time.sleep(dt)
            link.write(data[k : k + per])

    def halt(self):
        self.stop.set()
        self.t.join(5.0)
        assert not self.t.is_alive()


class AlignedSigmas(logging.Handler):
    """The heading sigma of every alignment the daemon logs (``event=aligned``)."""

    def __init__(self) -> None:
        super().__init__(logging.INFO)
        self.sigmas_deg: list[float] = []

    def emit(self, record: logging.LogRecord) -> None:
        if getattr(record, "event", None) == "aligned":
            self.sigmas_deg.append(float(record.heading_sigma_deg))


ALIGNED_SIGMAS = AlignedSigmas()


def tolerance_deg(daemon):
    """3 sigma of the current solution. A finite capture is silent once sent, and after
    INPUT_SILENT_S the status withdraws the heading and its sigma; then the sigma of the
    latest alignment in the log (refinements only shrink it: conservative)."""
    sigma = daemon.service.status_dict()["heading_sigma_deg"]
    if sigma is None and ALIGNED_SIGMAS.sigmas_deg:
        sigma = ALIGNED_SIGMAS.sigmas_deg[-1]
    assert sigma is not None and 0 < sigma < 1.0
    return 3 * sigma + QUANT_DEG


def test_heading_over_pty_and_can(rig):
    cfg, link, listener, daemon = rig
    s = Sender(cfg, link)
    try:
        h = listener.wait_heading(timeout_s=25.0)
        assert h is not None, f"no heading on the bus; status {daemon.service.status_dict()}"
        st = daemon.service.status_dict()
        assert st["state"] == "ALIGNED" and st["progress"] == 100
        assert st["samples"] >= DURATION * RATE
        assert angle_diff_deg(math.degrees(h), TRUE[2]) == pytest.approx(0, abs=tolerance_deg(daemon))
        assert st["rejects"] == {} and st["motion_events"] == 0
        # every 0xFFFF heading came before the first valid one (never "unaligned" after)
        hs = [v for _, v in listener.headings]
        first = next(i for i, v in enumerate(hs) if v is not None)
        assert all(v is not None for v in hs[first:])
    finally:
        s.halt()


def corrupted_stream(cfg, seconds=26.0, frac=0.05, seed=5):
    """KVH frames with `frac` of them bit-flipped (payload/CRC only) plus garbage bursts."""
    rng = np.random.default_rng(seed)
    enc = make_driver("kvh1750", RATE, {"format": "A"})
    raw = b"".join(enc.encode(b) for b in simulate_static(pose(), errors(cfg), RATE, seconds, seed=seed))
    frames = np.frombuffer(raw, dtype=np.uint8).reshape(-1, 36).copy()
    n = frames.shape[0]
    bad = rng.choice(n, size=int(round(frac * n)), replace=False)
    for i in bad:
        byte = int(rng.integers(4, 36))  # header untouched: the lexer must see a candidate
        frames[i, byte] ^= np.uint8(1 << int(rng.integers(0, 8)))
    out = bytearray()
    bursts = set(rng.choice(n, size=40, replace=False).tolist())
    for i in range(n):
        if i in bursts:
            g = rng.integers(0, 256, size=int(rng.integers(1, 200)), dtype=np.uint8)
            out += bytes(g[g != 0xFE])  # no header can start inside the garbage
        out += frames[i].tobytes()
    return bytes(out), n, len(bad)


def test_corrupted_frames_and_garbage(rig):
    cfg, link, listener, daemon = rig
    data, n, n_bad = corrupted_stream(cfg)
    assert n_bad == round(0.05 * n)
    s = Sender(cfg, link, data=data)
    try:
        h = listener.wait_heading(timeout_s=25.0)
        assert h is not None, f"no heading; status {daemon.service.status_dict()}"
        assert angle_diff_deg(math.degrees(h), TRUE[2]) == pytest.approx(0, abs=tolerance_deg(daemon))
        end = time.monotonic() + 10.0
        while daemon.service.status_dict()["frames_ok"] < n - n_bad and time.monotonic() < end:
            time.sleep(0.05)
        st = daemon.service.status_dict()
        assert st["frames_ok"] == n - n_bad
        assert st["rejects"] == {"crc": n_bad}
        assert st["bytes_skipped"] > 0 and st["gaps"] > 0
        assert daemon.alive
    finally:
        s.halt()


def test_unplug_replug_reconnects_and_resumes(rig):
    cfg, link, listener, daemon = rig
    s = Sender(cfg, link, seed=2)
    h1 = listener.wait_heading(timeout_s=25.0)
    assert h1 is not None
    s.halt()
    link.unplug()
    end = time.monotonic() + 5.0
    while daemon.service.status_dict()["connected"] and time.monotonic() < end:
        time.sleep(0.02)
    st = daemon.service.status_dict()
    assert not st["connected"] and st["state"] == "WAITING_STATIONARY" and st["heading_deg"] is None
    assert daemon.alive
    time.sleep(0.3)  # a few failed reconnect attempts against the missing device
    link.replug()
    t_replug = time.monotonic()
    s2 = Sender(cfg, link, seed=3)
    try:
        h2 = listener.wait_heading(timeout_s=25.0, after_s=t_replug + 0.1)
        st = daemon.service.status_dict()
        assert h2 is not None, f"no heading after replug; status {st}"
        assert st["connected"] and st["reconnects"] == 1 and st["state"] == "ALIGNED"
        assert angle_diff_deg(math.degrees(h2), TRUE[2]) == pytest.approx(0, abs=tolerance_deg(daemon))
    finally:
        s2.halt()


def test_input_silence_restarts_the_alignment(rig):
    """A live input that stops for longer than INPUT_SILENCE_RESTART_S (the unit may have
    been moved unseen) withdraws the heading and aligns again from scratch."""
    from gyroservice.daemon.input import INPUT_SILENCE_RESTART_S

    cfg, link, listener, daemon = rig
    s = Sender(cfg, link)
    try:
        assert listener.wait_heading(timeout_s=25.0) is not None
    finally:
        s.halt()
    time.sleep(INPUT_SILENCE_RESTART_S + 0.7)
    t_resume = time.monotonic()
    s = Sender(cfg, link, seed=2)
    try:
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and "silent" not in str(
            daemon.service.status_dict()["last_restart_reason"]
        ):
            time.sleep(0.01)
        st = daemon.service.status_dict()
        assert "silent" in str(st["last_restart_reason"])
        deadline = time.monotonic() + 25.0
        while time.monotonic() < deadline and daemon.service.status_dict()["state"] != "ALIGNED":
            time.sleep(0.05)
        assert daemon.service.status_dict()["state"] == "ALIGNED"
        # the restart withdrew the heading (0xFFFF on the bus) until the new window was full
        # (the status is read in-process: the frame sent at the alignment may still be in flight)
        assert listener.wait_heading(timeout_s=2.0, after_s=t_resume) is not None
        after = [v for t, v in list(listener.headings) if t > t_resume]
        assert any(v is None for v in after) and after[-1] is not None
    finally:
        s.halt()
