"""Method ``auto``: still -> differential, a turn between two still positions -> two-position,
swaying -> sway; the default of the daemon and of ``gyroservice align``."""

import json

import numpy as np
import pytest

from gyroservice.aligners.base import make_aligner
from gyroservice.attitude import attitude_error_ned
from gyroservice.cli import main
from gyroservice.config import load_config
from gyroservice.config.profiles import load_sensor_profile
from gyroservice.config.sections import AlignmentConfig
from gyroservice.earth import Site
from gyroservice.io_csv import write_csv
from gyroservice.samples import ImuBlock
from gyroservice.sim import ImuErrors, Pose, simulate_static
from gyroservice.sim.trajectory import Trajectory, named_motion, simulate_trajectory
from gyroservice.sim.two_position import simulate_two_position
from gyroservice.state import BaseMotion

RATE = 100.0
FOG = load_sensor_profile("fog100")
SITE = Site.from_deg(50.0, 7.0, 0.0)
STATIC = ["coarse", "coarse-direct", "differential", "fine"]


def windows(block, n=int(RATE)):
    return [block.select(slice(k, k + n)) for k in range(0, len(block), n)]


def fed(method, blocks, **options):
    a = make_aligner(method, SITE, FOG, **options)
    for b in blocks:
        a.update(b)
    return a.solution()


def still_run(seed, duration_s=120.0):
    rng = np.random.default_rng(seed)
    pose = Pose(SITE, *np.radians(rng.uniform([-5, -5, 0], [5, 5, 360])))
    errors = ImuErrors.from_profile(FOG, rng)
    return pose, ImuBlock.concat(list(simulate_static(pose, errors, RATE, duration_s, seed=seed)))


def heading_err_deg(sol, C_bn_true):
    return float(np.degrees(attitude_error_ned(sol.C_bn, C_bn_true)[2]))


def test_still_data_through_auto_is_the_best_static_method():
    """Monte Carlo (CI-sized, 12 runs, fog100 biases and noise, 120 s): auto's heading RMS
    against every static method's on the same seeds (benchmarks/auto_bench.py: bigger)."""
    errs = {m: [] for m in STATIC + ["auto"]}
    for seed in range(12):
        pose, block = still_run(seed)
        C = pose.C_bn
        for m, errs_deg in errs.items():
            sol = fed(m, windows(block))
            errs_deg.append(heading_err_deg(sol, C))
            if m == "auto":
                assert sol.method == "auto" and sol.method_used == "differential"
                assert sol.to_json_dict()["method_used"] == "differential"
    rms = {m: float(np.sqrt(np.mean(np.square(e)))) for m, e in errs.items()}
    best = min(rms[m] for m in STATIC)
    assert rms["auto"] <= 1.05 * best, rms
    # the same samples: auto's result is differential's, to the last bit
    assert errs["auto"] == errs["differential"]


@pytest.mark.parametrize("motion", ["quay", "settle"])
def test_swaying_data_through_auto_is_sway(motion):
    traj = Trajectory(SITE, np.radians(1.0), np.radians(-2.0), np.radians(200.0), named_motion(motion))
    block = ImuBlock.concat(
        list(
            simulate_trajectory(
                traj, ImuErrors.from_profile(FOG, np.random.default_rng(4)), RATE, 120.5, seed=4
            )
        )
    )
    auto = fed("auto", [block])
    sway = fed("sway", windows(block))  # the pieces auto hands it: whole windows, then the tail
    assert auto.method_used == "sway" and auto.details["auto"]["because"] == "swaying base"
    assert auto.samples == sway.samples == len(block)
    np.testing.assert_array_equal(auto.C_bn, sway.C_bn)
    assert auto.heading_sigma_deg == sway.heading_sigma_deg
    # the attitude at the last sample (roll follows the sway)
    roll, _, _ = np.degrees(traj.euler_rad(np.array([block.t_s[-1]]))[0])
    assert abs(auto.roll_deg - float(roll[0])) < 0.05


def test_a_turn_between_two_still_positions_is_two_position():
    pose = Pose(SITE, 0.02, -0.03, np.radians(40.0))
    errors = ImuErrors.from_profile(FOG, np.random.default_rng(5))
    blocks = list(simulate_two_position(pose, errors, RATE, 60.0, 180.0, 10.0, 60.0, seed=5))
    auto = fed("auto", blocks)
    two = fed("two-position", blocks)
    assert auto.method_used == "two-position"
    assert abs(auto.heading_deg - two.heading_deg) < 1e-3


def pyins_still_then_sway(duration_s, sway_from_s):
    """pyins: a still hull whose sway (roll 3 deg / 10 s, pitch 1 deg / 6.7 s) fades in over
    10 s from ``sway_from_s``, FOG white noise."""
    from pyins import sim

    from tests.helpers.imu_errors import FOG_ARW_RAD_SQRT_S, FOG_VRW_MPS_SQRT_S, white

    n = int(round(duration_s * RATE))
    t = np.arange(n + 1) / RATE
    on = np.clip((t - sway_from_s) / 10.0, 0.0, 1.0)
    rph = np.column_stack(
        [
            1.0 + on * 3.0 * np.sin(2 * np.pi * t / 10.0),
            -2.0 + on * np.sin(2 * np.pi * t / 6.7 + 0.7),
            np.full_like(t, 120.0),
        ]
    )
    lla = np.tile([50.0, 7.0, 0.0], (n + 1, 1))
    _, imu = sim.generate_imu(t, lla, rph, sensor_type="increment")
    rng = np.random.default_rng(6)
    g = imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()[1:] * RATE + white(rng, n, FOG_ARW_RAD_SQRT_S, RATE)
    a = imu[["accel_x", "accel_y", "accel_z"]].to_numpy()[1:] * RATE + white(rng, n, FOG_VRW_MPS_SQRT_S, RATE)
    return ImuBlock.from_arrays(t[1:], g, a), rph


def test_still_then_swaying_mid_alignment_switches_to_sway_which_saw_everything():
    block, _rph = pyins_still_then_sway(200.0, 60.0)
    auto = make_aligner("auto", SITE, FOG)
    for w in windows(block[0] if isinstance(block, tuple) else block):
        auto.update(w)
        if w.t_s[-1] < 59.0:
            assert auto.solution().method_used == "differential"
    sol = auto.solution()
    assert sol.method_used == "sway" and auto.sway.samples == len(block)  # never restarted
    v = sol.details["auto"]["verdicts"]
    assert v["swaying"] > 0 and v["still"] >= 59
    heading_true = 120.0
    assert abs((sol.heading_deg - heading_true + 180) % 360 - 180) < 3 * sol.heading_sigma_deg


def test_sway_costs_nothing_on_a_still_base_and_gets_its_look_back_when_the_base_sways():
    """Sway is fed lazily: on a still base it gets no sample (its strapdown and filter are
    most of auto's cost); the still windows wait in a bounded look-back (the newest
    ``sway_lookback_s``) and go to sway at the first window that is not still."""
    _, still = still_run(3, 90.0)
    auto = make_aligner("auto", SITE, FOG, sway_lookback_s=20.0)
    for w in windows(still):
        auto.update(w)
    assert auto.solution().method_used == "differential"
    assert auto.sway.samples == 0
    assert 20 * RATE <= auto._lookback_n <= 21 * RATE  # whole 1 s windows, the newest 20 s
    block, _ = pyins_still_then_sway(200.0, 60.0)
    auto = make_aligner("auto", SITE, FOG, sway_lookback_s=20.0)
    for w in windows(block):
        auto.update(w)
    sol = auto.solution()
    assert sol.method_used == "sway"
    # everything from the first window that is not still (the sway fades in from 60 s over
    # 10 s: that window starts within 60-70 s), and the newest 20 s of still windows before it
    # (whole 1 s windows: 20-21 s)
    after_lo, after_hi = len(block) - 70 * RATE, len(block) - 60 * RATE
    assert after_lo + 20 * RATE <= auto.sway.samples <= after_hi + 21 * RATE, auto.sway.samples
    assert auto.sway.samples < len(block)


def test_auto_is_the_default_method():
    assert AlignmentConfig().method == "auto"


def test_cli_align_defaults_to_auto_and_says_which(tmp_path, capsys):
    _pose, block = still_run(7, 60.0)
    f = tmp_path / "still.csv"
    write_csv(str(f), [block])
    assert main(["align", str(f), "--lat", "50", "--sensor", "fog100", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["method"] == "auto" and out["method_used"] == "differential"
    assert (
        main(["align", str(f), "--lat", "50", "--sensor", "fog100", "--method", "differential", "--json"])
        == 0
    )
    assert json.loads(capsys.readouterr().out)["heading_deg"] == out["heading_deg"]


def test_cli_align_on_swaying_data_defaults_to_sway_at_the_last_sample(tmp_path, capsys):
    traj = Trajectory(SITE, np.radians(1.0), np.radians(-2.0), np.radians(200.0), named_motion("quay"))
    block = ImuBlock.concat(
        list(
            simulate_trajectory(
                traj, ImuErrors.from_profile(FOG, np.random.default_rng(11)), RATE, 100.25, seed=11
            )
        )
    )
    f = tmp_path / "quay.csv"
    write_csv(str(f), [block])
    assert main(["align", str(f), "--lat", "50", "--lon", "7", "--sensor", "fog100", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["method"] == "auto" and out["method_used"] == "sway"
    roll, pitch, yaw = np.degrees(traj.euler_rad(np.array([block.t_s[-1]]))[0])
    assert abs(out["roll_deg"] - float(roll[0])) < 0.05 and abs(out["pitch_deg"] - float(pitch[0])) < 0.05
    assert out["samples"] == len(block)
    d = (out["heading_deg"] - float(yaw[0]) + 180) % 360 - 180
    assert abs(d) < 3 * out["heading_sigma_deg"]
    assert main(["align", str(f), "--lat", "50", "--method", "differential"]) == 2
    err = capsys.readouterr().err
    assert (
        "swaying base: method differential needs a still base (methods auto and sway work on a swaying base)"
        in err
    )
    assert "net attitude change" in err and "; swaying from t=" in err


# ------------------------------------------------------------------ the daemon's pipeline
PIPE_SITE = Site.from_deg(45.0, 7.0, 100.0)  # write_config's site


#: the north finder alone: navigation off (tests/test_engine_navigation.py has it on)
NAV_OFF = "\n[navigation]\nenabled = false\n"


def _service(tmp_path, method, duration_s=60.0):
    from gyroservice.daemon.service import GyroService
    from tests.helpers.harness import write_config

    cfg_path = write_config(
        tmp_path,
        driver="kvh1750",
        url=str(tmp_path / "none.bin"),
        transport="file",
        rate_hz=RATE,
        channel="unused",
        duration_s=duration_s,
        sensor="fog100",
        level="WARNING",
        extra=NAV_OFF,
    )  # these tests look into the aligner after its solution
    text = cfg_path.read_text().replace('method = "differential"', f'method = "{method}"')
    cfg_path.write_text(text)
    return GyroService(load_config(cfg_path))


def _pipeline(tmp_path, method, duration_s=60.0):
    return _service(tmp_path, method, duration_s).pipeline


def quay_blocks(duration_s, seed=8):
    traj = Trajectory(PIPE_SITE, np.radians(1.0), np.radians(-2.0), np.radians(200.0), named_motion("quay"))
    return traj, list(
        simulate_trajectory(
            traj,
            ImuErrors.from_profile(FOG, np.random.default_rng(seed)),
            RATE,
            duration_s,
            seed=seed,
            block_s=0.5,
        )
    )


def test_daemon_auto_aligns_on_a_swaying_base_with_sway(tmp_path):
    pipe = _pipeline(tmp_path, "auto")
    assert pipe.aligner.name == "auto"
    traj, blocks = quay_blocks(150.0)
    states = []
    for b in blocks:
        pipe.process(b)
        states.append((float(b.t_s[-1]), pipe.state.value, pipe.base_motion))
    assert pipe.state.value == "ALIGNED" and pipe.method_used == "sway"
    assert pipe.base_motion is BaseMotion.SWAYING
    # once swaying, never restarted: sway's window is the whole run
    assert pipe.aligner.sway.samples == sum(len(b) for b in blocks) - len(ImuBlock.concat(pipe._pending))
    first_aligned = next(t for t, s, _ in states if s == "ALIGNED")
    assert all(s == "ALIGNED" for t, s, _ in states if t >= first_aligned)
    assert 60.0 <= first_aligned <= 62.0  # the horizon's 60 s, then the first swaying window solves
    sol = pipe.solution
    truth = traj.C_bn(pipe.last_t_s)
    assert abs(heading_err_deg(sol, truth)) < 3 * sol.heading_sigma_deg


def test_daemon_static_method_on_a_swaying_base_is_motion_with_the_reason(tmp_path):
    pipe = _pipeline(tmp_path, "coarse")
    _, blocks = quay_blocks(90.0)
    for b in blocks:
        pipe.process(b)
    assert pipe.state.value == "MOTION" and pipe.base_motion is BaseMotion.SWAYING
    assert pipe.state_reason.startswith(
        "swaying base: method coarse needs a still base (methods auto and sway work on a swaying base): "
    )
    assert pipe.method_used is None


def test_status_json_has_base_motion_and_method_used(tmp_path):
    svc = _service(tmp_path, "auto")
    before = svc.status_dict()
    assert before["base_motion"] is None and before["method_used"] is None
    pose = Pose(PIPE_SITE, 0.01, -0.02, np.radians(75.0))
    svc.pipeline.process(
        ImuBlock.concat(list(simulate_static(pose, ImuErrors.from_profile(FOG, None), RATE, 65.0, seed=9)))
    )
    st = json.loads(json.dumps(svc.status_dict()))
    assert st["state"] == "ALIGNED"
    assert (st["base_motion"], st["method_used"]) == ("still", "differential")


def test_daemon_sway_method_is_not_restarted_by_a_swaying_base(tmp_path):
    """SWAYING_OK (method sway): the provisional MOVING windows of the first 60 s restart it,
    the swaying ones never do."""
    pipe = _pipeline(tmp_path, "sway")
    _, blocks = quay_blocks(150.0)
    events_at_60 = None
    for b in blocks:
        pipe.process(b)
        if events_at_60 is None and b.t_s[-1] >= 61.0:
            events_at_60 = pipe.motion_events
    assert pipe.motion_events == events_at_60  # nothing after the horizon filled
    assert pipe.state.value == "ALIGNED" and pipe.base_motion is BaseMotion.SWAYING
    assert pipe.aligner.samples >= 88 * RATE  # sway's window runs from the first swaying window on


def test_daemon_auto_after_a_turn_between_two_still_positions_is_two_position(tmp_path):
    pipe = _pipeline(tmp_path, "auto")
    pose = Pose(PIPE_SITE, 0.02, -0.03, np.radians(40.0))
    for b in simulate_two_position(
        pose,
        ImuErrors.from_profile(FOG, np.random.default_rng(12)),
        RATE,
        60.0,
        180.0,
        10.0,
        60.0,
        seed=12,
        block_s=0.5,
    ):
        pipe.process(b)
    assert pipe.state.value == "ALIGNED" and pipe.method_used == "two-position"
    assert pipe.solution.details["auto"]["because"] == "a turn between two still positions"
