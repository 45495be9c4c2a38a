"""Hostile numbers: zero, negative, NaN, infinite and huge values in sensor profiles, in
frames and in results end in a clear error or a dropped, counted frame; never in a NaN
output, never in exit 0 with a NaN.

Through ``align``, ``characterize``, ``check-config``, ``run`` (its refusal) and a short
daemon ``replay``; and the guards they rely on (a finite ``Solution``, strict JSON, the
published value). Every JSON any command prints is parsed strictly (``NaN``/``Infinity``
are refused by the parser used here).
"""

from __future__ import annotations

import json
import logging
import math
import os
from pathlib import Path

import numpy as np
import pytest

from gyroservice import jsonsafe
from gyroservice.aligners.base import Solution
from gyroservice.cli import main
from gyroservice.config import SensorProfile, load_sensor_profile
from gyroservice.earth import Site
from gyroservice.errors import AlignmentError
from gyroservice.io_csv import write_csv
from gyroservice.samples import ImuBlock
from gyroservice.sim import ImuErrors, Pose, simulate_static

LAT = 45.0
HEADING_DEG = 30.0
RATE = 100.0


def strict_loads(text: str):
    """json.loads that refuses NaN, Infinity and -Infinity (Python's accepts them)."""

    def refuse(name):
        raise AssertionError(f"non-JSON constant {name} in the output")

    return json.loads(text, parse_constant=refuse)


@pytest.fixture(scope="module")
def still_csv(tmp_path_factory) -> Path:
    """40 s of a still FOG-class unit at 45 N, heading 30 deg, 100 Hz."""
    prof = load_sensor_profile("fog100")
    errors = ImuErrors.from_profile(prof, np.random.default_rng(5))
    pose = Pose(Site.from_deg(LAT), 0.0, 0.0, math.radians(HEADING_DEG))
    path = tmp_path_factory.mktemp("still") / "still.csv"
    write_csv(path, simulate_static(pose, errors, RATE, 40.0, seed=5))
    return path


FIELDS = {  # a valid profile (the built-in fog100's figures) the cases below spoil one key of
    "gyro_bias_sigma_dph": 0.02,
    "gyro_arw_dpsh": 0.001,
    "gyro_bias_instability_dph": 0.005,
    "accel_bias_sigma_ug": 50.0,
    "accel_vrw_mpsph": 0.005884,
    "accel_bias_instability_ug": 10.0,
}


def _profile_text(**values) -> str:
    lines = ['name = "hostile"', "rate_hz = 100.0"]
    for k, v in {**FIELDS, **values}.items():
        lines.append(f"{k} = {v}")
    return "\n".join(lines) + "\n"


# zero is refused only where the alignment divides by it (turn-on bias sigmas, noise
# densities); a bias-instability floor of 0 means "not modelled" and is valid
STRICTLY_POSITIVE = ["gyro_bias_sigma_dph", "gyro_arw_dpsh", "accel_bias_sigma_ug", "accel_vrw_mpsph"]
BAD = (
    [(k, "0.0") for k in STRICTLY_POSITIVE]
    + [(k, v) for k in FIELDS for v in ("-1.0", "nan", "inf", "-inf", "1e300")]
    + [
        ("gyro_scale_factor_sigma_ppm", "-5.0"),
        ("accel_misalignment_sigma_arcsec", "nan"),
        ("rate_hz", "0.0"),
    ]
)


def _write_config(d: Path, log: Path, sensor: str, method: str = "fine", extra: str = "") -> Path:
    cfg = d / "gyroservice.toml"
    cfg.write_text(f"""
[site]
latitude_deg = {LAT}
longitude_deg = 7.0
height_m = 0.0

[input]
driver = "csv"
transport = "file"
url = "{log}"
rate_hz = {RATE}
sensor = "{sensor}"

[alignment]
method = "{method}"
duration_s = 30.0

[output.nmea2000]
enabled = false
{extra}""")
    return cfg


# ---------------------------------------------------------------- sensor profiles
@pytest.mark.parametrize("key,value", BAD, ids=[f"{k}={v}" for k, v in BAD])
def test_bad_profile_value_is_refused_with_the_key_named(tmp_path, capsys, still_csv, key, value):
    """check-config refuses it (its refusal code, 2) naming input.sensor and the key; align
    --sensor refuses it with 78 (EX_CONFIG, as `run` exits) naming the key, printing nothing."""
    bad = tmp_path / "bad.toml"
    if key == "rate_hz":
        bad.write_text(_profile_text().replace("rate_hz = 100.0", f"rate_hz = {value}"))
    else:  # a required key replaced, or an optional one added
        bad.write_text(_profile_text(**{key: value}))
    cfg = _write_config(tmp_path, still_csv, "bad.toml")
    assert main(["check-config", str(cfg)]) == 2
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    assert any(line.startswith("input.sensor:") and key in line for line in err.splitlines()), err
    rc = main(
        ["align", str(still_csv), "--lat", str(LAT), "--method", "fine", "--sensor", str(bad), "--json"]
    )
    out, err = capsys.readouterr()
    assert rc == 78, err
    assert out == "" and key in err and "Traceback" not in err


@pytest.mark.parametrize("value", ["0.0", "nan", "-1.0"])
def test_run_refuses_a_bad_profile_with_78(tmp_path, capsys, still_csv, value):
    """The daemon itself: exit 78 (systemd does not restart it), the key named."""
    (tmp_path / "bad.toml").write_text(_profile_text(accel_bias_sigma_ug=value))
    cfg = _write_config(tmp_path, still_csv, "bad.toml")
    assert main(["run", "--config", str(cfg)]) == 78
    err = capsys.readouterr().err
    assert "accel_bias_sigma_ug" in err and "Traceback" not in err


EXTREMES = {
    "lowest": {
        "gyro_bias_sigma_dph": 1e-6,
        "gyro_arw_dpsh": 1e-7,
        "gyro_bias_instability_dph": 0.0,
        "accel_bias_sigma_ug": 1e-3,
        "accel_vrw_mpsph": 1e-6,
        "accel_bias_instability_ug": 0.0,
    },
    "highest": {
        "gyro_bias_sigma_dph": 1e5,
        "gyro_arw_dpsh": 100.0,
        "gyro_bias_instability_dph": 1e5,
        "accel_bias_sigma_ug": 1e6,
        "accel_vrw_mpsph": 100.0,
        "accel_bias_instability_ug": 1e6,
        "gyro_scale_factor_sigma_ppm": 1e5,
        "gyro_misalignment_sigma_arcsec": 36000.0,
        "accel_scale_factor_sigma_ppm": 1e5,
        "accel_misalignment_sigma_arcsec": 36000.0,
    },
}


@pytest.mark.parametrize("extreme", list(EXTREMES))
@pytest.mark.parametrize("method", ["coarse", "differential", "fine", "sway", "auto"])
def test_profiles_at_the_ends_of_their_ranges_give_a_finite_answer(
    tmp_path, capsys, still_csv, extreme, method
):
    """Every value a profile may hold gives an answer on a still record, finite, its sigmas
    >= 0 (the highest give a sigma of no information, but a number), never NaN."""
    p = tmp_path / f"{extreme}.toml"
    p.write_text(_profile_text(**EXTREMES[extreme]))
    load_sensor_profile(p)  # valid: the ends of the ranges are accepted
    rc = main(["align", str(still_csv), "--lat", str(LAT), "--method", method, "--sensor", str(p), "--json"])
    out, err = capsys.readouterr()
    assert rc == 0 and "Traceback" not in err, err
    d = strict_loads(out)
    for k in ("roll_deg", "pitch_deg", "heading_deg", "heading_sigma_deg", "tilt_sigma_deg"):
        assert math.isfinite(d[k]) and (d[k] >= 0 or "sigma" not in k), (k, d[k])


# ---------------------------------------------------------------- the finite solution
@pytest.mark.parametrize(
    "spoil", ["C_nan", "C_inf", "sigma_nan", "sigma_inf", "sigma_negative", "tilt_nan", "bias_nan"]
)
def test_a_solution_that_is_not_finite_is_an_alignment_error(spoil):
    C = np.eye(3)
    kw: dict = {"heading_sigma_deg": 0.1, "tilt_sigma_deg": 0.01}
    if spoil == "C_nan":
        C[0, 1] = math.nan
    elif spoil == "C_inf":
        C[2, 2] = math.inf
    elif spoil == "sigma_nan":
        kw["heading_sigma_deg"] = math.nan
    elif spoil == "sigma_inf":
        kw["heading_sigma_deg"] = math.inf
    elif spoil == "sigma_negative":
        kw["heading_sigma_deg"] = -0.1
    elif spoil == "tilt_nan":
        kw["tilt_sigma_deg"] = math.nan
    elif spoil == "bias_nan":
        kw["gyro_bias_ned_dph"] = [0.0, None, math.nan]
    with pytest.raises(AlignmentError, match="not finite"):
        Solution("t", C, **kw)
    Solution("t", np.eye(3), 0.1, 0.01)  # and a finite one is a solution


def _zero_accel_prior_profile() -> SensorProfile:
    """What `characterize` wrote for the real recording before: accel_bias_sigma_ug = 0 and
    a zero floor. Validation refuses it now, so it is built past validation, as a caller in
    code could: the alignment itself must still not answer NaN."""
    good = load_sensor_profile("fog100").model_dump()
    good.update(
        accel_bias_sigma_ug=0.0,
        accel_bias_instability_ug=0.0,
        accel_scale_factor_sigma_ppm=None,
        accel_misalignment_sigma_arcsec=None,
    )
    return SensorProfile.model_construct(**good)


def test_fine_with_a_zero_prior_answers_its_limit_not_nan(still_csv, capsys, monkeypatch):
    """The root cause of the NaN heading: a zero prior variance inverted (1/0 information;
    with correlated noise of the means, as a rocking base gives and the real recording
    has, the solve then makes inf - inf: NaN, exit 0). A zero prior is now the tightest one
    the filter represents, so the answer is the limit of small priors: the same heading
    as the smallest valid profile values give, finite, exit 0."""
    from gyroservice import cli
    from gyroservice.aligners import fine

    measured = fine.FineAligner._mean_noise_covariance

    def correlated(est, C_nb):  # the measured variances, correlated 0.5 between all channels
        R = measured(est, C_nb)
        sd = np.sqrt(np.diag(R))
        rho = np.full((6, 6), 0.5)
        np.fill_diagonal(rho, 1.0)
        return rho * np.outer(sd, sd)

    monkeypatch.setattr(fine.FineAligner, "_mean_noise_covariance", staticmethod(correlated))

    def heading(profile) -> dict:
        monkeypatch.setattr(cli.align, "load_profile", lambda name: profile)
        rc = main(["align", str(still_csv), "--lat", str(LAT), "--method", "fine", "--sensor", "x", "--json"])
        out, err = capsys.readouterr()
        assert rc == 0, err
        return strict_loads(out)

    zero = heading(_zero_accel_prior_profile())
    tiny = load_sensor_profile("fog100").model_copy(
        update={
            "accel_bias_sigma_ug": 1e-3,
            "accel_bias_instability_ug": 0.0,
            "accel_scale_factor_sigma_ppm": None,
            "accel_misalignment_sigma_arcsec": None,
        }
    )
    small = heading(tiny)
    assert math.isfinite(zero["heading_deg"]) and math.isfinite(zero["heading_sigma_deg"])
    assert zero["heading_deg"] == pytest.approx(small["heading_deg"], abs=1e-3)
    assert zero["heading_sigma_deg"] == pytest.approx(small["heading_sigma_deg"], rel=1e-2)


def test_a_non_finite_solution_is_an_error_in_align(still_csv, capsys, monkeypatch):
    """Whatever makes an aligner's numbers NaN (here: a corrupt noise estimate injected),
    `align` exits 2 with the reason and prints no heading, text or JSON."""
    from gyroservice.aligners import fine

    monkeypatch.setattr(
        fine.FineAligner, "_mean_noise_covariance", staticmethod(lambda est, C: np.full((6, 6), np.nan))
    )
    for extra in ([], ["--json"]):
        rc = main(["align", str(still_csv), "--lat", str(LAT), "--method", "fine", *extra])
        out, err = capsys.readouterr()
        assert rc == 2 and out == ""
        assert "the solution is not finite" in err and "heading_sigma_deg = nan" in err


def test_the_daemon_never_logs_or_publishes_a_nan_heading(tmp_path, capsys, caplog, still_csv, monkeypatch):
    """A short replay whose aligner produces NaN (the corrupt noise estimate of above): no
    'aligned: heading nan', no solution, no heading in the JSON, exit 1; the failure is
    logged with its reason and the window restarted."""
    from gyroservice.aligners import fine

    monkeypatch.setattr(
        fine.FineAligner, "_mean_noise_covariance", staticmethod(lambda est, C: np.full((6, 6), np.nan))
    )
    cfg = _write_config(tmp_path, still_csv, "fog100")
    with caplog.at_level(logging.INFO, logger="gyroservice"):
        rc = main(["replay", str(still_csv), "--config", str(cfg), "--no-publish"])
    out, _err = capsys.readouterr()
    d = strict_loads(out)
    assert rc == 1 and d["solution"] is None and d["state"] != "ALIGNED"
    msgs = [r.getMessage() for r in caplog.records]
    assert not any("aligned: heading" in m for m in msgs)
    assert not any("nan" in m.lower() and "heading" in m and "not finite" not in m for m in msgs)
    assert any("alignment failed" in m and "not finite" in m for m in msgs)


def test_published_values_are_finite_or_none(caplog):
    from gyroservice.snapshot import Snapshot

    with caplog.at_level(logging.WARNING, logger="gyroservice"):
        p = Snapshot(
            heading_rad=math.nan,
            rate_rad_s=math.inf,
            roll_rad=0.1,
            pitch_rad=-0.2,
            yaw_rad=math.nan,
            sigma_rad=-math.inf,
        )
    assert (p.heading_rad, p.rate_rad_s, p.yaw_rad, p.sigma_rad) == (None, None, None, None)
    assert (p.roll_rad, p.pitch_rad) == (0.1, -0.2)
    assert any("heading_rad was not finite" in r.getMessage() for r in caplog.records)


# ---------------------------------------------------------------- strict JSON
def test_strict_json_names_the_non_finite_value_or_nulls_it_on_purpose():
    obj = {"a": 1.0, "b": [0.0, np.float64(math.nan)], "c": {"d": math.inf}}
    with pytest.raises(jsonsafe.NonFiniteError, match=r"b\[1\], c\.d"):
        jsonsafe.dumps(obj)
    assert strict_loads(jsonsafe.dumps(obj, nonfinite="null")) == {
        "a": 1.0,
        "b": [0.0, None],
        "c": {"d": None},
    }
    assert jsonsafe.nonfinite_paths({"x": np.array([1.0, np.nan])}) == ["x[1]"]
    assert strict_loads(jsonsafe.dumps({"ok": [1, 2.5, None, "s"]})) == {"ok": [1, 2.5, None, "s"]}


def test_solution_json_nulls_a_diagnostic_that_could_not_be_computed():
    s = Solution(
        "t",
        np.eye(3),
        0.1,
        0.01,
        details={"consistency": {"latitude_implied_deg": math.nan}, "cov": np.array([[1.0, math.inf]])},
    )
    d = strict_loads(jsonsafe.dumps(s.to_json_dict()))
    assert d["details"]["consistency"]["latitude_implied_deg"] is None
    assert d["details"]["cov"] == [[1.0, None]]
    assert math.isfinite(d["heading_deg"])


def test_status_json_nulls_and_lists_non_finite_values(caplog):
    from gyroservice.daemon.status import status_json

    with caplog.at_level(logging.WARNING, logger="gyroservice"):
        d = strict_loads(status_json({"heading_deg": math.nan, "nav": {"sigma": math.inf}, "n": 3}))
    assert d["heading_deg"] is None and d["nav"]["sigma"] is None and d["n"] == 3
    assert d["nonfinite_nulled"] == ["heading_deg", "nav.sigma"]
    assert any("not finite" in r.getMessage() for r in caplog.records)


def test_json_log_records_stay_json_with_a_nan_extra():
    from gyroservice.daemon.logging_setup import JsonFormatter

    rec = logging.LogRecord("gyroservice.daemon", logging.INFO, __file__, 1, "aligned", None, None)
    rec.heading_deg = math.nan  # as extra= would set it
    d = strict_loads(JsonFormatter().format(rec))
    assert d["heading_deg"] is None and d["nonfinite_nulled"] == ["heading_deg"]


# ---------------------------------------------------------------- frames
def _csv_with_bad_rows(src: Path, dst: Path, bad: dict[int, str]) -> int:
    """``src`` with the data rows numbered in ``bad`` given a NaN/inf/huge value."""
    lines = src.read_text().splitlines()
    for i, v in bad.items():
        cells = lines[1 + i].split(",")
        cells[1 + i % 6] = v
        lines[1 + i] = ",".join(cells)
    dst.write_text("\n".join(lines) + "\n")
    return len(lines) - 1


def test_nan_and_inf_frames_are_dropped_and_counted_by_the_daemon(tmp_path, capsys, still_csv):
    """A replay of a log with NaN, inf and absurd values in some frames: those frames are
    dropped and counted (nonfinite / out_of_range), the heading from the others is finite."""
    bad = {100: "nan", 2500: "inf", 2600: "-inf", 2700: "NaN", 3000: "1e300"}
    log = tmp_path / "hostile.csv"
    n = _csv_with_bad_rows(still_csv, log, bad)
    cfg = _write_config(tmp_path, log, "fog100", method="differential")
    rc = main(["replay", str(log), "--config", str(cfg), "--no-publish"])
    d = strict_loads(capsys.readouterr().out)
    assert rc == 0
    assert d["driver"]["rejects"] == {"nonfinite": 4, "out_of_range": 1}
    assert d["driver"]["frames_ok"] == n - len(bad)
    err = (d["solution"]["heading_deg"] - HEADING_DEG + 180) % 360 - 180
    assert math.isfinite(err) and abs(err) < 4 * d["solution"]["heading_sigma_deg"]


def test_csv_driver_drops_every_kind_of_non_finite_value():
    from gyroservice_drivers.csv_driver import CsvDriver

    d = CsvDriver(RATE)
    rows = [
        "0.00,0,0,0,0,0,-9.8",
        "0.01,nan,0,0,0,0,-9.8",
        "0.02,0,inf,0,0,0,-9.8",
        "0.03,0,0,0,0,-inf,-9.8",
        "nan,0,0,0,0,0,-9.8",
        "0.05,0,0,1e400,0,0,-9.8",
        "0.06,0,0,0,0,0,-9.8",
    ]
    blk = d.feed(("\n".join(rows) + "\n").encode())
    assert len(blk) == 2 and np.isfinite(blk.gyro_rad_s).all() and np.isfinite(blk.accel_mps2).all()
    assert d.stats.rejects["nonfinite"] == 5


def _rc(argv: list[str]) -> int:
    """main()'s exit code, also for argparse's refusals (which exit through SystemExit)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code or 0)


def test_align_refuses_hostile_arguments_and_values(tmp_path, capsys, still_csv):
    for argv, what in (
        (["--lat", "nan"], "--lat"),
        (["--lat", "45", "--lon", "inf"], "--lon"),
        (["--lat", "45", "--lon", "1e300"], "--lon"),
        (["--lat", "45", "--height", "1e300"], "--height"),
        (["--lat", "45", "--height", "nan"], "--height"),
        (["--lat", "45", "--duration", "nan"], "--duration"),
        (["--lat", "45", "--duration", "-5"], "--duration"),
        (["--lat", "45", "--tf", "inf"], "--tf"),
        (["--lat", "45", "--max-vibration-mg", "-1"], "--max-vibration-mg"),
        (["--lat", "45", "--max-rate-dps", "0"], "--max-rate-dps"),
    ):
        rc = _rc(["align", str(still_csv), *argv])
        out, err = capsys.readouterr()
        assert rc == 2 and out == "" and what in err and "Traceback" not in err, (argv, err)
    for argv, what in (
        (["--duration", "inf"], "--duration"),
        (["--duration", "1e300"], "--duration"),
        (["--rate", "0"], "--rate"),
        (["--lat", "nan"], "--lat"),
        (["--heading", "inf"], "--heading"),
    ):
        rc = _rc(["simulate", "-o", str(tmp_path / "x.csv"), *argv])
        out, err = capsys.readouterr()
        assert rc == 2 and what in err and "Traceback" not in err, (argv, err)
    log = tmp_path / "nan.csv"
    _csv_with_bad_rows(still_csv, log, {10: "nan"})
    assert main(["align", str(log), "--lat", "45"]) == 2
    assert "NaN or infinite value" in capsys.readouterr().err


# ---------------------------------------------------------------- characterize
def _white_log(
    path: Path,
    seconds: float,
    seed: int,
    step_at_s: float | None = None,
    step_deg: float = 0.0,
    constant_gz: bool = False,
    rocking_deg: float = 0.0,
) -> Path:
    """A still unit's white noise (FOG-class levels) with, optionally, a tilt step or a
    roll rocking of ``rocking_deg`` amplitude at 1.8 Hz (a parked vehicle's suspension)."""
    rng = np.random.default_rng(seed)
    n = int(seconds * RATE)
    t = np.arange(n) / RATE
    g = rng.normal(0.0, math.radians(0.001) / 60.0 * math.sqrt(RATE), (n, 3)) + [5e-5, 0.0, -5e-5]
    a = rng.normal(0.0, 0.005884 / 60.0 * math.sqrt(RATE), (n, 3)) + [0.0, 0.0, -9.80665]
    if step_at_s is not None:
        a[t >= step_at_s, 0] += 9.80665 * math.radians(step_deg)
    if rocking_deg:
        w = 2 * math.pi * 1.8
        g[:, 0] += math.radians(rocking_deg) * w * np.cos(w * t)
        a[:, 1] += 9.80665 * math.radians(rocking_deg) * np.sin(w * t)
    if constant_gz:
        g[:, 2] = 1e-5
    write_csv(path, [ImuBlock.from_arrays(t, g, a)])
    return path


def test_characterize_never_writes_a_zero_sigma_and_says_what_it_could_not_resolve(tmp_path, capsys):
    """White noise has no floor: the fit's floor is ~0; the profile gets the record's
    resolution limit (> 0) and the output says which figures are limits. No stationarity
    warning on a still record."""
    log = _white_log(tmp_path / "white.csv", 600.0, 1)
    prof = tmp_path / "p.toml"
    assert (
        main(["characterize", str(log), "--out", str(tmp_path / "o"), "--profile-out", str(prof), "--json"])
        == 0
    )
    out, err = capsys.readouterr()
    s = strict_loads(out)
    assert not s["warnings"] and "not stationary" not in err
    assert s["written_as_resolution_limit"], "white noise has no resolvable floor"
    assert "resolution limit" in err
    p = load_sensor_profile(prof)  # loads: every value inside its range
    for k in (
        "gyro_bias_sigma_dph",
        "gyro_arw_dpsh",
        "accel_bias_sigma_ug",
        "accel_vrw_mpsph",
        "gyro_bias_instability_dph",
        "accel_bias_instability_ug",
    ):
        assert getattr(p, k) > 0 and math.isfinite(getattr(p, k)), k
    d = strict_loads((tmp_path / "o" / "allan.json").read_text())
    for c in d["gyro"] + d["accel"]:
        fl = next(v for k, v in c.items() if k.startswith("floor_") and k[6:] in ("dph", "ug"))
        res = next(v for k, v in c.items() if k.startswith("floor_resolution_"))
        assert fl >= res > 0


def test_characterize_warns_about_a_tilt_step(tmp_path, capsys):
    log = _white_log(tmp_path / "step.csv", 600.0, 2, step_at_s=305.0, step_deg=0.05)
    assert main(["characterize", str(log), "--out", str(tmp_path / "o"), "--json"]) == 0
    s = strict_loads(capsys.readouterr().out)
    assert any("tilt step" in w and "0.050 deg" in w for w in s["warnings"]), s["warnings"]


def test_characterize_warns_about_rocking(tmp_path, capsys):
    """A 0.01 deg roll rocking at 1.8 Hz: the Allan deviation is not the noise model on gx
    and ay (the chi^2 test); the other channels are still."""
    log = _white_log(tmp_path / "rock.csv", 300.0, 4, rocking_deg=0.01)
    assert main(["characterize", str(log), "--out", str(tmp_path / "o"), "--json"]) == 0
    s = strict_loads(capsys.readouterr().out)
    flagged = {w.split(":")[0] for w in s["warnings"] if "not sensor noise" in w}
    assert flagged == {"gx", "ay"}, s["warnings"]


def test_characterize_refuses_a_constant_channel(tmp_path, capsys):
    log = _white_log(tmp_path / "dead.csv", 60.0, 3, constant_gz=True)
    assert main(["characterize", str(log), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "gz is constant" in err and "Traceback" not in err


def test_characterize_refuses_non_finite_samples_and_a_bad_base(tmp_path, capsys):
    log = _white_log(tmp_path / "w.csv", 60.0, 5)
    bad_log = tmp_path / "nan.csv"
    _csv_with_bad_rows(log, bad_log, {300: "inf"})
    assert _rc(["characterize", str(bad_log), "--out", str(tmp_path / "o")]) == 2
    assert "NaN or infinite value" in capsys.readouterr().err
    base = tmp_path / "base.toml"
    base.write_text(_profile_text(gyro_bias_sigma_dph="0.0"))
    assert _rc(["characterize", str(log), "--out", str(tmp_path / "o"), "--base", str(base)]) == 78
    err = capsys.readouterr().err
    assert "gyro_bias_sigma_dph" in err and "Traceback" not in err
    assert _rc(["characterize", str(log), "--out", str(tmp_path / "o"), "--rate", "inf"]) == 2


# ---------------------------------------------------------------- the real recording
def _realdata() -> Path | None:
    env = os.environ.get("GYROSERVICE_REALDATA_DIR")
    d = Path(env) if env else Path(__file__).resolve().parent.parent.parent / "shared" / "realdata"
    return d if (d / "lasergyro.csv").is_file() else None


REAL = _realdata()
needs_real = pytest.mark.skipif(
    REAL is None,
    reason="the real recording lasergyro.csv is not here: set "
    "GYROSERVICE_REALDATA_DIR (or put it in <repo>/../shared/realdata/)",
)


@needs_real
def test_real_recording_characterize_then_fine_never_nan(tmp_path, capsys):
    """The reported case: characterize the parked-vehicle RLG recording (it wrote
    accel_bias_sigma_ug = 0.0), then `align --method fine` with that profile (it printed a
    NaN heading and exited 0). Now: every sigma > 0, the record is called not stationary,
    and fine answers a finite heading (or refuses), never NaN."""
    assert REAL is not None
    prof = tmp_path / "lg.toml"
    assert (
        main(
            [
                "characterize",
                str(REAL / "lasergyro.csv"),
                "--out",
                str(tmp_path / "o"),
                "--profile-out",
                str(prof),
                "--json",
            ]
        )
        == 0
    )
    s = strict_loads(capsys.readouterr().out)
    assert any("tilt step" in w for w in s["warnings"])
    assert any("not sensor noise" in w for w in s["warnings"])
    p = load_sensor_profile(prof)
    assert p.accel_bias_sigma_ug > 0 and p.accel_bias_instability_ug > 0 and p.gyro_bias_sigma_dph > 0
    rc = main(
        [
            "align",
            str(REAL / "lg300.csv"),
            "--lat",
            "34.246048",
            "--height",
            "380",
            "--method",
            "fine",
            "--sensor",
            str(prof),
            "--max-vibration-mg",
            "1000",
            "--max-rate-dps",
            "10",
            "--json",
        ]
    )
    out, err = capsys.readouterr()
    assert rc in (0, 2) and "Traceback" not in err
    if rc == 0:
        d = strict_loads(out)
        assert math.isfinite(d["heading_deg"]) and math.isfinite(d["heading_sigma_deg"])
        # the profile's floors are the rocking base's upper bounds: the sigma must cover
        err_deg = (d["heading_deg"] - 90.6 + 180) % 360 - 180
        assert abs(err_deg) <= 3 * d["heading_sigma_deg"]


@needs_real
def test_real_recording_with_the_old_zero_profile_is_finite(capsys, monkeypatch):
    """The exact figures `characterize` used to write for the recording (accelerometer
    sigmas 0), built past validation: fine answers finite (it printed NaN and exited 0)."""
    from gyroservice import cli

    assert REAL is not None
    old = SensorProfile.model_construct(
        name="characterized lasergyro.csv",
        rate_hz=100.0,
        gyro_bias_sigma_dph=2.63562631,
        gyro_arw_dpsh=0.08081467,
        gyro_bias_instability_dph=2.63562631,
        accel_bias_sigma_ug=0.0,
        accel_vrw_mpsph=0.24099967,
        accel_bias_instability_ug=0.0,
        gyro_scale_factor_sigma_ppm=None,
        gyro_misalignment_sigma_arcsec=None,
        accel_scale_factor_sigma_ppm=None,
        accel_misalignment_sigma_arcsec=None,
        notes=None,
    )
    monkeypatch.setattr(cli.align, "load_profile", lambda name: old)
    rc = main(
        [
            "align",
            str(REAL / "lg300.csv"),
            "--lat",
            "34.246048",
            "--height",
            "380",
            "--method",
            "fine",
            "--sensor",
            "x",
            "--max-vibration-mg",
            "1000",
            "--max-rate-dps",
            "10",
            "--json",
        ]
    )
    out, err = capsys.readouterr()
    assert rc == 0, err
    d = strict_loads(out)
    assert math.isfinite(d["heading_deg"]) and math.isfinite(d["heading_sigma_deg"])
