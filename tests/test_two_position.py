"""Two-position alignment: heading below the single-position floor, honest geometry, segmentation."""

import json

import numpy as np
import pytest

from gyroservice.aligners.base import RAD_S_PER_DPH, make_aligner, methods
from gyroservice.aligners.two_position_solver import _observable, _posterior
from gyroservice.cli import main
from gyroservice.earth import OMEGA_IE_RAD_S, Site
from gyroservice.errors import AlignmentError
from gyroservice.quat import exp_so3, exp_so3_n
from gyroservice.samples import ImuBlock
from gyroservice.sim import ImuErrors, Pose, simulate_static
from gyroservice.sim.two_position import final_pose, simulate_two_position, two_position_truth

SITE = Site.from_deg(45.0)
POSE = Pose(SITE, np.radians(1.5), np.radians(-2.0), np.radians(30.0))
EPS_NED = np.array([0.01, 0.05, -0.02]) * RAD_S_PER_DPH  # the issue's case: eps_E = 0.05 deg/h
ERRORS = ImuErrors(
    gyro_bias_rad_s=POSE.C_bn @ EPS_NED,
    accel_bias_mps2=np.array([4e-4, -3e-4, 2e-4]),
    gyro_arw_rad_sqrt_s=np.radians(0.0005) / 60,
    accel_vrw_mps_sqrt_s=0.005884 / 60,
)
FLOOR_DEG = float(np.degrees(EPS_NED[1] / (OMEGA_IE_RAD_S * np.cos(SITE.latitude_rad))))  # 0.27 deg


def _run(
    pose=POSE,
    errors=ERRORS,
    turn_deg=180.0,
    turn_s=10.0,
    first_s=60.0,
    second_s=60.0,
    seed=0,
    block_s=10.0,
    profile=None,
    axis=(0, 0, 1),
    **opts,
):
    a = make_aligner("two-position", pose.site, profile, **opts)
    for b in simulate_two_position(
        pose, errors, 100.0, first_s, turn_deg, turn_s, second_s, seed=seed, block_s=block_s, axis_ned=axis
    ):
        a.update(b)
    return a


def _heading_err_deg(sol, turn_deg=180.0, pose=POSE):
    return float(np.degrees(sol.error_ned_rad(final_pose(pose, turn_deg).C_bn)[2]))


def test_registered():
    assert "two-position" in methods()


def test_simulator_truth_is_the_final_pose():
    t = np.array([0.0, 5.0, 200.0])
    w, f = two_position_truth(POSE, t, 60.0, 137.0, 10.0)
    w1, f1 = POSE.truth_body()
    w2, f2 = final_pose(POSE, 137.0).truth_body()
    assert np.allclose(w[0], w1) and np.allclose(f[0], f1)
    assert np.allclose(w[2], w2, atol=1e-15) and np.allclose(f[2], f2, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_issue_case_beats_the_single_position_floor(seed):
    """eps_E 0.05 deg/h, ARW 0.0005 deg/sqrt(h), 45 deg, 2 x 60 s, 180 deg in 10 s: < 20% of the floor."""
    sol = _run(seed=seed).solution()
    err = _heading_err_deg(sol)
    assert abs(err) < 0.2 * abs(FLOOR_DEG)
    assert abs(err) < 4 * sol.heading_sigma_deg
    assert sol.heading_sigma_deg < 0.1 * abs(FLOOR_DEG)
    assert sol.method == "two-position" and sol.details["turn_deg"] == pytest.approx(180.0, abs=0.01)


def test_single_position_on_the_same_data_sits_on_the_floor():
    """The case is real: coarse on the final window alone has the -eps_E/(W cos L) error."""
    p2 = final_pose(POSE, 180.0)
    a = make_aligner("coarse", SITE)
    for b in simulate_static(p2, ERRORS, 100.0, 60.0, seed=3):
        a.update(b)
    err = float(np.degrees(a.solution().error_ned_rad(p2.C_bn)[2]))
    # accel term nab_E tan L / g is small next to the gyro term here
    assert abs(err) > 0.8 * abs(FLOOR_DEG)


def test_biases_are_estimated_in_the_final_ned():
    sol = _run(seed=7).solution()
    p2 = final_pose(POSE, 180.0)
    eps2 = p2.C_bn.T @ ERRORS.gyro_bias_rad_s / RAD_S_PER_DPH
    nab2 = p2.C_bn.T @ ERRORS.accel_bias_mps2 / (9.80665e-6)
    sg = sol.details["gyro_bias_ned_sigma_dph"]
    sa = sol.details["accel_bias_ned_sigma_ug"]
    assert all(x is not None for x in sol.gyro_bias_ned_dph + sol.accel_bias_ned_ug)
    for j in range(3):
        assert abs(sol.gyro_bias_ned_dph[j] - eps2[j]) < 4 * sg[j] + 1e-4
        assert abs(sol.accel_bias_ned_ug[j] - nab2[j]) < 4 * sa[j] + 0.5
    assert sg[1] < 0.2 * abs(eps2[1])  # the east bias: the one a single position cannot see


@pytest.mark.parametrize("turn_deg", [90.0, -120.0, 45.0])
def test_geometry_penalty_follows_one_over_sin_half_angle(turn_deg):
    sol = _run(turn_deg=turn_deg, seed=11).solution()
    expect = 1.0 / abs(np.sin(np.radians(turn_deg) / 2))
    # the formula assumes the same noise on every axis; the per-axis noise is measured by batch
    # means (60 batches per window: ~18 % scatter in variance), so it holds to ~15 %, not 5 %
    assert sol.details["geometry_penalty"] == pytest.approx(expect, rel=0.2)
    assert sol.details["geometry_penalty_formula"] == pytest.approx(expect, rel=1e-4)
    assert abs(_heading_err_deg(sol, turn_deg)) < 4 * sol.heading_sigma_deg


def test_small_turn_is_refused():
    with pytest.raises(AlignmentError, match="turn between the positions is 12"):
        _run(turn_deg=12.0).solution()
    # the limit is an option
    sol = _run(turn_deg=12.0, min_turn_deg=10.0).solution()
    assert sol.details["geometry_penalty"] > 8


def test_turn_about_east_axis_has_an_honest_large_sigma():
    """About the east axis the east gyro axis does not move: the heading information
    collapses, and the sigma says so (penalty against 180 deg about the vertical)."""
    a = _run(
        axis=(0, 1, 0),
        seed=2,
        pose=Pose(SITE, 0.0, 0.0, 0.0),
        errors=ImuErrors(
            gyro_bias_rad_s=np.array([0.0, 0.05, 0.0]) * RAD_S_PER_DPH,
            gyro_arw_rad_sqrt_s=ERRORS.gyro_arw_rad_sqrt_s,
            accel_vrw_mps_sqrt_s=ERRORS.accel_vrw_mps_sqrt_s,
        ),
    )
    sol = a.solution()
    assert sol.details["turn_axis_from_vertical_deg"] == pytest.approx(90.0, abs=0.1)
    assert sol.details["geometry_penalty"] > 20
    C2 = (exp_so3(np.pi * np.array([0.0, 1.0, 0.0])) @ np.eye(3)).T
    assert abs(np.degrees(sol.error_ned_rad(C2)[2])) < 4 * sol.heading_sigma_deg


def test_null_space_marks_unobservable_combinations():
    A = np.array([[1.0, 1.0, 0.0], [2.0, 2.0, 0.0], [0.0, 0.0, 3.0]])  # p0 + p1 seen, p0 - p1 not
    P, null, D = _posterior(A)
    assert len(null) == 1
    assert _observable(np.array([1.0, 1.0, 0.0]), null, D)
    assert _observable(np.array([0.0, 0.0, 1.0]), null, D)
    assert not _observable(np.array([1.0, 0.0, 0.0]), null, D)
    assert P[2, 2] == pytest.approx(1 / 9)


def test_earth_rotation_during_a_long_turn_is_accounted_for():
    """A 90 s turn: the NED frame turns 0.37 deg (about a body axis with a horizontal
    part) against inertial space meanwhile; the heading stays within its sigma."""
    sol = _run(turn_s=90.0, seed=5).solution()
    assert sol.details["turn_s"] > 90.0
    assert abs(_heading_err_deg(sol)) < 4 * sol.heading_sigma_deg
    assert abs(_heading_err_deg(sol)) < 0.2 * abs(FLOOR_DEG)


def test_block_size_does_not_matter():
    allb = ImuBlock.concat(list(simulate_two_position(POSE, ERRORS, 100.0, 60.0, 180.0, 10.0, 60.0, seed=9)))
    sols = []
    for step in (37, 2500):
        a = make_aligner("two-position", SITE)
        for k in range(0, len(allb), step):
            a.update(allb.select(slice(k, k + step)))
        sols.append(a.solution())
    s1, s2 = sols
    assert np.degrees(np.linalg.norm(s1.error_ned_rad(s2.C_bn))) < 1e-9
    assert s1.heading_sigma_deg == pytest.approx(s2.heading_sigma_deg, rel=1e-9)
    assert s1.samples == s2.samples


@pytest.mark.parametrize("guard_s", [0.0, 2.0, 5.0])
def test_guard_keeps_the_turn_out_of_the_windows(guard_s):
    """Both windows lose guard_s next to the turn; the turn integration gets them."""
    sol = _run(seed=1, guard_s=guard_s).solution()
    # the sensitive test flags the first 1-s window in which the turn starts (t = 60 s)
    assert sol.details["first_window_s"] == pytest.approx(60.0 - guard_s)
    assert sol.details["second_window_s"] == pytest.approx(60.0 - max(guard_s, 1.0))
    assert sol.details["turn_s"] == pytest.approx(10.0 + guard_s + max(guard_s, 1.0))
    assert abs(_heading_err_deg(sol)) < 4 * sol.heading_sigma_deg


def test_solution_before_the_second_window_raises():
    a = make_aligner("two-position", SITE)
    blocks = list(simulate_two_position(POSE, ERRORS, 100.0, 30.0, 180.0, 10.0, 30.0, seed=0, block_s=1.0))
    with pytest.raises(AlignmentError, match="too few samples"):
        a.solution()
    for b in blocks[:25]:
        a.update(b)
    with pytest.raises(AlignmentError, match="no turn found"):
        a.solution()
    for b in blocks[25:35]:
        a.update(b)
    with pytest.raises(AlignmentError, match="turning"):
        a.solution()
    for b in blocks[35:48]:
        a.update(b)
    with pytest.raises(AlignmentError, match="second position"):
        a.solution()
    for b in blocks[48:]:
        a.update(b)
    sol = a.solution()
    assert abs(_heading_err_deg(sol)) < 0.2 * abs(FLOOR_DEG)
    a.reset()
    with pytest.raises(AlignmentError):
        a.solution()


def test_three_positions_use_the_last_two():
    p2 = final_pose(POSE, 180.0)
    blocks = list(simulate_two_position(POSE, ERRORS, 100.0, 40.0, 180.0, 10.0, 40.0, seed=1))
    t_end = blocks[-1].t_s[-1] + 0.01
    blocks += list(simulate_two_position(p2, ERRORS, 100.0, 0.5, 90.0, 8.0, 60.0, seed=2, t0_s=t_end))
    a = make_aligner("two-position", SITE)
    for b in blocks:
        a.update(b)
    sol = a.solution()
    assert sol.details["turn_deg"] == pytest.approx(90.0, abs=0.01)
    assert a.turns_seen == 2
    assert abs(_heading_err_deg(sol, 90.0, pose=p2)) < 4 * sol.heading_sigma_deg


def test_short_stop_inside_the_turn_is_part_of_the_turn():
    """Turn 100 deg, stop 4 s (shorter than min_window_s), turn 80 deg more."""
    b1 = list(simulate_two_position(POSE, ERRORS, 100.0, 60.0, 100.0, 6.0, 4.0, seed=1))
    t = b1[-1].t_s[-1] + 0.01
    pm = final_pose(POSE, 100.0)
    b2 = list(simulate_two_position(pm, ERRORS, 100.0, 0.01, 80.0, 6.0, 60.0, seed=2, t0_s=t))
    a = make_aligner("two-position", SITE)
    for b in b1 + b2:
        a.update(b)
    sol = a.solution()
    assert sol.details["turn_deg"] == pytest.approx(180.0, abs=0.01)
    assert abs(_heading_err_deg(sol)) < 4 * sol.heading_sigma_deg


def test_profile_sigma_includes_bias_instability():
    from gyroservice.config import load_sensor_profile

    prof = load_sensor_profile("fog100")
    s0 = _run(seed=4).solution()
    s1 = _run(seed=4, profile=prof).solution()
    assert s1.heading_sigma_deg > s0.heading_sigma_deg
    assert "bias instability" in s1.sigma_basis and "no sensor profile" in s0.sigma_basis


def test_exp_so3_n_matches_exp_so3():
    rng = np.random.default_rng(0)
    v = np.vstack([rng.normal(size=(5, 3)), 1e-8 * rng.normal(size=(3, 3)), np.zeros((1, 3))])
    E = exp_so3_n(v)
    for i in range(len(v)):
        assert np.allclose(E[i], exp_so3(v[i]), atol=1e-14)


def test_moving_data_without_a_rest_raises():
    a = make_aligner("two-position", SITE)
    n = 3000
    t = np.arange(n) * 0.01
    g = np.tile([0.0, 0.0, 0.3], (n, 1))  # spinning the whole time
    f = np.tile([0.0, 0.0, -9.8], (n, 1))
    a.update(ImuBlock.from_arrays(t, g, f))
    with pytest.raises(AlignmentError, match="moving"):
        a.solution()


def test_unknown_option_is_rejected():
    with pytest.raises(TypeError):
        make_aligner("two-position", SITE, tf_s=0.05)


# ---------------------------------------------------------------- CLI
def test_cli_simulate_and_align_two_position(tmp_path, capsys):
    out = tmp_path / "tp.csv"
    assert (
        main(
            [
                "simulate",
                "--two-position",
                "--lat",
                "45",
                "--heading",
                "30",
                "--duration",
                "60",
                "--turn-deg",
                "180",
                "--turn-s",
                "10",
                "--second-s",
                "60",
                "--sensor",
                "fog100",
                "--seed",
                "3",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert (
        main(["align", str(out), "--lat", "45", "--method", "two-position", "--sensor", "fog100", "--json"])
        == 0
    )
    d = json.loads(capsys.readouterr().out)
    assert d["method"] == "two-position"
    err = (d["heading_deg"] - 210.0 + 180) % 360 - 180  # the FINAL position: 30 + 180
    assert abs(err) < 4 * d["heading_sigma_deg"]
    assert d["details"]["turn_deg"] == pytest.approx(180.0, abs=0.05)
    assert d["details"]["solution_for"].startswith("final position")
    assert all(x is not None for x in d["gyro_bias_ned_dph"])


def test_cli_align_refuses_a_small_turn(tmp_path, capsys):
    out = tmp_path / "tp.csv"
    assert (
        main(
            [
                "simulate",
                "--two-position",
                "--lat",
                "45",
                "--duration",
                "30",
                "--turn-deg",
                "8",
                "--second-s",
                "30",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert main(["align", str(out), "--lat", "45", "--method", "two-position"]) == 2
    err = capsys.readouterr().err
    assert "turn between the positions is 8" in err and "\n" == err[-1] and err.count("\n") == 1
    assert (
        main(["align", str(out), "--lat", "45", "--method", "two-position", "--min-turn-deg", "5", "--json"])
        == 0
    )
    d = json.loads(capsys.readouterr().out)
    # 5 % held with per-sample variances; batch means scatter more (see the penalty test above)
    assert d["details"]["geometry_penalty"] == pytest.approx(1 / np.sin(np.radians(4.0)), rel=0.2)


def test_cli_align_single_position_file_explains(tmp_path, capsys):
    out = tmp_path / "one.csv"
    assert main(["simulate", "--lat", "45", "--duration", "30", "-o", str(out)]) == 0
    capsys.readouterr()
    assert main(["align", str(out), "--lat", "45", "--method", "two-position"]) == 2
    assert "no turn found" in capsys.readouterr().err


# ---------------------------------------------------------------- daemon
def test_daemon_pipeline_finds_the_positions_and_the_turn(tmp_path):
    from gyroservice.config import load_config
    from gyroservice.engine.options import EngineOptions
    from gyroservice.engine.pipeline import ALIGNED, ALIGNING, MOTION, Pipeline
    from tests.helpers.harness import write_config

    p = write_config(
        tmp_path,
        driver="kvh1750",
        url=str(tmp_path / "none.bin"),
        rate_hz=100.0,
        channel="tp",
        duration_s=120.0,
        sensor="fog100",
        n2k_enabled=False,
        extra="\n[navigation]\nenabled = false\n",
    )  # the north finder alone: navigation off (tests/test_engine_navigation.py has it on)
    p.write_text(p.read_text().replace('method = "differential"', 'method = "two-position"'))
    cfg = load_config(p)
    states = []
    pipe = Pipeline(EngineOptions.from_config(cfg), on_state=lambda s, r: states.append((pipe.last_t_s, s)))
    site = Site.from_deg(45.0, 7.0, 100.0)
    pose = Pose(site, np.radians(0.5), np.radians(-1.0), np.radians(75.0))
    err = ImuErrors.from_profile(cfg.sensor_profile, np.random.default_rng(5))
    for b in simulate_two_position(pose, err, 100.0, 60.0, 170.0, 10.0, 80.0, seed=5, block_s=0.5):
        pipe.process(b)
    seq = [s for _, s in states]
    assert MOTION in seq and seq[-1] == ALIGNED
    t_motion = min(t for t, s in states if s == MOTION)
    t_aligned = min(t for t, s in states if s == ALIGNED)
    assert 59.0 < t_motion < 62.0
    assert t_aligned > 60.0 + 10.0 + 60.0  # the second position is held duration_s / 2
    assert seq.index(MOTION) < seq.index(ALIGNED) and ALIGNING in seq
    assert pipe.alignment_errors == 0
    sol = pipe.solution
    assert sol.method == "two-position" and sol.details["turn_deg"] == pytest.approx(170.0, abs=0.05)
    e = np.degrees(sol.error_ned_rad(final_pose(pose, 170.0).C_bn)[2])
    assert abs(e) < 4 * sol.heading_sigma_deg
    assert pipe.snapshot.sigma_rad == pytest.approx(np.radians(sol.heading_sigma_deg))


# ---------------------------------------------------------------- the caller's windows (bind)
_CONFIG = """[site]
latitude_deg = 45.0
[input]
driver = "fog100"
transport = "file"
url = "none.bin"
rate_hz = 100.0
sensor = "fog100"
[stationarity]
max_rate_dps = 0.2
max_vibration_mg = 3.0
window_s = 0.5
[alignment]
method = "two-position"
duration_s = 100.0
"""


def _daemon_aligner(tmp_path, table: str):
    """The two-position aligner as the daemon's pipeline builds and binds it from a config
    with ``table`` as its [alignment.two-position]."""
    from gyroservice.aligners.base import WindowContext
    from gyroservice.config import load_config

    p = tmp_path / "gs.toml"
    p.write_text(_CONFIG + "[alignment.two-position]\n" + table)
    cfg = load_config(p)
    al, st = cfg.alignment, cfg.stationarity
    a = make_aligner(al.method, SITE, cfg.sensor_profile, al.aligner_options())
    a.bind(WindowContext(cfg.input.rate_hz, st.window_s, al.duration_s, st.max_rate_dps, st.max_vibration_mg))
    return a


def test_bind_keeps_the_users_values_and_defaults_the_rest(tmp_path):
    """[stationarity] and duration_s / 2 are defaults for the keys the user left out of
    [alignment.two-position]; a key the user set wins (bind overwrote them all)."""
    a = _daemon_aligner(tmp_path, "max_rate_dps = 0.05\nmin_second_s = 30.0\n")
    assert (a.max_rate_dps, a.min_second_s) == (0.05, 30.0)  # the user's
    assert (a.max_vibration_mg, a.window_s, a.rate_hz) == (3.0, 0.5, 100.0)  # the caller's
    b = _daemon_aligner(tmp_path, "guard_s = 1.0\n")
    assert (b.max_rate_dps, b.max_vibration_mg, b.min_second_s) == (0.2, 3.0, 50.0)
    c = _daemon_aligner(tmp_path, "max_vibration_mg = 0.5\nmin_second_s = 5.0\n")
    assert (c.max_rate_dps, c.max_vibration_mg) == (0.2, 0.5)
    assert c.min_second_s == c.min_window_s == 10.0  # at least min_window_s, as unbound


@pytest.mark.parametrize(
    "table, key, where",
    [
        ("window_s = 1.0\n", "window_s", r"\[stationarity\] window_s"),
        ("rate_hz = 200.0\n", "rate_hz", r"\[input\] rate_hz"),
    ],
)
def test_a_window_figure_the_caller_decides_is_refused_not_overwritten(tmp_path, table, key, where):
    """window_s and rate_hz are the caller's windows: a different value the user set cannot
    win, so the config refuses it (naming both) instead of bind dropping it silently."""
    from gyroservice.aligners.base import WindowContext
    from gyroservice.errors import ConfigError

    with pytest.raises(ConfigError, match=rf"\[alignment.two-position\] {key}: .* differs .*{where}"):
        _daemon_aligner(tmp_path, table)
    same = _daemon_aligner(tmp_path, {"window_s": "window_s = 0.5\n", "rate_hz": "rate_hz = 100.0\n"}[key])
    assert (same.window_s, same.rate_hz) == (0.5, 100.0)
    a = make_aligner("two-position", SITE, **{key: 2.0})  # the library path refuses it as well
    with pytest.raises(ValueError, match=f"{key}: 2 differs"):
        a.bind(WindowContext(100.0, 0.5, 100.0, 0.1, 1.0))
