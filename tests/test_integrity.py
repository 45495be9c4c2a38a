"""Integrity outputs: THS mode A / E / V (sigma above the configured limit, aiding lost
past its timeout, no heading), the heading sigma in the status JSON, sd_notify STATUS
and the status PGN 65420 (all from the one published sigma)."""

from __future__ import annotations

import math

import pytest

from tests.helpers.harness import write_config
from gyroservice.config import load_config
from gyroservice.daemon.service import ALIGNED, GyroService
from gyroservice.earth import Site
from gyroservice.output import nmea2000 as n2k
from gyroservice.output.nmea0183 import parse_sentence, ths, ths_mode
from gyroservice.output.publisher import Nmea0183Writer
from gyroservice.sim import ImuErrors, Pose, simulate_static

LIMIT = math.radians(0.5)


@pytest.mark.parametrize("heading, sigma, lost, mode", [
    (1.0, math.radians(0.1), False, "A"),
    (1.0, None, False, "A"),  # an unknown sigma alone does not degrade the heading
    (1.0, math.radians(0.6), False, "E"),
    (1.0, math.radians(0.1), True, "E"),
    (None, math.radians(0.1), True, "V"),
    (math.nan, None, False, "V"),
])
def test_ths_mode(heading, sigma, lost, mode):
    got, reason = ths_mode(heading, sigma, LIMIT, lost)
    assert got == mode
    assert (reason is not None) == (mode == "E")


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
    w.update(math.radians(10.0), 0.0, ALIGNED)
    w.set_estimated(True)
    w.poll(0.0)
    text = port.data.decode()
    assert text.startswith("$HETHS,10.0,E*") and "$HEHDT,10.0,T*" in text  # HDT unchanged
    w.update(None, None, ALIGNED)
    port.data = b""
    w.poll(0.2)
    assert port.data.decode().startswith("$HETHS,,V*")


class _Writer:
    def __init__(self):
        self.estimated = []

    def update(self, *a):
        pass

    def set_estimated(self, flag):
        self.estimated.append(flag)

    def poll(self, now):
        return 0

    def close(self):
        pass


def _aligned_service(tmp_path, extra: str):
    cfg_path = write_config(tmp_path, driver="fog100", url="/nonexistent", rate_hz=100.0, channel="integrity",
                            duration_s=5.0, n2k_enabled=False, extra=extra)
    cfg = load_config(cfg_path)
    writer = _Writer()
    svc = GyroService(cfg, writer0183=writer, status_socket=False, install_signals=False)
    svc._make_outputs()
    pose = Pose(Site.from_deg(45, 7, 100), 0.0, 0.0, 1.0)
    for b in simulate_static(pose, ImuErrors.from_profile(cfg.sensor_profile, None), 100.0, 8.0, block_s=0.5):
        svc.pipeline.process(b)
        svc._deliver()
    assert svc.pipeline.state.publishes_heading  # ALIGNED, or DEGRADED with aiding lost
    return svc, writer


@pytest.mark.parametrize("limit_deg, mode", [(90.0, "A"), (0.001, "E")])
def test_sigma_limit_sets_mode_and_status(tmp_path, limit_deg, mode):
    svc, writer = _aligned_service(tmp_path, f"[output.nmea0183]\nestimated_sigma_deg = {limit_deg}\n")
    sigma_rad = svc.pipeline.snapshot.sigma_rad
    assert sigma_rad is not None and math.radians(0.001) < sigma_rad < math.radians(90.0)
    st = svc.status_dict()
    assert st["ths_mode"] == mode and (st["ths_mode_reason"] is not None) == (mode == "E")
    assert st["heading_sigma_deg"] == pytest.approx(math.degrees(sigma_rad))
    assert writer.estimated[-1] == (mode == "E")
    line = svc._status_line()
    assert f"1 sigma {math.degrees(sigma_rad):.2f}" in line and (("estimated" in line) == (mode == "E"))
    # the status PGN carries the same sigma (bytes 4-5, 1e-4 rad)
    frame = n2k.encode_gyro_status(ALIGNED, 100.0, sigma_rad, 35)
    assert n2k.decode_gyro_status(frame.arbitration_id, frame.data).heading_sigma_rad == pytest.approx(sigma_rad,
                                                                                                       abs=1e-4)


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
    svc._deliver()
    assert svc.status_dict()["ths_mode"] == "A" and writer.estimated[-1] is False


def test_integrity_change_logged_once_not_per_sigma_update(tmp_path, caplog):
    import logging

    caplog.set_level(logging.INFO, logger="gyroservice.daemon")
    svc, _ = _aligned_service(tmp_path, "[output.nmea0183]\nestimated_sigma_deg = 0.001\n")
    first = [r for r in caplog.records if getattr(r, "event", None) == "integrity"]
    assert [r.ths_mode for r in first] == ["E"]
    pose = Pose(Site.from_deg(45, 7, 100), 0.0, 0.0, 1.0)
    sigmas = set()
    for b in simulate_static(pose, ImuErrors.from_profile(svc.cfg.sensor_profile, None), 100.0, 30.0,
                             block_s=0.5, t0_s=8.0, seed=1):
        svc.pipeline.process(b)
        svc._deliver()
        sigmas.add(svc.pipeline.snapshot.sigma_rad)
    assert len(sigmas) > 1  # the sigma was refined (the reason text changed) ...
    assert [getattr(r, "ths_mode", None) for r in caplog.records if getattr(r, "event", None) == "integrity"] == ["E"]
