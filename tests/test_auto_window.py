"""Method ``auto`` never answers from a fragment: it uses all the data since the last real motion
(a turn, travel) with the method that fits the base it saw, says which data it used of the
window (align's text and JSON, the daemon's status), and refuses, naming the motion, where that
is too little of the window. Truth from PyPI ``python-ins`` (tests/helpers/imu_errors.py)."""

import json

import numpy as np
import pytest

from gyroservice.aligners.auto import FRAGMENT_MIN_FRACTION
from gyroservice.cli import main
from gyroservice.io_csv import write_csv
from gyroservice.samples import ImuBlock
from tests.helpers.imu_errors import FOG_ARW_RAD_SQRT_S, FOG_VRW_MPS_SQRT_S, make_case, white

RATE = 100.0
SITE = ["--lat", "45", "--lon", "7"]


def _csv(tmp_path, block, name="run.csv"):
    f = tmp_path / name
    write_csv(str(f), [block])
    return str(f)


def test_a_still_file_says_it_used_all_of_it(tmp_path, capsys):
    case = make_case(np.random.default_rng(1), duration_s=60.0)
    f = _csv(tmp_path, case.block)
    assert main(["align", f, *SITE, "--sensor", "fog100", "--json"]) == 0
    auto = json.loads(capsys.readouterr().out)["details"]["auto"]
    assert auto["data_used_s"] == pytest.approx(60.0, abs=0.02) and auto["window_s"] == pytest.approx(
        60.0, abs=0.02
    )
    assert main(["align", f, *SITE, "--sensor", "fog100"]) == 0
    assert "data     60 of 60 s used: still base" in capsys.readouterr().out


def test_a_knock_on_a_still_base_does_not_leave_auto_with_the_tail(tmp_path, capsys):
    """A knock at 100 s of 120 s (the unit comes back to where it was): the still part restarts
    there, so auto used to answer from the last 20 s; now the base was seen disturbed and sway
    answers from all 120 s, within 3 sigma of the truth."""
    case = make_case(np.random.default_rng(2), duration_s=120.0, knock_at_s=100.0)
    f = _csv(tmp_path, case.block)
    assert main(["align", f, *SITE, "--sensor", "fog100", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    auto = out["details"]["auto"]
    assert out["method_used"] == "sway" and auto["data_used_s"] == pytest.approx(120.0, abs=0.02)
    d = (out["heading_deg"] - 30.0 + 180.0) % 360.0 - 180.0  # make_case's pose: rph 2, -3, 30 deg
    assert abs(d) < 3 * out["heading_sigma_deg"], (d, out["heading_sigma_deg"])


def moving_then_still(still_before_s, moving_s, still_after_s, seed=3):
    """Still at heading 30 deg, then turns at 3 deg/s (+90 deg, -90 deg, ...: a vehicle
    manoeuvring) for ``moving_s``, then still again. pyins increments plus FOG white noise, 45 N."""
    from pyins import sim

    duration_s = still_before_s + moving_s + still_after_s
    n = int(round(duration_s * RATE))
    t = np.arange(n + 1) / RATE
    tau = np.clip(t - still_before_s, 0.0, moving_s) * 3.0  # degrees turned so far
    yaw = 30.0 + 90.0 - np.abs(tau % 180.0 - 90.0)  # a triangle: up 90 deg, down 90 deg, ...
    lla = np.column_stack([np.full_like(t, 45.0), np.full_like(t, 7.0), np.zeros_like(t)])
    _, imu = sim.generate_imu(
        t, lla, np.column_stack([np.full_like(t, 2.0), np.full_like(t, -3.0), yaw]), sensor_type="increment"
    )
    rng = np.random.default_rng(seed)
    g = imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()[1:] * RATE + white(rng, n, FOG_ARW_RAD_SQRT_S, RATE)
    a = imu[["accel_x", "accel_y", "accel_z"]].to_numpy()[1:] * RATE + white(rng, n, FOG_VRW_MPS_SQRT_S, RATE)
    return ImuBlock.from_arrays(t[1:], g, a)


def test_auto_refuses_an_answer_from_a_fragment_of_the_window_and_names_the_motion(tmp_path, capsys):
    """20 s still, 200 s of manoeuvres, 20 s still: two-position can link the two still
    positions, but from 36 of 240 s (< 25 %): refused, with the seconds, the motion and what to do."""
    f = _csv(tmp_path, moving_then_still(20.0, 200.0, 20.0))
    assert main(["align", f, *SITE, "--sensor", "fog100"]) == 2
    err = capsys.readouterr().err
    assert "of 240 s usable" in err and "after the last real motion at t=" in err, err
    assert "align the part after the motion on its own" in err
    assert f"{FRAGMENT_MIN_FRACTION:.0%}" in err


def test_auto_answers_from_the_data_after_a_motion_when_that_is_most_of_the_window(tmp_path, capsys):
    """A 60 deg turn (20 s at 3 deg/s) then 100 s still: the still part after the turn answers,
    and says it used ~100 of 120.5 s."""
    block = moving_then_still(0.5, 20.0, 100.0)
    f = _csv(tmp_path, block)
    assert main(["align", f, *SITE, "--sensor", "fog100", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    auto = out["details"]["auto"]
    assert auto["window_s"] == pytest.approx(120.5, abs=0.02)
    assert 90.0 <= auto["data_used_s"] <= 100.5 and "last_motion" in auto
    d = (out["heading_deg"] - 90.0 + 180.0) % 360.0 - 180.0  # the final yaw: 30 + 60
    assert abs(d) < 3 * out["heading_sigma_deg"], (d, out["heading_sigma_deg"])
