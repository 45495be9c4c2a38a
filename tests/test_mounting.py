"""The IMU's mounting on the vessel (``[mounting]``, gyroservice.engine.mounting): the
convention against scipy's ``Rotation`` (written out, not the project's kernels), the
vessel's heading, roll, pitch and rate of turn on a swaying hull whose IMU data pyins made
(independent truth) and scipy turned into a box mounted 3 / -2 / 10 deg off, the reference
point's velocity at the end of a 5 m lever arm, the offsets' range refused at start (78),
and ``gyroservice mounting-estimate`` on a level ship's recording."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gyroservice.cli import main
from gyroservice.config import load_config
from gyroservice.engine.mounting import Mounting, estimate_tilt, reference_down_offset_m
from gyroservice.engine.options import EngineOptions
from gyroservice.engine.pipeline import Pipeline
from gyroservice.io_csv import write_csv
from gyroservice.samples import ImuBlock
from gyroservice.snapshot import Snapshot
from gyroservice.state import DaemonState
from tests.helpers.harness import write_config
from tests.helpers.imu_errors import FOG_ARW_RAD_SQRT_S, FOG_VRW_MPS_SQRT_S, KVH_VRW_MPS_SQRT_S, white

RATE = 100.0
OFFSETS_DEG = (3.0, -2.0, 10.0)  # roll, pitch, heading of the box on the hull
LEVER_V_M = (5.0, 0.0, -2.0)
#: roll, then pitch, then heading, about the vessel's fixed axes: scipy's extrinsic "xyz"
MOUNT = Rotation.from_euler("xyz", OFFSETS_DEG, degrees=True)  # C_b^v


def _mounting_toml(roll=OFFSETS_DEG[0], pitch=OFFSETS_DEG[1], heading=OFFSETS_DEG[2], lever=LEVER_V_M):
    return (
        f"[mounting]\nroll_deg = {roll}\npitch_deg = {pitch}\nheading_deg = {heading}\n"
        f"lever_arm_m = [{lever[0]}, {lever[1]}, {lever[2]}]\n"
    )


def _config(tmp_path, extra="", driver="csv", duration_s=120.0):
    path = write_config(
        tmp_path,
        driver=driver,
        url=str(tmp_path / "x.csv"),
        transport="file",
        rate_hz=RATE,
        channel="vcan0",
        duration_s=duration_s,
        n2k_enabled=False,
        level="WARNING",
        extra=extra,
    )
    path.write_text(path.read_text().replace('method = "differential"', 'method = "auto"'))
    return path


# ------------------------------------------------------------------ the convention
def test_the_mounting_rotation_is_roll_then_pitch_then_heading_about_the_vessel_axes():
    rng = np.random.default_rng(3)
    for roll, pitch, heading in rng.uniform([-180, -90, -360], [180, 90, 360], (50, 3)):
        m = Mounting.from_deg(roll, pitch, heading)
        fixed_axes = Rotation.from_euler("xyz", [roll, pitch, heading], degrees=True)
        # the same rotation composed by hand: first Rx(roll), then Ry(pitch), then Rz(heading)
        by_hand = (
            Rotation.from_euler("z", heading, degrees=True)
            * Rotation.from_euler("y", pitch, degrees=True)
            * Rotation.from_euler("x", roll, degrees=True)
        )
        assert np.allclose(m.C_bv, fixed_axes.as_matrix(), atol=1e-12)
        assert np.allclose(m.C_bv, by_hand.as_matrix(), atol=1e-12)
    # an IMU turned 10 deg to starboard of the bow on a level ship heading 0 reads 10 deg:
    # its forward axis, in vessel axes, points 10 deg to starboard
    fwd_v = Mounting.from_deg(0.0, 0.0, 10.0).C_bv @ [1.0, 0.0, 0.0]
    assert math.degrees(math.atan2(fwd_v[1], fwd_v[0])) == pytest.approx(10.0, abs=1e-12)


def test_vessel_snapshot_is_the_hulls_attitude_against_scipy():
    rng = np.random.default_rng(4)
    m = Mounting.from_deg(*OFFSETS_DEG)
    for yaw, pitch, roll in rng.uniform([0, -60, -60], [360, 60, 60], (40, 3)):
        hull = Rotation.from_euler("ZYX", [yaw, pitch, roll], degrees=True)  # C_v^n
        box = hull * MOUNT  # C_b^n = C_v^n C_b^v
        by, bp, br = box.as_euler("ZYX")
        by %= 2 * math.pi
        snap = Snapshot(DaemonState.ALIGNED, by, 0.01, br, bp, by, 100.0, 0.002, box.as_matrix())
        out = m.vessel_snapshot(snap)
        assert np.allclose(out.C_nb, hull.as_matrix(), atol=1e-12)
        assert math.degrees(out.roll_rad) == pytest.approx(roll, abs=1e-9)
        assert math.degrees(out.pitch_rad) == pytest.approx(pitch, abs=1e-9)
        assert math.degrees(out.heading_rad) == pytest.approx(yaw, abs=1e-9)
        assert out.yaw_rad == out.heading_rad
        # a fixed, known offset adds no uncertainty; the rate and the rest pass through
        assert (out.sigma_rad, out.rate_rad_s, out.progress_pct) == (0.002, 0.01, 100.0)
        assert out.state == snap.state
        # the angles alone (no C_nb) give the same; without a heading, roll and pitch still
        angles_only = m.vessel_snapshot(Snapshot(DaemonState.ALIGNED, by, None, br, bp, by))
        assert angles_only.C_nb is None
        assert math.degrees(angles_only.heading_rad) == pytest.approx(yaw, abs=1e-9)
        level_only = m.vessel_snapshot(Snapshot(DaemonState.MOTION, None, None, br, bp, None))
        assert level_only.heading_rad is None and level_only.yaw_rad is None
        assert math.degrees(level_only.roll_rad) == pytest.approx(roll, abs=1e-9)
        assert math.degrees(level_only.pitch_rad) == pytest.approx(pitch, abs=1e-9)


def test_no_offsets_hand_the_snapshot_through_untouched():
    snap = Snapshot(DaemonState.ALIGNED, 1.0, 0.0, 0.1, 0.2, 1.0, 100.0, 0.001, np.eye(3))
    assert Mounting().vessel_snapshot(snap) is snap
    assert Mounting.from_deg(0, 0, 0, (5.0, 0.0, 0.0)).vessel_snapshot(snap) is snap


def test_reference_down_offset_is_the_lever_arms_drop_on_a_rolling_hull():
    # roll 10 deg to starboard: a point 4 m to starboard goes down by 4 sin(10 deg)
    C_vn = Rotation.from_euler("ZYX", [33.0, 0.0, 10.0], degrees=True).as_matrix()
    assert reference_down_offset_m(C_vn, np.array([0.0, 4.0, 0.0])) == pytest.approx(
        4.0 * math.sin(math.radians(10.0)), abs=1e-12
    )
    assert reference_down_offset_m(np.eye(3), np.array([3.0, 4.0, -1.0])) == 0.0


# ------------------------------------------------------------------ config
@pytest.mark.parametrize(
    "extra, key",
    [
        ("[mounting]\nroll_deg = 181\n", "mounting.roll_deg"),
        ("[mounting]\npitch_deg = -95\n", "mounting.pitch_deg"),
        ("[mounting]\nheading_deg = 400\n", "mounting.heading_deg"),
        ("[mounting]\nlever_arm_m = [1.0, 2.0, 900.0]\n", "mounting.lever_arm_m"),
        ("[mounting]\nlever_arm_m = [1.0, 2.0]\n", "mounting.lever_arm_m"),
        ('[mounting]\nroll_deg = "3"\n', "mounting.roll_deg"),
    ],
)
def test_run_refuses_out_of_range_offsets_with_78_naming_the_key(tmp_path, capsys, extra, key):
    path = _config(tmp_path, extra)
    assert main(["run", "--config", str(path)]) == 78
    assert key in capsys.readouterr().err


# ------------------------------------------------------------------ independent truth
def _hull(t_s):
    """A moored hull swaying: (yaw, pitch, roll) deg of the vessel in NED, (n, 3)."""
    return np.column_stack(
        [
            120.0 + 0.5 * np.sin(2 * np.pi * t_s / 12.0),
            -0.5 + 1.0 * np.sin(2 * np.pi * t_s / 6.7 + 0.7),
            1.0 + 3.0 * np.sin(2 * np.pi * t_s / 10.0),
        ]
    )


@pytest.fixture(scope="module")
def mounted_run(tmp_path_factory):
    """pyins' IMU data of the hull (its own Earth model, at the IMU: the point the hull turns
    about), turned into the axes of a box mounted 3 / -2 / 10 deg off by scipy, with FOG noise,
    through the pipeline with the config's offsets and a lever arm; fed 0.1 s at a time."""
    from pyins import sim

    d = tmp_path_factory.mktemp("mounted")
    pipe = Pipeline(EngineOptions.from_config(load_config(_config(d, _mounting_toml()))))
    plain = Pipeline(EngineOptions.from_config(load_config(_config(d / "plain"))))
    n = int(round(200.0 * RATE))
    t = np.arange(n + 1) / RATE
    ypr = _hull(t)
    rph = ypr[:, ::-1]
    lla = np.tile([45.0, 7.0, 100.0], (n + 1, 1))  # write_config's site
    _, imu = sim.generate_imu(t, lla, rph, sensor_type="increment")
    rng = np.random.default_rng(21)
    to_box = MOUNT.inv()  # C_v^b
    g = to_box.apply(imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()[1:] * RATE)
    a = to_box.apply(imu[["accel_x", "accel_y", "accel_z"]].to_numpy()[1:] * RATE)
    g += white(rng, n, FOG_ARW_RAD_SQRT_S, RATE)
    a += white(rng, n, FOG_VRW_MPS_SQRT_S, RATE)
    block = ImuBlock.from_arrays(t[1:], g, a)
    for k in range(0, len(block), 10):
        piece = block.select(slice(k, k + 10))
        pipe.process(piece)
        plain.process(piece)
    return pipe, plain, t


def _wrap_deg(x):
    return (x + 180.0) % 360.0 - 180.0


def test_vessel_heading_roll_pitch_within_the_units_sigma_on_a_swaying_hull(mounted_run):
    pipe, plain, t = mounted_run
    yaw, pitch, roll = _hull(t[-1:])[0]
    snap = pipe.snapshot.published()
    assert snap.state is not None and snap.state.publishes_heading
    sigma_deg = math.degrees(snap.sigma_rad)
    assert abs(_wrap_deg(math.degrees(snap.heading_rad) - yaw)) < 3 * sigma_deg
    assert abs(math.degrees(snap.roll_rad) - roll) < 0.05
    assert abs(math.degrees(snap.pitch_rad) - pitch) < 0.05
    # the IMU's own angles (no [mounting]) are off by the mounting: the check can fail
    box = plain.snapshot.published()
    assert abs(_wrap_deg(math.degrees(box.heading_rad) - yaw)) > 9.0
    assert abs(math.degrees(box.roll_rad) - roll) > 1.0


def test_vessel_rate_of_turn_and_reference_point_velocity(mounted_run):
    pipe, _plain, t = mounted_run
    dt = 0.1  # the last piece fed
    hull = Rotation.from_euler("ZYX", _hull(np.array([t[-1] - dt, t[-1]])), degrees=True)
    heading = np.unwrap(np.radians(_hull(np.array([t[-1] - dt, t[-1]]))[:, 0]))
    # the piece's mean rate of turn of the vessel, as 127251 carries it
    assert math.degrees(pipe.snapshot.rate_rad_s) == pytest.approx(
        math.degrees((heading[1] - heading[0]) / dt), abs=0.005
    )
    # the IMU stands still (pyins' trajectory is its position): the reference point moves
    # with the hull's rotation, r in NED changing as C_v^n r
    r = np.asarray(LEVER_V_M)
    truth = (hull[1].apply(r) - hull[0].apply(r)) / dt
    st = pipe.mounting_status()
    assert st["roll_deg"] == pytest.approx(3.0) and st["lever_arm_m"] == list(LEVER_V_M)
    got = np.asarray(st["reference_velocity_ned_mps"])
    assert np.linalg.norm(truth) > 0.05  # the point 5 m forward, 2 m up moves
    assert np.allclose(got, truth, atol=0.01), (got, truth)
    # where the point is: off by at most the heading's error on the arm (3 sigma of it)
    atol = np.linalg.norm(r) * 3 * pipe.snapshot.sigma_rad + 1e-3
    assert np.allclose(st["reference_offset_ned_m"], hull[1].apply(r), atol=atol)


def test_engine_rate_of_turn_is_the_vessels_with_an_offset_box(tmp_path):
    """As tests/test_engine_rate_of_turn.py, with the box mounted off the hull: the vessel's
    heading rate from the box's gyro (the box's own heading rate differs)."""
    cfg = load_config(_config(tmp_path, _mounting_toml(lever=(0, 0, 0))))
    pipe = Pipeline(EngineOptions.from_config(cfg))
    dt = 0.001
    t = np.arange(0.0, 12.0, dt)
    ypr = np.column_stack(
        [
            40.0 + 1.5 * np.sin(2 * np.pi * t / 12.0),
            8.0 + 2.0 * np.sin(2 * np.pi * t / 7.0),
            5.0 * np.sin(2 * np.pi * t / 10.0),
        ]
    )
    hull = Rotation.from_euler("ZYX", ypr, degrees=True)
    box = hull * MOUNT
    heading = np.unwrap(np.radians(ypr[:, 0]))
    box_heading = np.unwrap(box.as_euler("ZYX")[:, 0])
    w_ie_n = np.asarray(pipe.site.earth_rate_ned_rad_s)
    n = 50
    errors, box_errors = [], []
    for s in range(0, len(t) - n - 1, 211):
        rel = (box[s : s + n].inv() * box[s + 1 : s + n + 1]).as_rotvec() / dt
        gyro = rel + box[s : s + n].inv().apply(w_ie_n)
        got = pipe._rate_of_turn(box[s].as_matrix(), gyro.sum(axis=0).tolist(), n)
        errors.append(got - (heading[s + n] - heading[s]) / (n * dt))
        box_errors.append(got - (box_heading[s + n] - box_heading[s]) / (n * dt))
    assert np.percentile(np.degrees(np.abs(errors)), 95) < 0.01
    assert np.percentile(np.degrees(np.abs(box_errors)), 95) > 0.05


# ------------------------------------------------------------------ mounting-estimate
def _level_ship_csv(path, seconds=60.0):
    from pyins import sim

    n = int(round(seconds * RATE))
    t = np.arange(n + 1) / RATE
    rph = np.tile([0.0, 0.0, 77.0], (n + 1, 1))
    _, imu = sim.generate_imu(t, np.tile([45.0, 7.0, 100.0], (n + 1, 1)), rph, sensor_type="increment")
    rng = np.random.default_rng(8)
    to_box = MOUNT.inv()
    g = to_box.apply(imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()[1:] * RATE)
    a = to_box.apply(imu[["accel_x", "accel_y", "accel_z"]].to_numpy()[1:] * RATE)
    a += white(rng, n, KVH_VRW_MPS_SQRT_S, RATE)
    block = ImuBlock.from_arrays(t[1:], g, a)
    write_csv(str(path), [block])
    return block


def test_mounting_estimate_prints_the_roll_and_pitch_offsets_to_paste(tmp_path, capsys):
    raw = tmp_path / "level.csv"
    _level_ship_csv(raw)
    cfg = _config(tmp_path, "[mounting]\nheading_deg = 10\n")
    assert main(["mounting-estimate", str(raw), "--config", str(cfg)]) == 0
    out = capsys.readouterr().out
    pasted = tomllib.loads(out[out.index("[mounting]") :])["mounting"]
    # the white noise's mean over 60 s, in angle: VRW / sqrt(T) / g
    expected_sigma_deg = math.degrees(KVH_VRW_MPS_SQRT_S / math.sqrt(60.0) / 9.806)
    assert abs(pasted["roll_deg"] - OFFSETS_DEG[0]) < 4 * expected_sigma_deg + 5e-4
    assert abs(pasted["pitch_deg"] - OFFSETS_DEG[1]) < 4 * expected_sigma_deg + 5e-4
    assert pasted["heading_deg"] == 10.0  # measured by the user, carried over
    assert pasted["lever_arm_m"] == [0, 0, 0]


def test_tilt_sigma_is_the_noise_of_the_mean(tmp_path):
    block = _level_ship_csv(tmp_path / "x.csv", seconds=120.0)
    est = estimate_tilt(block.accel_mps2, RATE)
    expected = KVH_VRW_MPS_SQRT_S / math.sqrt(120.0) / 9.806
    assert 0.6 * expected < est.roll_sigma_rad < 1.6 * expected
    assert 0.6 * expected < est.pitch_sigma_rad < 1.6 * expected
    assert est.pieces == 120
    with pytest.raises(ValueError, match="at least"):
        estimate_tilt(block.accel_mps2[:150], RATE)


def test_mounting_estimate_refuses_a_bad_config_with_78(tmp_path, capsys):
    raw = tmp_path / "x.csv"
    raw.write_text("t,gx,gy,gz,ax,ay,az\n")
    bad = _config(tmp_path, "[mounting]\npitch_deg = 91\n")
    assert main(["mounting-estimate", str(raw), "--config", str(bad)]) == 78
    assert "mounting.pitch_deg" in capsys.readouterr().err
    good = _config(tmp_path / "good")
    assert main(["mounting-estimate", str(raw), "--config", str(good)]) == 1  # no samples: says so
    assert "at least" in capsys.readouterr().err


# ------------------------------------------------------------------ replay
def test_replay_with_a_mounting_equals_the_step_by_step_loop_and_is_the_vessels(low_noise_dir):
    """``replay`` hands out ``process_stepped``'s snapshots, the daemon ``Pipeline.snapshot``:
    with a mounting both are the vessel's, byte for byte the same NMEA 2000 on a swaying
    capture whose attitude the follower carries between solves; and not the IMU's bytes."""
    from gyroservice.daemon.commands import REPLAY_STEP_S, replay
    from gyroservice.drivers import make_driver
    from gyroservice.earth import Site
    from gyroservice.integrity import IntegrityRule
    from gyroservice.output.candump import CandumpReader
    from gyroservice.output.publisher import Nmea2000Publisher
    from gyroservice.sim import ImuErrors
    from gyroservice.sim.trajectory import Trajectory, named_motion, simulate_trajectory
    from gyroservice.wire import nmea2000 as n2k

    d, rate = low_noise_dir, 200.0

    def cfg_for(name, extra):
        path = write_config(
            d / name,
            driver="kvh1750",
            url=str(d / "cap.bin"),
            transport="file",
            rate_hz=rate,
            channel="can0",
            duration_s=30.0,
            sensor=str(d / "lownoise.toml"),
            level="WARNING",
            extra="\n[stationarity]\nmax_rate_dps = 20.0\nmax_vibration_mg = 300.0\n"
            "\n[navigation]\nenabled = false\n" + extra,
        )
        path.write_text(path.read_text().replace('method = "differential"', 'method = "sway"'))
        return load_config(path)

    cfg = cfg_for("mounted", _mounting_toml(lever=(0, 0, 0)))
    traj = Trajectory(Site.from_deg(45.0, 7.0, 100.0), 0.01, -0.02, math.radians(30.0), named_motion("quay"))
    err = ImuErrors.from_profile(cfg.sensor_profile, None)
    b = ImuBlock.concat(list(simulate_trajectory(traj, err, rate, 60.0, seed=4)))
    (d / "cap.bin").write_bytes(make_driver("kvh1750", rate, {}).encode(b))

    pipe = Pipeline(EngineOptions.from_config(cfg), driver=make_driver("kvh1750", rate, {}))
    clock = [0.0]
    n = cfg.output.nmea2000
    pub = Nmea2000Publisher(
        n.channel,
        None,
        n.bitrate,
        source_address=n.source_address,
        priorities=n.priorities.model_dump(),
        log=d / "ref.log",
        wall_clock=lambda: clock[0],
    )
    block = pipe.driver.feed((d / "cap.bin").read_bytes())
    step = int(round(rate * REPLAY_STEP_S))
    rule = IntegrityRule(math.radians(cfg.navigation.degraded_sigma_deg), cfg.aiding.lost_after_s)
    for k in range(0, len(block), step):
        pipe.process(block.select(slice(k, k + step)))
        clock[0] = now = pipe.last_t_s + 1.0 / rate
        snap = pipe.snapshot
        pub.update(snap.published(), rule.judge(snap.state, snap.heading_rad, snap.sigma_rad))
        pub.poll(now)
    pub.close()
    replay(cfg, str(d / "cap.bin"), out=str(d / "out.log"), chunk=36 * 1000 + 7)
    replay(cfg_for("plain", ""), str(d / "cap.bin"), out=str(d / "imu.log"), chunk=36 * 1000 + 7)
    got, want = (d / "out.log").read_text(), (d / "ref.log").read_text()
    assert len(want.splitlines()) > 500
    assert got == want

    def last_heading_deg(log):
        frames = [
            m for m in CandumpReader(str(log)) if (m.arbitration_id >> 8) & 0x1FFFF == n2k.PGN_VESSEL_HEADING
        ]
        raw = int.from_bytes(frames[-1].data[1:3], "little")
        return math.degrees(raw * n2k.HEADING_LSB_RAD)

    # the capture is the box's motion: the vessel is the box turned back by the mounting
    (roll, pitch, yaw), _ = traj.euler_rad(np.array([b.t_s[-1]]))
    box_true = Rotation.from_euler("ZYX", [yaw[0], pitch[0], roll[0]])
    vessel_true = box_true * MOUNT.inv()  # C_v^n = C_b^n C_v^b
    expected_diff = _wrap_deg(
        math.degrees(vessel_true.as_euler("ZYX")[0]) - math.degrees(box_true.as_euler("ZYX")[0])
    )
    vessel, box = last_heading_deg(d / "out.log"), last_heading_deg(d / "imu.log")
    assert abs(_wrap_deg(box - math.degrees(yaw[0]))) < 1.0
    assert abs(expected_diff + 10.0) < 0.5  # about the heading offset, the tilt's share small
    # the same solution under both: they differ by the mounting only (127250's LSB 0.006 deg)
    assert abs(_wrap_deg(vessel - box) - expected_diff) < 0.02
