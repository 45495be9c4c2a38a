"""End to end: simulator -> pty (KVH 1750 Format A) -> GyroService -> NMEA 0183 on a
second pty -> sentences read back and checked here.

The daemon opens the output pty's slave as its ``[output.nmea0183] url`` (a serial-like
device, as /dev/ttyUSB0 in the field); the test reads the master side, time-stamps every
CRLF-terminated line and checks, with the daemon's own state sampled alongside:

* before the first alignment (no input, then ALIGNING): ``$HETHS,,V``, ``$HEHDT,,T`` and
  ``$HEROT,,V`` only, every checksum valid (``parse_sentence`` and an XOR computed here;
  pynmea2 as well when it is installed);
* once ALIGNED: THS mode A within 4 sigma + 0.1 deg of the simulated heading, HDT the same
  value, the value the daemon reports; ROT ~ 0 deg/min (stationary, Earth rate removed),
  valid from the first aligned cycle on;
* THS at ``rate_hz`` over a few seconds of wall time, THS, HDT, ROT in that order each cycle;
* the input stopping withdraws the heading (stale after 1 s), and a clean shutdown
  (``DaemonThread.stop() == 0``) closes the port: nothing more arrives.
"""

from __future__ import annotations

import os
import re
import select
import threading
import time
import tty
import uuid
from functools import reduce

import numpy as np
import pytest

from gyroservice.config import load_config
from gyroservice.earth import Site
from gyroservice.sim import ImuErrors, Pose, simulate_static
from gyroservice.sim.stream import emit
from gyroservice.wire.nmea0183 import parse_sentence
from tests.helpers.harness import DaemonThread, PortAdapter, PtyLink, angle_diff_deg, write_config

try:  # an independent parser, when available (not a dependency of the project)
    import pynmea2
except ImportError:  # pragma: no cover - depends on the environment
    pynmea2 = None

RATE = 200.0  # IMU samples/s
DURATION = 20.0  # alignment window, s of data
SPEED = 10.0  # x real time: ~2 s of wall time in ALIGNING, so some V cycles come with data flowing
TRUE = (0.8, -1.2, 147.5)  # roll, pitch, heading deg
RATE_0183 = 5.0  # THS+HDT+ROT cycles per second
BAUD_0183 = 4800
PRINT_RES_DEG = 0.1  # THS/HDT print one decimal
RATE_WINDOW_S = 3.0  # wall seconds over which the sentence rate is measured
STALE_AFTER_S = 1.0  # publisher.STALE_AFTER_S: no update for this long -> n/a

LINE_RE = re.compile(rb"^\$(?P<body>[^$*\r\n]+)\*(?P<cs>[0-9A-F]{2})$")


# ---------------------------------------------------------------- harness
class NmeaReader:
    """Reads the master side of the daemon's output pty; keeps (monotonic_s, line bytes)
    for every CRLF-terminated line, and the raw bytes."""

    def __init__(self, master_fd: int) -> None:
        self.fd = master_fd
        self.lines: list[tuple[float, bytes]] = []
        self.raw = bytearray()
        self._buf = b""
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self._t = threading.Thread(target=self._run, name="nmea0183-reader", daemon=True)
        self._t.start()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                r, _, _ = select.select([self.fd], [], [], 0.02)
                if not r:
                    continue
                try:
                    data = os.read(self.fd, 4096)
                except OSError:  # EIO: slave side closed by everyone
                    return
                now = time.monotonic()
                with self._lock:
                    self.raw += data
                    self._buf += data
                    *done, self._buf = self._buf.split(b"\r\n")
                    self.lines.extend((now, ln) for ln in done)
        except BaseException as exc:  # pragma: no cover - surfaced by the test
            self.error = exc

    def snapshot(self) -> list[tuple[float, bytes]]:
        with self._lock:
            return list(self.lines)

    @property
    def partial(self) -> bytes:
        with self._lock:
            return self._buf

    def bytes_read(self) -> int:
        with self._lock:
            return len(self.raw)

    def wait(self, pred, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if pred(self.snapshot()):
                return True
            time.sleep(0.02)
        return pred(self.snapshot())

    def close(self) -> None:
        self._stop.set()
        self._t.join(2.0)


class StatusSampler:
    """Samples ``status_dict()`` every few ms: (monotonic_s, state, heading_deg, sigma_deg)."""

    def __init__(self, service, period_s: float = 0.01) -> None:
        self.service = service
        self.period_s = period_s
        self.samples: list[tuple[float, str, float | None, float | None]] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, name="status-sampler", daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            st = self.service.status_dict()
            self.samples.append((time.monotonic(), st["state"], st["heading_deg"], st["heading_sigma_deg"]))
            time.sleep(self.period_s)

    def snapshot(self):
        return list(self.samples)

    def close(self) -> None:
        self._stop.set()
        self._t.join(2.0)


class Sender:
    """Streams stationary KVH 1750 frames into the input pty at SPEED x real time."""

    def __init__(self, cfg, link: PtyLink, seed: int = 1) -> None:
        self.stop = threading.Event()
        self.error: BaseException | None = None
        pose = Pose(Site.from_deg(45.0, 7.0, 100.0), *np.radians(TRUE))
        errors = ImuErrors.from_profile(cfg.sensor_profile, None)  # noise only: the truth is the pose
        blocks = simulate_static(pose, errors, RATE, 3600.0, seed=seed, block_s=0.1)
        self._t = threading.Thread(target=self._run, args=(blocks, link), name="kvh-sender", daemon=True)
        self._t.start()

    def _run(self, blocks, link) -> None:
        try:
            emit(blocks, "kvh1750", RATE, port=PortAdapter(link), speed=SPEED, stop=self.stop)
        except OSError as exc:  # pragma: no cover - pty closed under us
            self.error = exc

    def halt(self) -> None:
        self.stop.set()
        self._t.join(5.0)
        assert not self._t.is_alive(), "simulator thread did not stop"


def xor_checksum_ok(line: bytes) -> list[str]:
    """Independent of gyroservice: framing, XOR of the bytes between $ and *, fields."""
    m = LINE_RE.match(line)
    assert m, f"malformed sentence {line!r}"
    cs = reduce(lambda a, b: a ^ b, m.group("body"), 0)
    assert int(m.group("cs"), 16) == cs, f"bad checksum in {line!r} (XOR = {cs:02X})"
    assert b"nan" not in line.lower() and b"inf" not in line.lower(), line
    return m.group("body").decode("ascii").split(",")


def parse(line: bytes) -> list[str]:
    """Fields of ``line``, checksum verified three ways (two when pynmea2 is missing)."""
    fields = xor_checksum_ok(line)
    text = line.decode("ascii")
    assert parse_sentence(text) == fields, text
    if pynmea2 is not None:
        assert pynmea2.NMEASentence.checksum(text[1 : text.rindex("*")]) == int(text[-2:], 16), text
        try:
            msg = pynmea2.parse(text)  # raises ChecksumError on a mismatch
        except pynmea2.SentenceTypeError:  # a sentence type this pynmea2 does not know
            pass
        else:
            assert msg.talker == fields[0][:2] and msg.sentence_type == fields[0][2:], text
            assert list(msg.data) == fields[1:], text
    return fields


@pytest.fixture
def rig(low_noise_dir):
    tmp = low_noise_dir
    link = PtyLink(str(tmp / "ttyKVH"))
    out_master, out_slave = os.openpty()
    tty.setraw(out_slave)  # pyserial sets raw mode too; no CRLF mangling before it opens
    out_path = os.ttyname(out_slave)
    channel = f"e2e0183-{uuid.uuid4().hex[:8]}"
    extra = (
        '[input.kvh1750]\nformat = "A"\n\n'
        f'[output.nmea0183]\nenabled = true\nurl = "{out_path}"\nbaudrate = {BAUD_0183}\n'
        f'rate_hz = {RATE_0183}\ntalker = "HE"\n'
    )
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
            extra=extra,
        )
    )
    assert cfg.output.nmea0183.enabled and cfg.output.nmea0183.url == out_path
    reader = NmeaReader(out_master)  # before the daemon: every byte it writes is seen
    daemon = DaemonThread(cfg)
    sampler = StatusSampler(daemon.service)
    yield cfg, link, reader, sampler, daemon
    try:
        daemon.stop()  # the test stops it itself; this is for a test that failed early
    finally:
        sampler.close()
        reader.close()
        for fd in (out_master, out_slave):
            os.close(fd)
        link.close()


def _ths(lines):
    return [(t, ln) for t, ln in lines if ln.startswith(b"$HETHS,")]


def _valid_ths(lines):
    return [(t, ln) for t, ln in _ths(lines) if ln.endswith(b",A*" + ln[-2:])]


def test_nmea0183_sentences_end_to_end(rig):
    cfg, link, reader, sampler, daemon = rig
    t_start = time.monotonic()

    # ---- no input yet: the writer already runs, with n/a fields
    assert reader.wait(lambda ls: len(_ths(ls)) >= 3, timeout_s=3.0), (
        f"no NMEA 0183 output from the daemon: {reader.snapshot()!r}"
    )

    sender = Sender(cfg, link)
    try:
        assert reader.wait(lambda ls: len(_valid_ths(ls)) >= 1, timeout_s=15.0), (
            f"no valid THS; status {daemon.service.status_dict()}; last lines {reader.snapshot()[-6:]!r}"
        )
        t_first_valid = _valid_ths(reader.snapshot())[0][0]
        # ---- rate window, with data still flowing (the heading goes stale without it)
        t_win0 = t_first_valid + 0.3
        t_win1 = t_win0 + RATE_WINDOW_S
        time.sleep(max(0.0, t_win1 + 0.15 - time.monotonic()))
        st_aligned = daemon.service.status_dict()
        t_halt = time.monotonic()
    finally:
        sender.halt()
    assert sender.error is None, sender.error

    # ---- input stops: the heading is withdrawn once the last update is stale
    stale_by = t_halt + STALE_AFTER_S + 1.5
    assert reader.wait(
        lambda ls: any(t > t_halt and ln.startswith(b"$HETHS,,V*") for t, ln in ls),
        timeout_s=stale_by - time.monotonic(),
    ), "heading still valid after the input stopped"

    # ---- clean shutdown, and the port goes quiet
    assert daemon.stop() == 0
    assert not daemon.alive
    assert daemon.stop() == 0  # a second stop (systemd and a signal, say) is harmless
    n_at_stop = reader.bytes_read()
    time.sleep(3 / RATE_0183)
    assert reader.bytes_read() == n_at_stop, "sentences still written after the daemon stopped"
    t_end = time.monotonic()
    sampler.close()
    reader.close()
    assert reader.error is None, reader.error

    lines = reader.snapshot()
    status = sampler.snapshot()
    assert reader.partial == b"", f"partial sentence at the end: {reader.partial!r}"

    # ---- every line: framing + checksum, three ways; CRLF-terminated with nothing between
    assert bytes(reader.raw) == b"".join(ln + b"\r\n" for _, ln in lines)
    parsed = [(t, parse(ln)) for t, ln in lines]
    # ---- THS, HDT, ROT in that order each cycle, from the daemon's first write to its last
    kinds = [f[0] for _, f in parsed]
    n_cycles = len(kinds) // 3
    assert kinds == ["HETHS", "HEHDT", "HEROT"] * n_cycles, f"sentence order: {kinds[:12]} ..."
    cycles = [
        (parsed[3 * k][0], parsed[3 * k][1], parsed[3 * k + 1][1], parsed[3 * k + 2][1])
        for k in range(n_cycles)
    ]
    for _, ths, hdt, rot in cycles:
        assert len(ths) == 3 and len(hdt) == 3 and len(rot) == 3, (ths, hdt, rot)
        assert ths[2] in ("A", "V") and hdt[2] == "T" and rot[2] in ("A", "V"), (ths, hdt, rot)
        assert (ths[1] == "") == (ths[2] == "V"), ths
        assert hdt[1] == ths[1], f"HDT {hdt} differs from THS {ths}"
        assert (rot[1] == "") == (rot[2] == "V"), rot

    # ---- before the first alignment: n/a only (and some of it while ALIGNING, with data)
    t_not_aligned = max(t for t, state, _, _ in status if state != "ALIGNED" and t < t_halt)
    aligning = [t for t, state, _, _ in status if state == "ALIGNING"]
    assert aligning, "the daemon was never seen ALIGNING"
    before = [c for c in cycles if c[0] <= t_not_aligned]
    assert len(before) >= 5, f"only {len(before)} cycles before the alignment"
    for _, ths, hdt, rot in before:
        assert ths == ["HETHS", "", "V"], f"THS {ths} before the daemon was aligned"
        assert hdt == ["HEHDT", "", "T"], f"HDT {hdt} before the daemon was aligned"
        assert rot == ["HEROT", "", "V"], f"ROT {rot} before the daemon was aligned"
    n_before_aligning = sum(1 for c in before if c[0] >= aligning[0])
    assert n_before_aligning >= 3, f"only {n_before_aligning} n/a cycles seen while ALIGNING"

    # ---- aligned, input flowing: valid and accurate
    aligned = [c for c in cycles if t_first_valid <= c[0] <= t_halt]
    assert aligned and all(c[1][2] == "A" for c in aligned), (
        f"heading not valid throughout the aligned run: {[c[1] for c in aligned if c[1][2] != 'A'][:3]}"
    )
    sigmas = [s for t, state, _, s in status if state == "ALIGNED" and t <= t_halt]
    assert sigmas and all(s is not None and 0 < s < 1.0 for s in sigmas), sigmas[:5]
    assert (
        st_aligned["state"] == "ALIGNED" and st_aligned["rejects"] == {} and st_aligned["motion_events"] == 0
    )
    tol = 4 * max(sigmas) + PRINT_RES_DEG
    daemon_headings = {h for t, state, h, _ in status if state == "ALIGNED" and t <= t_halt}
    errs, rots = [], []
    for _, ths, _hdt, rot in aligned:
        h = float(ths[1])
        assert 0.0 <= h < 360.0 and len(ths[1].split(".")[1]) == 1, ths
        err = angle_diff_deg(h, TRUE[2])
        errs.append(err)
        assert abs(err) <= tol, f"THS {h} vs true {TRUE[2]}: error {err:+.3f} deg > {tol:.3f} (4 sigma + 0.1)"
        # the value the daemon reports, printed to 0.1 deg (not some other or older solution)
        assert any(abs(angle_diff_deg(h, d)) <= PRINT_RES_DEG / 2 + 1e-6 for d in daemon_headings), (
            f"THS {h} is none of the daemon's headings {sorted(daemon_headings)}"
        )
        rots.append(None if rot[1] == "" else float(rot[1]))
    # ROT: valid from the first aligned cycle on (the block that completes the alignment
    # gets its rate with the attitude just found)
    assert all(r is not None for r in rots), f"ROT not valid while aligned: {rots}"
    # stationary: |ROT| well under the Earth-rate vertical (-0.18 deg/min at 45 N) it must not include
    assert max(abs(r) for r in rots) <= 0.1, f"ROT not ~0 deg/min while stationary: {sorted(set(rots))}"

    # ---- the rate: THS cycles over RATE_WINDOW_S of wall time while aligned
    in_win = [c[0] for c in cycles if t_win0 <= c[0] < t_win1]
    expected = RATE_0183 * RATE_WINDOW_S
    assert abs(len(in_win) - expected) <= 2, f"{len(in_win)} THS in {RATE_WINDOW_S} s, expected {expected:g}"
    span = [c[0] for c in aligned]
    rate = (len(span) - 1) / (span[-1] - span[0])
    assert rate == pytest.approx(RATE_0183, rel=0.1), (
        f"THS rate {rate:.2f} Hz over {span[-1] - span[0]:.1f} s"
    )
    gaps = np.diff([c[0] for c in cycles])
    assert gaps.max() < 3 / RATE_0183, f"a {gaps.max():.2f} s gap between cycles"

    # after the input stopped: n/a once stale, and never valid again
    t_stale = next(c[0] for c in cycles if c[0] > t_halt and c[1][2] == "V")
    assert all(c[1][2] == "V" for c in cycles if c[0] >= t_stale)
    assert t_stale - t_halt <= STALE_AFTER_S + 1.0, (
        f"heading withdrawn {t_stale - t_halt:.2f} s after input stopped"
    )

    print(
        f"\nNMEA 0183 e2e: {n_cycles} cycles in {t_end - t_start:.1f} s; {len(before)} n/a before aligned "
        f"({n_before_aligning} while ALIGNING); {len(aligned)} valid; "
        f"{len(in_win)} THS in {RATE_WINDOW_S:g} s "
        f"(rate {rate:.3f} Hz over {span[-1] - span[0]:.2f} s, max gap {gaps.max():.3f} s); "
        f"heading err {min(errs):+.3f}..{max(errs):+.3f} deg, sigma {min(sigmas):.4f}..{max(sigmas):.4f} "
        f"deg, tol {tol:.3f}; ROT {sorted(set(rots))}; "
        f"stale after {t_stale - t_halt:.2f} s"
    )
