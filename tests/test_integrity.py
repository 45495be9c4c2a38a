"""Heading integrity decided once (gyroservice.integrity): the rule valid / estimated /
invalid (sigma above the one limit, aiding lost past its timeout, DEGRADED, no heading),
THS mode A / E / V, the status JSON, sd_notify STATUS and the status PGN 65420 all from
that verdict and the one published sigma."""

from __future__ import annotations

import math

import pytest

from gyroservice.config import ConfigError, load_config
from gyroservice.daemon.service import GyroService
from gyroservice.earth import Site
from gyroservice.engine.pipeline import ALIGNED
from gyroservice.integrity import IntegrityRule, Verdict
from gyroservice.output.publisher import Nmea0183Writer
from gyroservice.sim import ImuErrors, Pose, simulate_static
from gyroservice.snapshot import Snapshot
from gyroservice.state import DaemonState
from gyroservice.wire import nmea2000 as n2k
from gyroservice.wire.nmea0183 import THS_MODE, parse_sentence, ths
from tests.helpers.aiding import aiding_config_path

LIMIT = math.radians(0.5)
RULE = IntegrityRule(LIMIT, aiding_lost_after_s=10.0)
S = DaemonState


@pytest.mark.parametrize(
    "state, heading, sigma, age_s, verdict",
    [
        (S.ALIGNED, 1.0, math.radians(0.1), None, Verdict.VALID),
        (S.ALIGNED, 1.0, None, None, Verdict.VALID),  # an unknown sigma alone does not degrade the heading
        (S.ALIGNED, 1.0, math.radians(0.6), None, Verdict.ESTIMATED),
        (S.NAVIGATING, 1.0, math.radians(0.1), 10.5, Verdict.ESTIMATED),  # aiding lost
        (S.NAVIGATING, 1.0, math.radians(0.1), 9.5, Verdict.VALID),
        (S.DEGRADED, 1.0, math.radians(0.1), None, Verdict.ESTIMATED),  # the navigator's own verdict
        (S.ALIGNED, None, math.radians(0.1), 20.0, Verdict.INVALID),
        (S.ALIGNED, math.nan, None, None, Verdict.INVALID),
        (S.MOTION, 1.0, math.radians(0.1), None, Verdict.INVALID),  # a state that carries no heading
        (S.ALIGNING, 1.0, None, None, Verdict.INVALID),
        (S.FAULT, 1.0, None, None, Verdict.INVALID),
        (S.WAITING_STATIONARY, 1.0, None, None, Verdict.INVALID),
    ],
)
def test_rule(state, heading, sigma, age_s, verdict):
    got = RULE.judge(state, heading, sigma, age_s, "the state's reason")
    assert got.verdict is verdict
    assert (got.reason is not None) == (verdict is Verdict.ESTIMATED)
    assert got.heading_out == (verdict is not Verdict.INVALID)
    assert (
        THS_MODE[got.verdict] == {Verdict.VALID: "A", Verdict.ESTIMATED: "E", Verdict.INVALID: "V"}[verdict]
    )


def test_rule_reasons():
    assert RULE.judge(S.ALIGNED, 1.0, math.radians(0.6)).reason == "heading sigma 0.6 deg above 0.5 deg"
    assert RULE.judge(S.ALIGNED, 1.0, None, 11.0).reason == "aiding lost"
    assert RULE.judge(S.DEGRADED, 1.0, None, None, "aiding lost (12 s without a record)").reason == (
        "aiding lost (12 s without a record)"
    )
    # without aiding configured its age does not count
    assert IntegrityRule(LIMIT).judge(S.ALIGNED, 1.0, None, 1e6).verdict is Verdict.VALID


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(sigma_limit_rad=0.0),
        dict(sigma_limit_rad=math.nan),
        dict(sigma_limit_rad=LIMIT, aiding_lost_after_s=-1.0),
    ],
)
def test_rule_refuses_bad_limits(kwargs):
    with pytest.raises(ValueError):
        IntegrityRule(**kwargs)


def test_rule_refuses_a_state_name():
    with pytest.raises(TypeError, match="DaemonState"):
        RULE.judge("ALIGNED", 1.0, None)


def test_one_limit_the_old_key_is_refused(tmp_path):
    cfg_path = aiding_config_path(tmp_path, "integrity", "[output.nmea0183]\nestimated_sigma_deg = 0.3\n")
    with pytest.raises(ConfigError, match=r"estimated_sigma_deg: .*\[navigation\] degraded_sigma_deg"):
        load_config(cfg_path)


def test_ths_sentence_modes():
    assert parse_sentence(ths(math.radians(123.4), estimated=True)) == ["HETHS", "123.4", "E"]
    assert parse_sentence(ths(math.radians(123.4))) == ["HETHS", "123.4", "A"]
    assert parse_sentence(ths(None, estimated=True)) == ["HETHS", "", "V"]


class _Port:
    def __init__(self):
        self.data = b""

    def write(self, b):
        self.data += b
        return len(b)

    def close(self):
        pass


def test_writer_estimated_only_while_valid():
    port = _Port()
    w = Nmea0183Writer("loop://", rate_hz=5.0, serial_factory=lambda *a, **k: port)
    h = math.radians(10.0)
    w.update(Snapshot(ALIGNED, h, 0.0), RULE.judge(ALIGNED, h, math.radians(1.0)))
    w.poll(0.0)
    text = port.data.decode()
    assert text.startswith("$HETHS,10.0,E*") and "$HEHDT,10.0,T*" in text  # HDT unchanged
    w.update(Snapshot(ALIGNED, None, None), RULE.judge(ALIGNED, None, math.radians(1.0)))
    port.data = b""
    w.poll(0.2)
    assert port.data.decode().startswith("$HETHS,,V*")


class _Writer:
    """An output that keeps what it was handed."""

    def __init__(self):
        self.estimated = []
        self.verdicts = []

    def update(self, snapshot, integrity):
        self.verdicts.append(integrity)
        self.estimated.append(integrity.estimated)

    def poll(self, now):
        return 0

    def close(self):
        pass


def _aligned_service(tmp_path, extra: str):
    cfg_path = aiding_config_path(tmp_path, "integrity", extra)
    cfg = load_config(cfg_path)
    writer = _Writer()
    svc = GyroService(cfg, writer0183=writer, status_socket=False, install_signals=False)
    svc.build_outputs()
    pose = Pose(Site.from_deg(45, 7, 100), 0.0, 0.0, 1.0)
    for b in simulate_static(pose, ImuErrors.from_profile(cfg.sensor_profile, None), 100.0, 8.0, block_s=0.5):
        svc.pipeline.process(b)
        svc.deliver()
    assert svc.pipeline.state.publishes_heading  # ALIGNED, or DEGRADED with aiding lost
    return svc, writer


@pytest.mark.parametrize("limit_deg, mode", [(90.0, "A"), (0.001, "E")])
def test_sigma_limit_sets_mode_and_status(tmp_path, limit_deg, mode):
    svc, writer = _aligned_service(tmp_path, f"[navigation]\ndegraded_sigma_deg = {limit_deg}\n")
    sigma_rad = svc.pipeline.snapshot.sigma_rad
    assert sigma_rad is not None and math.radians(0.001) < sigma_rad < math.radians(90.0)
    st = svc.status_dict()
    assert st["ths_mode"] == mode and (st["ths_mode_reason"] is not None) == (mode == "E")
    assert st["heading_sigma_deg"] == pytest.approx(math.degrees(sigma_rad))
    assert writer.estimated[-1] == (mode == "E")
    assert writer.verdicts[-1] is svc.integrity  # the output was handed the status's verdict itself
    line = svc.status_line()
    assert f"1 sigma {math.degrees(sigma_rad):.2f}" in line and (("estimated" in line) == (mode == "E"))
    # the status PGN carries the same sigma (bytes 4-5, 1e-4 rad)
    frame = n2k.encode_gyro_status(ALIGNED, 100.0, sigma_rad, 35)
    assert n2k.decode_gyro_status(frame.arbitration_id, frame.data).heading_sigma_rad == pytest.approx(
        sigma_rad, abs=1e-4
    )


def test_aiding_lost_sets_estimated(tmp_path):
    extra = '[aiding]\nlost_after_s = 2.0\n[aiding.nmea0183]\nenabled = true\nurl = "/nonexistent-gnss"\n'
    svc, writer = _aligned_service(tmp_path, extra)
    st = svc.status_dict()
    assert st["aiding"]["lost"] and st["aiding"]["age_s"] > 2.0
    assert st["ths_mode"] == "E" and st["ths_mode_reason"] == "aiding lost"
    assert writer.estimated[-1] is True
    # a record brings it back to A (at the next delivery)
    from gyroservice.aiding.records import SpeedCourse

    svc.pipeline.aid(SpeedCourse(svc.pipeline.last_t_s, 0.0, 0.0, "test"))
    svc.deliver()
    assert svc.status_dict()["ths_mode"] == "A" and writer.estimated[-1] is False


def test_integrity_change_logged_once_not_per_sigma_update(tmp_path, caplog):
    import logging

    caplog.set_level(logging.INFO, logger="gyroservice.daemon")
    svc, _ = _aligned_service(tmp_path, "[navigation]\ndegraded_sigma_deg = 0.001\n")
    first = [r for r in caplog.records if getattr(r, "event", None) == "integrity"]
    assert [r.ths_mode for r in first] == ["E"]
    pose = Pose(Site.from_deg(45, 7, 100), 0.0, 0.0, 1.0)
    sigmas = set()
    for b in simulate_static(
        pose, ImuErrors.from_profile(svc.cfg.sensor_profile, None), 100.0, 30.0, block_s=0.5, t0_s=8.0, seed=1
    ):
        svc.pipeline.process(b)
        svc.deliver()
        sigmas.add(svc.pipeline.snapshot.sigma_rad)
    assert len(sigmas) > 1  # the sigma was refined (the reason text changed) ...
    assert [
        getattr(r, "ths_mode", None) for r in caplog.records if getattr(r, "event", None) == "integrity"
    ] == ["E"]


def test_aiding_configured_and_none_yet_state_and_ths_agree(tmp_path):
    """A heading fresh from the alignment owes nothing to aiding: with aiding configured and
    no record yet it goes out valid (THS A) while the state says ALIGNED (main said E since
    the aiding clock counted from the first IMU sample, the navigator's from its start);
    once the navigator has gone ``lost_after_s`` without a record both say so: DEGRADED, E."""
    extra = '[aiding]\nlost_after_s = 3.0\n[aiding.nmea0183]\nenabled = true\nurl = "/nonexistent-gnss"\n'
    cfg = load_config(aiding_config_path(tmp_path, "integrity", extra))
    svc = GyroService(cfg, writer0183=_Writer(), status_socket=False, install_signals=False)
    svc.build_outputs()
    pose = Pose(Site.from_deg(45, 7, 100), 0.0, 0.0, 1.0)
    window_s = cfg.stationarity.window_s
    seen = []
    for b in simulate_static(
        pose, ImuErrors.from_profile(cfg.sensor_profile, None), 100.0, 16.0, block_s=window_s
    ):
        svc.pipeline.process(b)
        svc.deliver()
        st = svc.status_dict()
        if svc.pipeline.state.publishes_heading:
            seen.append((st["state"], st["ths_mode"], st["ths_mode_reason"], st["aiding"]["age_s"]))
    assert seen, "never aligned"
    first = seen[0]
    assert first[0] == "ALIGNED" and first[1] == "A", seen
    assert first[3] > cfg.aiding.lost_after_s  # the aiding input itself is reported lost all along
    assert seen[-1][0] == "DEGRADED" and seen[-1][1] == "E", seen
    # window by window, the state and THS say the same
    for state, mode, _, _ in seen:
        assert (state == "DEGRADED") == (mode == "E"), seen
