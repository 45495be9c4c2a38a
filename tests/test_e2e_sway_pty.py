"""End to end on a swaying base: ``gyroservice simulate --motion quay`` -> KVH 1750
delta-angle frames at 1 kHz -> pty -> GyroService (method ``sway``) -> CAN (python-can
virtual) -> the independent ``nmea2000`` decoder.

The sender writes the capture in lockstep with the daemon (1 s of data, then it waits
until the daemon has counted it), as fast as the daemon goes (~10x real time here); at
the checkpoints it stops at an exact sample count and asks for 127250 and 127257 with an
ISO Request (59904), so each decoded value is known to be the attitude after that sample.

The monitor has no SWAYING verdict yet (until it does a swaying window is MOVING and
``sway`` would restart), so the stationarity gate is loosened here (LOOSE_GATE).
"""

from __future__ import annotations

import math
import threading
import time
import uuid

import numpy as np
import pytest

pytest.importorskip("nmea2000.decoder")

from gyroservice.attitude import attitude_error_ned, dcm_bn_from_euler
from gyroservice.cli import main
from gyroservice.config import load_config
from gyroservice.drivers import make_driver
from gyroservice.earth import OMEGA_IE_RAD_S, Site
from gyroservice.sim.trajectory import Trajectory, named_motion
from tests.helpers.harness import DaemonThread, PtyLink, write_config

RATE = 1000.0
FRAME = 36  # KVH 1750 Format A
SITE = Site.from_deg(45.0, 7.0, 100.0)
POSE_DEG = (0.6, -0.9, 212.0)  # mean roll, pitch, heading
DURATION_S = 60.0  # [alignment] duration_s: the first solve; then one every 10 s
# checkpoints: across a roll period (10 s), between solves; after a refinement's REFINE_HOLD_S (30 s)
CHECK_S = [150.0 + 0.9 * k for k in range(8)]
T_END = CHECK_S[-1] + 1.0
REFINE_S = 10.0
LSB_RAD = 1e-4  # 127250 heading and 127257 angle resolution
# The KVH 1750 profile's white noise (ARW 0.012 deg/sqrt(h), VRW 0.12 mg/sqrt(Hz)); turn-on
# biases and bias instability small, so that the bound below (white noise only) is the truth's.
PROFILE = """
name = "KVH 1750 white noise"
rate_hz = 1000.0
gyro_bias_sigma_dph = 0.005
gyro_arw_dpsh = 0.012
gyro_bias_instability_dph = 0.0
accel_bias_sigma_ug = 20.0
accel_vrw_mpsph = 0.0706
accel_bias_instability_ug = 0.0
"""
LOOSE_GATE = "\n[stationarity]\nmax_rate_dps = 20.0\nmax_vibration_mg = 300.0\n"


def sway_bound_rad(profile, T_s: float) -> float:
    """The swaying-base heading bound (docs/reports/bench/sway.md): the still-base ARW term and
    the accelerometers' white noise limiting the slope of gravity's apparent rotation,
    sqrt((ARW / (W cos L sqrt T))^2 + 12 VRW^2 / ((g W cos L)^2 T^3))."""
    w = OMEGA_IE_RAD_S * math.cos(SITE.latitude_rad)
    still = profile.gyro_arw_rad_sqrt_s / (w * math.sqrt(T_s))
    return math.sqrt(
        still**2 + 12 * profile.accel_vrw_mps_sqrt_s**2 / ((SITE.gravity_mps2 * w) ** 2 * T_s**3)
    )


def tilt_tolerance_rad(profile, T_s: float) -> float:
    """3 sigma of roll/pitch at a checkpoint, plus half an LSB: the solution's tilt (the
    accelerometers' white noise over the T_s it averaged, VRW / (g sqrt T)) and the
    gyro's white noise since the last solve (ARW sqrt(REFINE_S)), independent."""
    tilt = profile.accel_vrw_mps_sqrt_s / (SITE.gravity_mps2 * math.sqrt(T_s))
    follow = profile.gyro_arw_rad_sqrt_s * math.sqrt(REFINE_S)
    return 3 * math.hypot(tilt, follow) + 0.5 * LSB_RAD


def _on_bus_monotonic(timestamp_s: float) -> float:
    """A received frame's bus timestamp (epoch s) as monotonic time; now when it has none."""
    now, age_s = time.monotonic(), time.time() - timestamp_s
    return now - age_s if 0.0 <= age_s < 60.0 else now


class Listener:
    """127250 and 127257 from the bus, decoded with ``nmea2000``; sends ISO Requests."""

    def __init__(self, channel: str, interface: str = "virtual") -> None:
        import can
        from nmea2000.decoder import NMEA2000Decoder

        self.bus = can.Bus(interface=interface, channel=channel, bitrate=250000)
        self.decoder = NMEA2000Decoder()
        # (monotonic time the frame was on the bus, pgn, fields): the bus's own timestamp (the
        # kernel's on SocketCAN), not the time this thread got round to it, which a daemon
        # holding the GIL in the same process delays (a slow VM: by tenths of a second)
        self.got: list[tuple[float, int, dict]] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        from gyroservice.wire import candump

        while not self._stop.is_set():
            msg = self.bus.recv(timeout=0.05)
            if msg is None:
                continue
            pgn = (msg.arbitration_id >> 8) & 0x3FFFF
            if pgn not in (127250, 127257):
                continue
            dec = self.decoder.decode(candump.format_line(msg, "can0", time.time()))
            if dec is not None:
                self.got.append((_on_bus_monotonic(msg.timestamp), pgn, {f.id: f.value for f in dec.fields}))

    def request(self, pgn: int, timeout_s: float = 2.0) -> dict:
        """Ask every node for ``pgn`` (59904 to global, from address 0x42) and return the
        first one received after the request."""
        import can

        t0 = time.monotonic()
        # priority 6, PGN 59904 (PDU1: PF 0xEA, PS = global 0xFF), source 0x42; data: PGN, LE
        self.bus.send(
            can.Message(
                arbitration_id=(6 << 26) | (0xEA << 16) | (0xFF << 8) | 0x42,
                data=pgn.to_bytes(3, "little"),
                is_extended_id=True,
            )
        )
        end = t0 + timeout_s
        while time.monotonic() < end:
            for t, p, fields in list(self.got):
                if p == pgn and t >= t0:
                    return fields
            time.sleep(0.005)
        raise AssertionError(f"no {pgn} after the request")

    def close(self) -> None:
        self._stop.set()
        self._t.join(1.0)
        self.bus.shutdown()


def test_simulate_emits_swaying_kvh1750_delta_angle_frames(tmp_path):
    """``simulate --motion quay --format kvh1750 --driver-option gyro_output=delta``: the
    frames carry the trajectory's delta angles (float32 on the wire)."""
    out = tmp_path / "q.bin"
    assert (
        main(
            [
                "simulate",
                "--motion",
                "quay",
                "--format",
                "kvh1750",
                "--rate",
                "1000",
                "--duration",
                "3",
                "--sensor",
                "none",
                "--lat",
                "45",
                "--heading",
                "212",
                "--speed",
                "0",
                "--driver-option",
                "gyro_output=delta",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    data = out.read_bytes()
    assert len(data) == 3000 * FRAME
    delta = make_driver("kvh1750", RATE, {"gyro_output": "delta"}).feed(data)
    traj = Trajectory(Site.from_deg(45.0), 0.0, 0.0, math.radians(212.0), named_motion("quay"))
    dth, _ = traj.increments(np.arange(1, 3001) / RATE, 1.0 / RATE)
    np.testing.assert_allclose(delta.gyro_rad_s / RATE, dth, rtol=0, atol=1e-7 * np.abs(dth).max())
    as_rate = make_driver("kvh1750", RATE, {}).feed(data)  # read as rates: 1000 times smaller
    np.testing.assert_allclose(as_rate.gyro_rad_s, dth, rtol=0, atol=1e-7 * np.abs(dth).max())


def _rig(d, method: str, extra: str):
    (d / "kvh-white.toml").write_text(PROFILE)
    cap = d / "cap.bin"
    roll, pitch, heading = POSE_DEG
    assert (
        main(
            [
                "simulate",
                "--motion",
                "quay",
                "--format",
                "kvh1750",
                "--rate",
                "1000",
                "--duration",
                str(T_END),
                "--sensor",
                str(d / "kvh-white.toml"),
                "--no-bias",
                "--seed",
                "11",
                "--lat",
                "45",
                "--lon",
                "7",
                "--height",
                "100",
                "--roll",
                str(roll),
                "--pitch",
                str(pitch),
                "--heading",
                str(heading),
                "--speed",
                "0",
                "--driver-option",
                "gyro_output=delta",
                "-o",
                str(cap),
            ]
        )
        == 0
    )
    link = PtyLink(str(d / "ttyKVH"))
    channel = f"e2e-sway-{uuid.uuid4().hex[:8]}"
    cfg_path = write_config(
        d,
        driver="kvh1750",
        url=link.path,
        rate_hz=RATE,
        channel=channel,
        duration_s=DURATION_S,
        sensor=str(d / "kvh-white.toml"),
        level="WARNING",
        extra='[input.kvh1750]\nformat = "A"\ngyro_output = "delta"\n' + extra,
    )
    cfg_path.write_text(
        cfg_path.read_text()
        .replace('method = "differential"', f'method = "{method}"')
        .replace("tf_s = 0.05\n", "")
    )
    cfg = load_config(cfg_path)
    listener = Listener(channel)
    daemon = DaemonThread(cfg)
    end = time.monotonic() + 10.0
    while not daemon.service.status_dict()["connected"] and time.monotonic() < end:
        time.sleep(0.02)
    assert daemon.service.status_dict()["connected"], "the daemon never opened the pty"
    return cfg, cap.read_bytes(), link, listener, daemon


def _close(rig) -> None:
    _, _, link, listener, daemon = rig
    assert daemon.stop() == 0
    listener.close()
    link.close()


@pytest.fixture
def sway_rig(short_dir):
    """R-SWAY's path alone: method sway, gate loosened, navigation off (solves, followed
    between them)."""
    rig = _rig(short_dir, "sway", LOOSE_GATE + "\n[navigation]\nenabled = false\n")
    yield rig
    _close(rig)


@pytest.fixture
def default_rig(short_dir):
    """What a user gets: method auto, the default gate and classifier, navigation on."""
    rig = _rig(short_dir, "auto", "")
    yield rig
    _close(rig)


def _feed_to(link, daemon, data: bytes, sent: int, upto: int, step: int = int(RATE)) -> int:
    """Write frames [sent, upto) in pieces of ``step`` frames, each once the daemon has
    counted the previous one; return ``upto`` once it has counted them all."""
    while sent < upto:
        nxt = min(upto, sent + step)
        # from a thread: a daemon that stopped reading must fail the test, not block the write
        w = threading.Thread(target=link.write, args=(data[sent * FRAME : nxt * FRAME],), daemon=True)
        w.start()
        end = time.monotonic() + 10.0
        while daemon.service.status_dict()["samples"] < nxt:
            st = daemon.service.status_dict()
            assert time.monotonic() < end and st["state"] != "FAULT", f"the daemon stopped: {st}"
            time.sleep(0.002)
        w.join(1.0)
        sent = nxt
    return sent


def test_sway_over_pty_heading_and_attitude_follow_the_hull(sway_rig):
    cfg, data, link, listener, daemon = sway_rig
    prof = cfg.sensor_profile
    traj = Trajectory(SITE, *np.radians(POSE_DEG), named_motion("quay"))
    sent = 0
    tilt_errs, heading_errs, rolls = [], [], []
    for t_check in CHECK_S:
        n = int(round(t_check * RATE))
        sent = _feed_to(link, daemon, data, sent, n)
        time.sleep(0.05)  # the read that counted the samples hands its state to the publisher
        st = daemon.service.status_dict()
        assert st["state"] == "ALIGNED" and st["samples"] == n and st["motion_events"] == 0
        att = listener.request(127257)
        hdg = listener.request(127250)["heading"]
        C_true = traj.C_bn(n / RATE)  # sample n is stamped at the end of its interval, n / RATE
        err = attitude_error_ned(dcm_bn_from_euler(att["roll"], att["pitch"], att["yaw"]), C_true)
        tilt_errs.append(float(np.hypot(err[0], err[1])))
        rolls.append(att["roll"])
        heading_errs.append(attitude_error_ned(dcm_bn_from_euler(att["roll"], att["pitch"], hdg), C_true)[2])
    T_solve = math.floor(CHECK_S[0] / REFINE_S) * REFINE_S  # the first checkpoints' latest solve
    bound = sway_bound_rad(prof, T_solve)
    tol = tilt_tolerance_rad(prof, T_solve)
    # roll and pitch follow the sway: within the noise of the solution and of the gyro since
    # it, while the roll itself spans degrees over the checkpoints (a held attitude fails)
    assert max(tilt_errs) < tol, (tilt_errs, tol)
    assert np.ptp(rolls) > math.radians(3.0)
    # the heading within 2x the swaying-base bound at the solve's data length
    assert max(abs(e) for e in heading_errs) < 2 * bound + LSB_RAD, (heading_errs, bound)


def test_default_config_on_a_swaying_base_auto_sway_then_navigation(default_rig):
    """The default config (auto, the classifier's swaying verdict, navigation mode) on the
    same quay capture: auto aligns with sway, the navigator then keeps heading, roll and
    pitch at the latest sample, restarted from sway's refined solutions; the heading within
    2x the swaying-base bound of the data the refined solution had, roll and pitch within 3
    of the navigator's own tilt sigmas."""
    cfg, data, link, listener, daemon = default_rig
    traj = Trajectory(SITE, *np.radians(POSE_DEG), named_motion("quay"))
    sent, tilt_errs, heading_errs, rolls, first, first_sigma_deg = 0, [], [], [], None, math.inf
    for t_check in [30.0, 59.0] + [61.0 + k for k in range(8)] + CHECK_S:
        n = int(round(t_check * RATE))
        sent = _feed_to(link, daemon, data, sent, n)
        time.sleep(0.05)
        st = daemon.service.status_dict()
        assert st["state"] != "FAULT" and st["samples"] == n
        if first is None:
            if st["heading_deg"] is None:
                assert st["state"] in ("ALIGNING", "WAITING_STATIONARY", "MOTION"), st
                continue
            first, first_sigma_deg = t_check, st["heading_sigma_deg"]
            assert st["method_used"] == "sway", st
        # once aligned: never dropped while the hull sways, and the base is called swaying;
        # DEGRADED (still published, THS mode E) while the heading sigma is above the limit
        assert st["heading_deg"] is not None and st["base_motion"] == "swaying", st
        assert st["state"] == ("ALIGNED" if st["heading_sigma_deg"] <= 0.5 else "DEGRADED"), st
        if t_check < CHECK_S[0]:
            continue
        nav = st["navigation"]
        att = listener.request(127257)
        hdg = listener.request(127250)["heading"]
        C_true = traj.C_bn(n / RATE)
        err = attitude_error_ned(dcm_bn_from_euler(att["roll"], att["pitch"], att["yaw"]), C_true)
        tilt_errs.append((float(np.hypot(err[0], err[1])), math.radians(nav["tilt_sigma_deg"])))
        rolls.append(att["roll"])
        heading_errs.append(attitude_error_ned(dcm_bn_from_euler(att["roll"], att["pitch"], hdg), C_true)[2])
    assert first is not None and 60.0 <= first <= 62.0, first  # the classifier's 60 s horizon, then sway
    # at the checkpoints the heading is sway's refined solution (docs/design/navigation.md,
    # "Refinement"): its data reach back to the start; the last refinement before the
    # first checkpoint was solved at most REFINE_HOLD_S + REFINE_S + 1 s before it (it takes
    # effect REFINE_HOLD_S after its solve)
    from gyroservice.engine.realignment import REFINE_HOLD_S

    T_refined = CHECK_S[0] - REFINE_HOLD_S - REFINE_S - 1.0
    bound = sway_bound_rad(cfg.sensor_profile, T_refined)
    assert max(abs(e) for e in heading_errs) < 2 * bound + LSB_RAD, (heading_errs, bound)
    # and the sigma fell at least as a gyro-noise-limited one does (T^-1/2; the
    # accelerometer-limited part falls faster) from the first alignment to the refined one
    assert st["navigation"]["refinements"] >= 1, st["navigation"]
    assert st["heading_sigma_deg"] < first_sigma_deg * math.sqrt(first / T_refined), (st, first_sigma_deg)
    assert all(e < 3 * s + 0.5 * LSB_RAD for e, s in tilt_errs), tilt_errs
    assert np.ptp(rolls) > math.radians(3.0)
