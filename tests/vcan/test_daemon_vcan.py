"""The daemon end to end on real SocketCAN (vcan): recorded can-imu log in, NMEA 2000 out.

The input is a ``candump -L`` recording of a simulated stationary can-imu unit (the
simulator's blocks encoded by the can-imu driver, three classic frames 0x310-0x312 per
sample, written by :class:`gyroservice.output.candump.CandumpWriter`), generated into the
module's tmp dir. It is replayed the way ``python -m can.player`` does it: ``can.LogReader``
(python-can's ``CanutilsLogReader`` accepts our lines without the `` R``/`` T`` direction
suffix) + ``can.MessageSync`` (the recorded timestamps, i.e. real time) + ``bus.send``, in a
thread that also records which sends the kernel refused.

The NMEA 2000 output is read back on a separate socket and PGN 127250 is decoded with the
independent ``nmea2000`` package (not our encoder's inverse), so a broken heading encoder
fails these tests. Heading tolerance: 3 x the daemon's heading sigma + one 127250 LSB.

Sizes are in seconds of data (Python is ~13x slower in the VM): 100 Hz, 8 s alignment,
a 24 s recording played at real time (the tests stop the player once they have their answer).
"""

from __future__ import annotations

import errno
import json
import math
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import can
import pytest

from gyroservice.canbus import enlarge_rcvbuf

pytestmark = pytest.mark.vcan

RATE_HZ = 100.0
ALIGN_S = 8.0
LOG_S = 24.0
FRAMES_PER_SAMPLE = 3  # config/can-imu.dbc: IMU_X, IMU_Y, IMU_Z
SITE_DEG = (45.0, 7.0, 100.0)
TRUE_ROLL_DEG, TRUE_PITCH_DEG, TRUE_HEADING_DEG = 0.4, -0.7, 123.4
T0_EPOCH = 1_700_000_000.0  # recording start (candump timestamps)
PGN_VESSEL_HEADING = 127250
N2K_HEADING_LSB_DEG = math.degrees(1e-4)  # 127250 heading resolution
HEADING_FILTER = [{"can_id": PGN_VESSEL_HEADING << 8, "can_mask": 0x3FFFF << 8, "extended": True}]
TIMEOUT_S = 90.0  # generous: TCG guest, possibly a loaded host; a passing test does not wait it out

REPO = Path(__file__).resolve().parents[2]


def _status_heading(service, out: list[float]) -> bool:
    """The status's heading, if one is published now, appended to ``out``."""
    h = service.status_dict()["heading_deg"]
    if h is not None:
        out.append(h)
    return h is not None


def angle_diff_deg(a: float, b: float) -> float:
    return (a - b + 180.0) % 360.0 - 180.0


def wait_for(pred, timeout_s: float = TIMEOUT_S, period_s: float = 0.05) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(period_s)
    return bool(pred())


# ---------------------------------------------------------------- the recording
@pytest.fixture(scope="module")
def imu_log(tmp_path_factory) -> Path:
    """candump -L log of LOG_S s of a stationary can-imu at 100 Hz (vcan0, 3 frames/sample)."""
    import numpy as np

    from gyroservice.config import load_sensor_profile
    from gyroservice.drivers import make_driver
    from gyroservice.earth import Site
    from gyroservice.output.candump import CandumpWriter
    from gyroservice.sim import ImuErrors, Pose, simulate_static

    profile = load_sensor_profile("fog100")
    # White noise (ARW/VRW) of the profile, no random biases; no Gauss-Markov part either:
    # that one imports scipy (~10 s in the VM) and changes nothing this test looks at.
    errors = replace(
        ImuErrors.from_profile(profile, None),
        gyro_bias_instability_rad_s=0.0,
        accel_bias_instability_mps2=0.0,
    )
    pose = Pose(Site.from_deg(*SITE_DEG), *np.radians([TRUE_ROLL_DEG, TRUE_PITCH_DEG, TRUE_HEADING_DEG]))
    drv = make_driver("can-imu", RATE_HZ, {})
    path = tmp_path_factory.mktemp("daemon-vcan") / "can-imu.log"
    with CandumpWriter(path, "vcan0") as w:
        for block in simulate_static(pose, errors, RATE_HZ, LOG_S, seed=11, block_s=1.0):
            for msg in drv.encode_can(block):
                w.write(msg, T0_EPOCH + msg.timestamp)
    assert w.lines_written == int(LOG_S * RATE_HZ) * FRAMES_PER_SAMPLE
    return path


def write_config(d: Path, *, input_channel: str, output_channel: str, sock_dir: Path) -> Path:
    text = f"""
[site]
latitude_deg = {SITE_DEG[0]}
longitude_deg = {SITE_DEG[1]}
height_m = {SITE_DEG[2]}

[input]
driver = "can-imu"
transport = "can"
rate_hz = {RATE_HZ}
sensor = "fog100"
reconnect_initial_s = 0.05
reconnect_max_s = 0.5

[input.can]
interface = "socketcan"
channel = "{input_channel}"
bitrate = 500000

[alignment]
method = "differential"
duration_s = {ALIGN_S}
tf_s = 0.05

[output.nmea2000]
enabled = true
interface = "socketcan"
channel = "{output_channel}"
bitrate = 250000

[status]
socket = "{sock_dir / "status.sock"}"

[logging]
level = "WARNING"
format = "text"
"""
    p = d / "gyroservice.toml"
    p.write_text(text)
    return p


# ---------------------------------------------------------------- helpers
class _Receiver:
    """A socketcan bus on ``channel`` read in a thread until :meth:`close`; each frame goes
    to :meth:`_keep`. ENETDOWN (link down) is counted in ``errors``, not fatal."""

    def __init__(self, channel: str, can_filters: list[dict], name: str) -> None:
        self.channel = channel
        self.bus = can.Bus(interface="socketcan", channel=channel, can_filters=can_filters)
        enlarge_rcvbuf(self.bus)
        self.errors: list[BaseException] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def _keep(self, msg: can.Message) -> None:
        raise NotImplementedError

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(0.1)
            except can.CanOperationError as exc:
                self.errors.append(exc)
                continue
            if msg is not None:
                self._keep(msg)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.bus.shutdown()


class HeadingCollector(_Receiver):
    """Reads PGN 127250 (kernel filter) on ``channel`` and decodes the frames with the
    independent ``nmea2000`` decoder."""

    def __init__(self, channel: str) -> None:
        from nmea2000.decoder import NMEA2000Decoder

        self._decoder = NMEA2000Decoder()
        self.frames: list[tuple[float, can.Message]] = []  # (monotonic receive time, frame)
        self._decoded: list[tuple[float, float | None]] = []
        super().__init__(channel, HEADING_FILTER, "n2k-rx")

    def _keep(self, msg: can.Message) -> None:
        self.frames.append((time.monotonic(), msg))

    def headings(self) -> list[tuple[float, float | None]]:
        """(receive time, decoded heading in degrees or None = n/a) of every 127250 so far."""
        from gyroservice.wire.candump import format_line

        for t, msg in self.frames[len(self._decoded) :]:
            dec = self._decoder.decode(format_line(msg, self.channel, T0_EPOCH))
            assert dec is not None and dec.PGN == PGN_VESSEL_HEADING, msg
            h = {f.id: f.value for f in dec.fields}["heading"]
            self._decoded.append((t, None if h is None else math.degrees(h)))
        return list(self._decoded)

    def valid(self, after: float = 0.0) -> list[tuple[float, float]]:
        return [(t, h) for t, h in self.headings() if h is not None and t > after]


class Witness(_Receiver):
    """A plain raw socket on the IMU frames' IDs that never closes: what the kernel delivered."""

    def __init__(self, channel: str, ids=(0x310, 0x311, 0x312)) -> None:
        self.keys: list[tuple[int, bytes]] = []
        super().__init__(
            channel, [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids], "witness"
        )

    def _keep(self, msg: can.Message) -> None:
        self.keys.append((msg.arbitration_id, bytes(msg.data)))


def missing_indices(player: Player, got: list[tuple[int, bytes]]) -> list[int]:
    """Indices of frames the player sent that are not in ``got`` (both in order)."""
    out, j = [], 0
    for i, (ok, key) in enumerate(zip(player.sent, player.keys, strict=True)):
        if not ok:
            continue
        if j < len(got) and got[j] == key:
            j += 1
        else:
            out.append(i)
    return out


def complete_samples(ok: list[bool]) -> int:
    """Samples (groups of FRAMES_PER_SAMPLE frames in log order) all of whose frames are ``ok``."""
    return sum(
        all(ok[k : k + FRAMES_PER_SAMPLE])
        for k in range(0, len(ok) - FRAMES_PER_SAMPLE + 1, FRAMES_PER_SAMPLE)
    )


class Player:
    """``python -m can.player``'s loop (LogReader + MessageSync + send) in a thread.

    ``sent[i]`` tells whether frame i of the log went out; a send refused with ENETDOWN is
    recorded in ``failed`` (frame index, whether ``link_down`` was set at that moment) and
    the player goes on, like a sensor whose frames are lost while the link is down.
    ``stop()`` takes effect at a sample boundary, so no half sample is left behind.
    """

    def __init__(self, log: Path, channel: str, link_down: threading.Event | None = None) -> None:
        self.log = log
        self.bus = can.Bus(interface="socketcan", channel=channel)
        self.link_down = link_down or threading.Event()
        self.sent: list[bool] = []
        self.keys: list[tuple[int, bytes]] = []  # (id, data) of frame i
        self.times: list[float] = []  # monotonic time of the send of frame i
        self.failed: list[tuple[int, bool]] = []
        self.error: BaseException | None = None
        self.done = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="can-player", daemon=True)

    def start(self) -> Player:
        self._thread.start()
        return self

    def _run(self) -> None:
        try:
            with can.LogReader(str(self.log)) as reader:
                for i, msg in enumerate(can.MessageSync(reader, timestamps=True, gap=0.0001, skip=60.0)):
                    if i % FRAMES_PER_SAMPLE == 0 and self._stop.is_set():
                        break
                    self.keys.append((msg.arbitration_id, bytes(msg.data)))
                    self.times.append(time.monotonic())
                    try:
                        self.bus.send(msg)
                    except can.CanOperationError as exc:
                        if exc.error_code != errno.ENETDOWN:
                            raise
                        self.failed.append((i, self.link_down.is_set()))
                        self.sent.append(False)
                    else:
                        self.sent.append(True)
        except BaseException as exc:
            self.error = exc
        finally:
            self.done.set()

    @property
    def frames_sent(self) -> int:
        return sum(self.sent)

    @property
    def complete_samples(self) -> int:
        """Samples all of whose frames went out."""
        return complete_samples(self.sent)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(30.0)
        assert not self._thread.is_alive(), "player did not stop"
        self.bus.shutdown()
        if self.error is not None:
            raise self.error


def frames_seen_by_driver(service) -> int:
    """IMU frames the daemon's can-imu driver accounted for (used in a sample or rejected)."""
    st = service.status_dict()
    return int(st["frames_ok"]) + sum(st["rejects"].values())


def drained(service, player: Player, slack: int = 0) -> bool:
    """The daemon has processed (at least, minus ``slack``) every frame and sample the player sent.
    Both counters, because the status is read from another thread than the daemon's: the
    driver's frame count moves before the pipeline's sample count."""
    st = service.status_dict()
    seen = int(st["frames_ok"]) + sum(st["rejects"].values())
    return seen >= player.frames_sent - slack and st["samples"] >= player.complete_samples - slack


def wait_aligned_sigma(service) -> float:
    """Waits for ALIGNED with a heading; returns the heading 1-sigma (deg) of that solution.
    (A player stalled > 1 s by a loaded VM makes the daemon withdraw the heading while the
    state still reads ALIGNED: docs/guide/daemon.md, input silence.)"""

    def aligned() -> bool:
        st = service.status_dict()
        return st["state"] == "ALIGNED" and st["heading_sigma_deg"] is not None

    ok = wait_for(aligned)
    st = service.status_dict()
    assert ok, f"daemon did not align: {st}"
    return float(st["heading_sigma_deg"])


def request_product_information(channel: str, requester: int = 0x50, timeout_s: float = 10.0) -> dict:
    """Send an ISO Request (59904, to all) for 126996 on ``channel`` from a raw socket and
    reassemble the fast-packet answer with the independent ``nmea2000`` decoder."""
    from nmea2000.decoder import NMEA2000Decoder

    from gyroservice.wire import nmea2000 as n2k
    from gyroservice.wire.candump import format_line

    bus = can.Bus(
        interface="socketcan",
        channel=channel,
        can_filters=[{"can_id": 126996 << 8, "can_mask": 0x3FFFF << 8, "extended": True}],
    )
    try:
        bus.send(n2k.to_can_message(n2k.encode_iso_request(126996, source=requester)))
        dec, deadline = NMEA2000Decoder(), time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            msg = bus.recv(0.1)
            if msg is not None and (m := dec.decode(format_line(msg, channel, T0_EPOCH))) is not None:
                return {"source": m.source, **{f.id: f.value for f in m.fields}}
        raise AssertionError("no 126996 Product Information answer")
    finally:
        bus.shutdown()


def tolerance_deg(sigma_deg: float) -> float:
    return 3.0 * sigma_deg + N2K_HEADING_LSB_DEG + 1e-9


@pytest.fixture
def daemon_factory():
    from tests.helpers.harness import DaemonThread

    daemons: list[DaemonThread] = []

    def start(cfg) -> DaemonThread:
        d = DaemonThread(cfg, status_socket=False)
        daemons.append(d)
        assert wait_for(lambda: d.service.connected, 60.0), d.service.status_dict()
        return d

    yield start
    for d in daemons:
        assert d.stop(10.0) == 0


# ---------------------------------------------------------------- 1. player -> daemon -> NMEA 2000
def test_recorded_log_played_into_daemon_heading_on_nmea2000(
    imu_log, vcan0, vcan1, tmp_path, short_dir, daemon_factory
):
    from gyroservice.config import load_config

    cfg = load_config(write_config(tmp_path, input_channel=vcan0, output_channel=vcan1, sock_dir=short_dir))
    rx = HeadingCollector(vcan1)
    player = None
    try:
        daemon = daemon_factory(cfg)
        # other traffic on the IMU's bus stops at the kernel's filters (the driver's can_filters)
        with can.Bus(interface="socketcan", channel=vcan0) as other:
            for i in range(50):
                other.send(can.Message(arbitration_id=0x09F11201, data=bytes(8), is_extended_id=True))
                other.send(can.Message(arbitration_id=0x123 + i % 3, data=bytes(8), is_extended_id=False))
        player = Player(imu_log, vcan0).start()
        sigma = wait_aligned_sigma(daemon.service)
        assert wait_for(lambda: len(rx.valid()) >= 3), (rx.headings()[-5:], daemon.service.status_dict())
        # the status's heading while the data flows (a slow VM's player can leave the data
        # behind the clock: the daemon then withdraws the heading until fresh samples, and
        # after the player stops none come)
        live: list[float] = []
        assert wait_for(lambda: _status_heading(daemon.service, live)), daemon.service.status_dict()
        # a chartplotter asking who we are, over the kernel's CAN stack
        info = request_product_information(vcan1)
        player.stop()
        # every frame the player sent reaches the driver (nothing dropped on the way in)
        assert wait_for(lambda: drained(daemon.service, player), 30.0), (
            frames_seen_by_driver(daemon.service),
            player.frames_sent,
            daemon.service.status_dict(),
        )
        st = daemon.service.status_dict()
    finally:
        if player is not None and not player.done.is_set():
            player.stop()
        rx.close()

    assert player.failed == []
    assert st["rejects"] == {}, st
    assert daemon.service.pipeline.driver.stats.flags.get("foreign_id", 0) == 0
    assert st["samples"] == player.complete_samples == player.frames_sent // FRAMES_PER_SAMPLE
    assert st["gaps"] == 0
    heads = rx.headings()
    valid = [h for _, h in heads if h is not None]
    # the gate: n/a while aligning, then the heading; every decoded heading within tolerance
    assert heads[0][1] is None, heads[:3]
    assert valid, heads
    tol = tolerance_deg(sigma)
    errs = [angle_diff_deg(h, TRUE_HEADING_DEG) for h in valid]
    assert max(abs(e) for e in errs) <= tol, (errs, tol, st)
    assert abs(angle_diff_deg(live[0], TRUE_HEADING_DEG)) <= 3.0 * sigma
    assert rx.errors == []
    assert info["source"] == cfg.output.nmea2000.source_address
    assert (
        info["modelId"].startswith("gyroservice")
        and info["modelVersion"] == f"{cfg.sensor_profile.name} (can-imu)"
    )


# ---------------------------------------------------------------- 2. gyroservice replay -> vcan0
def test_gyroservice_replay_publishes_to_socketcan_and_out_file(imu_log, vcan0, tmp_path, short_dir):
    from nmea2000.decoder import NMEA2000Decoder

    from gyroservice.config import load_config
    from gyroservice.daemon.commands import replay
    from gyroservice.output.candump import CandumpReader
    from gyroservice.wire.candump import format_line

    cfg_path = write_config(tmp_path, input_channel=vcan0, output_channel=vcan0, sock_dir=short_dir)
    # replay --out (commands.replay in process): NMEA 2000 into a candump file only
    out = tmp_path / "replay-out.log"
    pipe, pub = replay(load_config(cfg_path), str(imu_log), out=str(out))
    assert pipe.solution is not None and pub.frames_sent > 0
    reader = CandumpReader(out)
    file_heading = [m for m in reader if (m.arbitration_id >> 8) & 0x3FFFF == PGN_VESSEL_HEADING]
    assert reader.malformed == 0 and file_heading

    # `gyroservice replay LOG --config FILE` publishing on socketcan vcan0, read back there
    rx = HeadingCollector(vcan0)
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "gyroservice", "replay", str(imu_log), "--config", str(cfg_path)],
            capture_output=True,
            text=True,
            timeout=240,
            cwd=REPO,
            check=False,
        )
        assert proc.returncode == 0, (proc.returncode, proc.stdout[-2000:], proc.stderr[-2000:])
        result = json.loads(proc.stdout)
        assert wait_for(lambda: len(rx.frames) >= len(file_heading), 30.0), (
            len(rx.frames),
            len(file_heading),
        )
        time.sleep(0.3)  # anything still in flight
    finally:
        rx.close()

    sol = result["solution"]
    assert result["state"] == "ALIGNED", result
    assert result["samples"] == int(LOG_S * RATE_HZ)
    assert result["rejects"] == {}
    assert result["driver"]["frames_ok"] == int(LOG_S * RATE_HZ) * FRAMES_PER_SAMPLE, result["driver"]
    assert abs(angle_diff_deg(sol["heading_deg"], TRUE_HEADING_DEG)) <= 3.0 * sol["heading_sigma_deg"]
    assert result["nmea2000_frames_sent"] == pub.frames_sent

    heads = rx.headings()
    valid = [h for _, h in heads if h is not None]
    assert valid and heads[0][1] is None, heads[:3]  # n/a until aligned
    # The last heading on the bus is the final solution's. Earlier ones came from solutions over
    # less data (the first over ALIGN_S s): their sigma is at most ~sqrt(data ratio) larger.
    assert abs(angle_diff_deg(valid[-1], sol["heading_deg"])) <= N2K_HEADING_LSB_DEG
    tol = tolerance_deg(sol["heading_sigma_deg"] * math.sqrt((LOG_S - 1.0) / ALIGN_S))
    errs = [angle_diff_deg(h, TRUE_HEADING_DEG) for h in valid]
    assert max(abs(e) for e in errs) <= tol, (errs, tol, sol)

    # The publisher runs on the data clock, so the bus run and the --out run sent the same
    # 127250 frames (ids, SIDs, values); the decoder reads the file's lines as they are.
    assert [(m.arbitration_id, bytes(m.data)) for _, m in rx.frames] == [
        (m.arbitration_id, bytes(m.data)) for m in file_heading
    ]
    dec = NMEA2000Decoder().decode(format_line(file_heading[-1], "can0", T0_EPOCH))
    assert math.degrees({f.id: f.value for f in dec.fields}["heading"]) == pytest.approx(valid[-1], abs=1e-9)


# ---------------------------------------------------------------- 3. link down/up during a run
def test_link_down_up_during_run_loses_only_the_frames_sent_while_down(
    imu_log, vcan0, vcan_link, tmp_path, short_dir, daemon_factory
):
    """vcan0 carries both the IMU frames and the NMEA 2000 output here, so the bounce hits the
    daemon's CAN input, its publisher and the collector at once."""
    from gyroservice.config import load_config

    cfg = load_config(write_config(tmp_path, input_channel=vcan0, output_channel=vcan0, sock_dir=short_dir))
    rx = HeadingCollector(vcan0)
    witness = Witness(vcan0)
    link_down = threading.Event()
    player = None
    try:
        daemon = daemon_factory(cfg)
        svc = daemon.service
        player = Player(imu_log, vcan0, link_down).start()
        sigma = wait_aligned_sigma(svc)
        assert wait_for(lambda: len(rx.valid()) >= 2), (rx.headings()[-5:], svc.status_dict())
        # down for ~1 s of data (100 samples: less than the 8-bit counter's 256-sample wrap)
        link_down.set()
        t_down0 = time.monotonic()
        vcan_link.down()
        t_down = time.monotonic()
        n_before = len(player.sent)
        assert wait_for(lambda: len(player.sent) >= n_before + int(RATE_HZ) * FRAMES_PER_SAMPLE, 30.0)
        t_up0 = time.monotonic()
        vcan_link.up()
        t_up = time.monotonic()
        link_down.clear()
        assert wait_for(lambda: len(rx.valid(after=t_up)) >= 3), (rx.headings()[-5:], svc.status_dict())
        player.stop()
        wait_for(lambda: drained(svc, player, slack=1), 10.0)  # checked below
        time.sleep(0.5)
        st = svc.status_dict()
        seen = frames_seen_by_driver(svc)
    finally:
        if player is not None and not player.done.is_set():
            player.stop()
        rx.close()
        witness.close()

    witness_missed = missing_indices(player, witness.keys)
    failed_down = [i for i, down in player.failed if down]
    failed_after_up = [i for i, down in player.failed if not down]
    first_refused = player.failed[0][0] if player.failed else len(player.sent)
    # frames the kernel accepted but delivered to no socket: only while `ip link set down` ran
    in_transition = [i for i in witness_missed if player.times[i] >= t_down0 and i < first_refused]
    missed = set(witness_missed)
    delivered = [ok and i not in missed for i, ok in enumerate(player.sent)]
    report = dict(
        frames_in_log_played=len(player.sent),
        sent=player.frames_sent,
        refused_while_down=len(failed_down),
        refused_after_up=len(failed_after_up),
        seen_by_driver=seen,
        seen_by_witness=len(witness.keys),
        accepted_but_undelivered=witness_missed[:20],
        first_refused=first_refused,
        samples=st["samples"],
        complete_samples_sent=player.complete_samples,
        complete_samples_delivered=complete_samples(delivered),
        rejects=st["rejects"],
        gaps=st["gaps"],
        reconnects=st["reconnects"],
        ip_down_s=round(t_down - t_down0, 2),
        ip_up_s=round(t_up - t_up0, 2),
        down_s=round(t_up0 - t_down, 2),
    )
    report = json.dumps(report)  # a string: pytest would abbreviate a dict
    print("link bounce:", report)
    assert len(failed_down) >= int(RATE_HZ) * FRAMES_PER_SAMPLE, report  # the outage did hit the stream
    assert len(failed_after_up) <= 1, report  # the stale ENETDOWN of the player's own socket at most
    # "Sent while the link was down" = the sends refused with ENETDOWN, plus the sends the kernel
    # accepted while `ip link set down` was running but delivered to no socket at all (0-8 frames
    # just before the first refusal in the VM; the witness socket, 4 MiB buffer, misses them too).
    assert witness_missed == in_transition, report
    # The daemon lost nothing else (one frame of slack) ...
    assert len(witness.keys) - seen <= 1, report
    assert complete_samples(delivered) - st["samples"] <= 1, report
    assert st["samples"] <= complete_samples(delivered), report
    # ... the missing samples show up as a gap, the broken samples as unpaired frames only
    assert set(st["rejects"]) <= {"unpaired"}, report
    assert st["gaps"] >= len(failed_down) // FRAMES_PER_SAMPLE - 1, report
    # ... it kept its socket (no reopen) and is still aligned: the heading resumed after the up
    assert st["connected"] and st["reconnects"] == 0, report
    assert st["state"] == "ALIGNED", st
    tol = tolerance_deg(sigma)
    after = rx.valid(after=t_up)
    errs = [angle_diff_deg(h, TRUE_HEADING_DEG) for _, h in rx.valid()]
    assert max(abs(e) for e in errs) <= tol, (errs, tol)
    assert after and all(abs(angle_diff_deg(h, TRUE_HEADING_DEG)) <= tol for _, h in after)
    assert any(isinstance(e, can.CanOperationError) and e.error_code == errno.ENETDOWN for e in rx.errors)
