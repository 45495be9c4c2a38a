"""Hot start through the state file: the file itself (atomic, checksummed, capped), what is
refused (corrupt, truncated, foreign, too old, future-dated: one WARNING, a cold start), and
the quay restart as ``gyroservice replay --state-dir`` twice (the daemon restarting,
data-clocked)."""

import json
import logging
import os
import subprocess
import sys

import numpy as np
import pytest

from gyroservice.config import load_config
from gyroservice.daemon.commands import replay
from gyroservice.daemon.state_keeper import StateKeeper
from gyroservice.state_file import MAX_STATE_BYTES, read_state, state_path, write_state
from tests.helpers.harness import write_config
from tests.helpers.imu_errors import DPH, UG, make_case

T0 = 1_767_000_000.0  # UNIX time of the first recording's first sample
RPH = (2.0, -3.0, 30.0)


def recording(path, t0_s, seed, rph=RPH, duration_s=40.0):
    """A CSV recording (UNIX-time data clock) of a still unit: pyins truth, FOG100 noise and a
    turn-on bias of its own."""
    rng = np.random.default_rng(seed)
    case = make_case(
        rng,
        lat_deg=45.0,
        rph_deg=rph,
        duration_s=duration_s,
        gyro_bias_rad_s=rng.normal(0, 0.02, 3) * DPH,
        accel_bias_mps2=rng.normal(0, 50, 3) * UG,
    )
    b = case.block
    with open(path, "w") as f:
        f.write("t,gx,gy,gz,ax,ay,az\n")
        np.savetxt(f, np.column_stack([b.t_s + t0_s, b.gyro_rad_s, b.accel_mps2]), fmt="%.6f" + ",%.10e" * 6)
    return path


@pytest.fixture
def quay(tmp_path):
    """A config (csv driver, method auto, 25 s alignment) and two recordings 10 min apart."""
    a = recording(tmp_path / "a.csv", T0, 1)
    b = recording(tmp_path / "b.csv", T0 + 40.0 + 600.0, 2)
    cfgp = write_config(
        tmp_path, driver="csv", url=str(a), transport="file", rate_hz=100.0, channel="can0", duration_s=25.0
    )
    text = cfgp.read_text().replace('method = "differential"', 'method = "auto"')
    cfgp.write_text(text.replace("height_m = 100.0", "height_m = 0.0"))
    return cfgp, a, b, tmp_path / "state"


def _replay_cli(cfgp, log, state_dir, out):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "gyroservice",
            "replay",
            str(log),
            "--config",
            str(cfgp),
            "--state-dir",
            str(state_dir),
        ]
        + ["--out", str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout), r.stderr


# ---------------------------------------------------------------- the file
def test_state_file_round_trip_atomic_and_checksummed(tmp_path):
    payload = {"a": 1.5, "b": [None, 2.0], "c": "x"}
    path = write_state(tmp_path, payload)
    assert path == state_path(tmp_path) and read_state(tmp_path).payload == payload
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]  # no temporary left
    text = open(path).read()
    open(path, "w").write(text.replace("1.5", "1.6"))
    got = read_state(tmp_path)
    assert got.payload is None and "checksum" in got.problem
    open(path, "w").write(text[: len(text) // 2])
    got = read_state(tmp_path)
    assert got.payload is None and "not JSON" in got.problem
    open(path, "w").write(text.replace('"schema": 1', '"schema": 99'))
    assert "schema 99" in read_state(tmp_path).problem
    open(path, "wb").write(b" " * (MAX_STATE_BYTES + 1))
    assert "limit" in read_state(tmp_path).problem
    os.unlink(path)
    assert read_state(tmp_path).missing and read_state(tmp_path).problem is None
    with pytest.raises(ValueError):
        write_state(tmp_path, {"a": float("nan")})


def test_the_state_file_is_never_followed_through_a_link_or_a_fifo(tmp_path):
    os.mkfifo(state_path(tmp_path))
    got = read_state(tmp_path)  # does not block
    assert got.payload is None and "FIFO" in got.problem


# ---------------------------------------------------------------- the quay restart
def test_quay_restart_replayed_twice_restores_within_two_seconds_then_confirms(quay):
    cfgp, a, b, state = quay
    first, _ = _replay_cli(cfgp, a, state, a.with_suffix(".candump"))
    assert first["start"] == "cold" and first["first_heading_t_s"] > 20.0
    saved = json.load(open(state_path(state)))["payload"]
    assert saved["data_time_absolute"] is True
    second, err = _replay_cli(cfgp, b, state, b.with_suffix(".candump"))
    assert second["start"] == "restored"
    assert second["first_heading_t_s"] <= 2.0
    hs = second["hot_start"]
    assert hs["age_s"] == pytest.approx(600.0, abs=1.0) and hs["age_basis"] == "data clock"
    grown = np.hypot(saved["heading_sigma_rad"], 0.005 * DPH * hs["age_s"])  # fog100: 0.005 deg/h
    assert hs["heading_sigma_grown_deg"] == pytest.approx(np.degrees(grown), abs=1e-6)
    assert hs["heading_sigma_grown_deg"] > np.degrees(saved["heading_sigma_rad"])
    assert hs["outcome"] == "confirmed" and second["state"] == "ALIGNED"
    assert "WARNING" not in err


def test_quay_restart_in_process_publishes_estimated_then_valid(quay):
    """Through replay's publishing path: the 127250 heading is on the bus by 2 s, RESTORED is
    estimated (THS E) and ALIGNED valid (THS A)."""
    from gyroservice.integrity import IntegrityRule, Verdict

    cfgp, a, b, state = quay
    cfg = load_config(cfgp)
    replay(cfg, str(a), out=str(a.with_suffix(".candump")), state_dir=str(state))
    out = b.with_suffix(".candump")
    pipe, _pub = replay(cfg, str(b), out=str(out), state_dir=str(state))
    assert pipe.start_info.kind == "restored"
    from gyroservice.output.candump import CandumpReader
    from gyroservice.wire.nmea2000 import decode_fix

    t_first = None
    for msg in CandumpReader(str(out)):
        fix = decode_fix(msg.arbitration_id, msg.data)
        if fix is not None and fix.pgn == 127250 and fix.values["heading"] is not None:
            t_first = msg.timestamp
            break
    t0 = float(open(b).readlines()[1].split(",")[0])
    assert t_first is not None and t_first - t0 <= 2.0
    rule = IntegrityRule(np.radians(0.5))
    assert rule.judge(pipe.state, 1.0, 1e-3).verdict is Verdict.VALID
    from gyroservice.state import DaemonState

    assert rule.judge(DaemonState.RESTORED, 1.0, 1e-3).verdict is Verdict.ESTIMATED


@pytest.mark.parametrize("spoil", ["corrupt", "truncated", "foreign", "too old", "future", "schema"])
def test_a_bad_state_is_ignored_with_one_warning_and_the_start_is_cold(quay, spoil, caplog):
    cfgp, a, b, state = quay
    cfg = load_config(cfgp)
    replay(cfg, str(a), publish=False, state_dir=str(state))
    path = state_path(state)
    body = json.load(open(path))
    text = open(path).read()
    if spoil == "corrupt":
        open(path, "w").write(text.replace('"identity"', '"identitY"', 1))
    elif spoil == "truncated":
        open(path, "w").write(text[: len(text) - 40])
    elif spoil == "schema":
        open(path, "w").write(text.replace('"schema": 1', '"schema": 2'))
    else:
        p = body["payload"]
        if spoil == "foreign":
            p["identity"] = "config-sha256:" + "0" * 64
        elif spoil == "too old":
            p["data_t_s"] -= 2 * 86_400.0
        else:
            p["data_t_s"] += 86_400.0
        write_state(state, p)
    with caplog.at_level(logging.WARNING):
        pipe, _ = replay(cfg, str(b), publish=False, state_dir=str(state))
    warnings = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(warnings) == 1, warnings
    why = {
        "corrupt": "checksum",
        "truncated": "not JSON",
        "schema": "schema 2",
        "foreign": "identity differs",
        "too old": "over hot_start_max_age_s",
        "future": "in the future",
    }[spoil]
    assert why in warnings[0]
    assert pipe.start_info.kind == "cold" and pipe.state.value == "ALIGNED"
    assert pipe.start_info.first_heading_t_s > 20.0


def test_a_recording_without_absolute_time_is_not_restored(quay, caplog):
    cfgp, a, b, state = quay
    cfg = load_config(cfgp)
    replay(cfg, str(a), publish=False, state_dir=str(state))
    rel = recording(b.with_name("rel.csv"), 0.0, 3)
    with caplog.at_level(logging.WARNING):
        pipe, _ = replay(cfg, str(rel), publish=False, state_dir=str(state))
    assert pipe.start_info.kind == "cold"
    assert any("age is unknown" in r.getMessage() for r in caplog.records)


def test_keeper_is_off_without_the_directory_and_hot_start_off(quay):
    cfgp, _a, _b, state = quay
    cfg = load_config(cfgp)
    assert not StateKeeper(cfg, directory=str(state / "missing")).enabled
    cfg.alignment.hot_start = False
    keeper = StateKeeper(cfg, directory=str(state), create=True)
    assert not keeper.enabled
