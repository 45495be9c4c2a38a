"""gyroservice characterize: Allan deviation noise terms recovered from simulated logs."""

import json

import numpy as np
import pytest

from gyroservice.analysis.characterize import (
    DEG,
    G0,
    allan_fit,
    characterize_arrays,
    flicker_noise,
    to_profile,
)
from gyroservice.cli import main
from gyroservice.config import load_sensor_profile
from gyroservice.io_csv import write_csv
from gyroservice.samples import ImuBlock

RATE = 100.0


def _log(seconds, arw_dpsh, floor_dph, vrw_mpsph, floor_ug, seed, rate=RATE):
    rng = np.random.default_rng(seed)
    n = int(seconds * rate)
    g = rng.normal(0.0, arw_dpsh * DEG / 60.0 * np.sqrt(rate), (n, 3)) + flicker_noise(
        n, floor_dph * DEG / 3600, rate, rng, 3
    )
    a = rng.normal(0.0, vrw_mpsph / 60.0 * np.sqrt(rate), (n, 3)) + flicker_noise(
        n, floor_ug * 1e-6 * G0, rate, rng, 3
    )
    g += np.array([5e-5, 1e-5, -5e-5])  # Earth rate and bias: constant, no Allan variance
    a += np.array([0.01, -0.02, -9.806])
    return g, a


@pytest.mark.parametrize("seed", [1, 2])
def test_one_hour_recovers_arw_and_bias_instability(seed):
    """FOG-class: ARW 0.001 deg/sqrt(h), floor 0.01 deg/h (white and flicker cross at
    36 s, well inside the record); 10 ug/sqrt(Hz) VRW, 10 ug floor; 1 h at 100 Hz.
    (With a 0.005 deg/h floor the crossing is at 144 s and 1 h is marginal: see
    docs/guide/characterize.md for the spread.)"""
    g, a = _log(3600.0, 0.001, 0.01, 0.005884, 10.0, seed)
    ch = characterize_arrays(g, a, RATE)
    assert ch.gyro_arw_dpsh == pytest.approx(0.001, rel=0.10)
    assert ch.gyro_bias_instability_dph == pytest.approx(0.01, rel=0.30)
    assert ch.accel_vrw_mpsph == pytest.approx(0.005884, rel=0.10)
    assert ch.accel_bias_instability_ug == pytest.approx(10.0, rel=0.30)
    assert ch.duration_s == pytest.approx(3600.0)


def test_the_simulators_bias_instability_is_the_allan_floor_it_is_given():
    """gyroservice.sim's bias drift (a Gauss-Markov bank) must show the profile's bias
    instability as its Allan floor, as a datasheet means it: 1 h at 100 Hz, ARW 0.001
    deg/sqrt(h), floor 0.01 deg/h; VRW 10 ug/sqrt(Hz), floor 10 ug."""
    from gyroservice.earth import Site
    from gyroservice.samples import ImuBlock
    from gyroservice.sim import ImuErrors, Pose, simulate_static

    e = ImuErrors(
        gyro_arw_rad_sqrt_s=0.001 * DEG / 60,
        accel_vrw_mps_sqrt_s=0.005884 / 60,
        gyro_bias_instability_rad_s=0.01 * DEG / 3600,
        accel_bias_instability_mps2=10e-6 * G0,
    )
    b = ImuBlock.concat(
        list(simulate_static(Pose(Site.from_deg(45.0), 0.0, 0.0, 0.3), e, RATE, 3600.0, seed=4, block_s=60.0))
    )
    ch = characterize_arrays(b.gyro_rad_s, b.accel_mps2, RATE)
    assert ch.gyro_arw_dpsh == pytest.approx(0.001, rel=0.10)
    assert ch.gyro_bias_instability_dph == pytest.approx(0.01, rel=0.30)
    assert ch.accel_bias_instability_ug == pytest.approx(10.0, rel=0.30)


def test_white_noise_only_has_no_floor():
    rng = np.random.default_rng(3)
    n = int(600 * RATE)
    x = rng.normal(0.0, 1e-3, n)
    f = allan_fit(x, RATE)
    assert f.random_walk == pytest.approx(1e-3 / np.sqrt(RATE), rel=0.05)
    # the floor of white noise is zero: whatever the fit leaves is far below the ADEV at the longest tau
    assert f.floor < 0.5 * f.adev[-1]
    # and the measured ADEV follows N/sqrt(tau)
    assert np.allclose(f.adev[:10], f.random_walk / np.sqrt(f.tau_s[:10]), rtol=0.05)


def test_flicker_generator_has_the_requested_plateau():
    rng = np.random.default_rng(4)
    x = flicker_noise(int(2000 * RATE), 2e-6, RATE, rng)[:, 0]
    f = allan_fit(x, RATE)
    assert f.floor == pytest.approx(2e-6, rel=0.2)
    assert f.random_walk < 0.2 * 2e-6  # no white part was put in


def test_profile_keeps_the_unmeasurable_fields_from_base():
    g, a = _log(300.0, 0.15, 0.5, 0.05, 50.0, 5)
    ch = characterize_arrays(g, a, RATE)
    base = load_sensor_profile("fog100")
    p = to_profile(ch, "unit 7", base)
    assert p.gyro_bias_sigma_dph == base.gyro_bias_sigma_dph
    assert p.gyro_scale_factor_sigma_ppm == base.gyro_scale_factor_sigma_ppm
    assert p.gyro_arw_dpsh == pytest.approx(ch.gyro_arw_dpsh, rel=1e-6)
    assert p.rate_hz == RATE and p.name == "unit 7"
    q = to_profile(ch, "unit 8", None)
    assert "NOT measured" in q.notes and q.gyro_bias_sigma_dph > 0


def test_cli_characterize_writes_plot_json_and_a_loadable_profile(tmp_path, capsys):
    """5 min at 100 Hz through the CSV contract (white noise dominates at that length)."""
    g, a = _log(300.0, 0.15, 0.5, 0.05, 50.0, 6)
    n = len(g)
    log = tmp_path / "still.csv"
    write_csv(log, [ImuBlock.from_arrays(np.arange(n) / RATE, g, a)])
    out = tmp_path / "allan"
    prof = tmp_path / "unit.toml"
    rc = main(
        [
            "characterize",
            str(log),
            "--out",
            str(out),
            "--profile-out",
            str(prof),
            "--base",
            "tactical-mems",
            "--json",
        ]
    )
    assert rc == 0
    cap = capsys.readouterr()
    d = json.loads(cap.out)
    assert d["rate_hz"] == pytest.approx(RATE)
    assert d["gyro_arw_dpsh"] == pytest.approx(0.15, rel=0.10)
    assert d["accel_vrw_mpsph"] == pytest.approx(0.05, rel=0.10)
    assert "bias-instability floor needs about an hour" in cap.err
    assert (out / "allan.png").stat().st_size > 10_000
    j = json.loads((out / "allan.json").read_text())
    assert len(j["gyro"]) == 3 and len(j["gyro"][0]["tau_s"]) == len(j["gyro"][0]["adev_si"])
    p = load_sensor_profile(str(prof))  # the service's reader
    assert p.gyro_arw_dpsh == pytest.approx(d["gyro_arw_dpsh"], rel=1e-6)
    assert p.gyro_bias_sigma_dph == load_sensor_profile("tactical-mems").gyro_bias_sigma_dph


def test_cli_characterize_errors_are_one_line(tmp_path, capsys):
    assert main(["characterize", str(tmp_path / "missing.csv")]) == 2
    err = capsys.readouterr().err
    assert "cannot open" in err and err.count("\n") == 1
    short = tmp_path / "short.csv"
    short.write_text("t,gx,gy,gz,ax,ay,az\n" + "".join(f"{i * 0.01:.2f},0,0,0,0,0,-9.8\n" for i in range(20)))
    assert main(["characterize", str(short)]) == 2
    assert "too few samples" in capsys.readouterr().err
