"""The alerts in the daemon, each raised and cleared by a realistic cause: the base turned
with navigation off (heading lost, until the re-alignment), an alignment whose sigma the
refinement brings under the limit (heading degraded), aiding that stops and comes back
(aiding lost), an accelerometer bias step (sensor fault); each change one WARNING line with
the identifier, the status JSON's ``alerts``, ALR or ALF / ALC on the NMEA 0183 output (a
``file:`` read back with the parser of tests/test_alerts.py), an ACK on the aiding 0183 port
acknowledging."""

from __future__ import annotations

import asyncio
import logging
import math
import uuid
from pathlib import Path

import numpy as np
import pytest

from gyroservice.aiding.records import SpeedCourse
from gyroservice.config import load_config
from gyroservice.constants import MPS2_PER_UG
from gyroservice.daemon.aiding import AidingReaders
from gyroservice.daemon.alerts import AlertMonitor
from gyroservice.daemon.service import GyroService
from gyroservice.earth import Site
from gyroservice.engine import alerts as al
from gyroservice.integrity import INVALID
from gyroservice.output.candump import CandumpReader
from gyroservice.samples import ImuBlock
from gyroservice.sim import ImuErrors, Pose, simulate_static
from gyroservice.state import DaemonState
from gyroservice.wire.candump import format_line
from gyroservice.wire.nmea0183 import sentence
from tests.helpers.aiding import FakePipe, aiding_config_path, until
from tests.helpers.alert_sentences import lines
from tests.helpers.harness import PtyLink, write_config

POSE = Pose(Site.from_deg(45, 7, 100), 0.0, 0.0, 1.0)
BLOCK_S = 0.5


def _service(
    tmp_path: Path, extra: str, sentences: str = "alr", n2k_log: Path | None = None
) -> tuple[GyroService, Path]:
    """An in-process daemon with the 0183 output on a file and the alerts as ``sentences``;
    ``n2k_log``: NMEA 2000 on (a virtual bus) with the alert PGNs, logged there."""
    out = tmp_path / "out.nmea"
    path = write_config(
        tmp_path,
        driver="fog100",
        url="/nonexistent",
        rate_hz=100.0,
        channel=f"alerts-{uuid.uuid4().hex[:8]}",
        duration_s=5.0,
        n2k_enabled=n2k_log is not None,
        n2k_log=None if n2k_log is None else str(n2k_log),
        extra=f'[output.nmea0183]\nenabled = true\nurl = "file:{out}"\nalerts = "{sentences}"\n{extra}',
    )
    if n2k_log is not None:
        path.write_text(
            path.read_text().replace("bitrate = 250000\n", "bitrate = 250000\nalerts = true\n", 1)
        )
    cfg = load_config(path)
    svc = GyroService(cfg, status_socket=False, install_signals=False)
    svc.build_outputs()
    return svc, out


def _run(svc: GyroService, blocks, hook=None) -> list[tuple[float, str, str]]:
    """Process ``blocks`` as the daemon does (deliver, the poll task's alert round, the 0183
    writer's poll), data-clocked; ``hook(t)`` before each delivery. The events, by name."""
    events = []
    for b in blocks:
        t = float(b.t_s[-1])
        svc.pipeline.process(b)
        if hook is not None:
            hook(t)
        svc.deliver()
        events += [(t, e.spec.name, e.change.value) for e in svc.outputs.alerts.tick(svc, svc.integrity, t)]
        for out in svc.outputs.values():
            out.poll(t)
    return events


def _still(cfg, duration_s: float, seed: int = 1):
    return simulate_static(
        POSE, ImuErrors.from_profile(cfg.sensor_profile, None), 100.0, duration_s, block_s=BLOCK_S, seed=seed
    )


def _sent(out: Path) -> list[dict[str, str]]:
    """The alert sentences the 0183 output wrote (its heading sentences left out)."""
    text = out.read_bytes().decode("ascii")
    return lines(
        "".join(s + "\r\n" for s in text.split("\r\n") if s[3:6] in ("ALR", "ALF", "ALC", "ARC", "HBT"))
    )


def _journal(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if getattr(r, "event", None) == "alert"]


def test_a_turn_without_navigation_loses_the_heading_until_it_is_realigned(tmp_path, caplog):
    caplog.set_level(logging.WARNING, logger="gyroservice.daemon.alerts")
    svc, out = _service(tmp_path, "[navigation]\nenabled = false\n")
    turn = (20.0, 22.0)  # s, 3 deg/s about the down axis: 6 deg

    def blocks():
        for still in _still(svc.cfg, 60.0):
            b = still
            if turn[0] <= b.t_s[0] < turn[1]:
                b = ImuBlock.from_arrays(
                    b.t_s, b.gyro_rad_s + np.array([0.0, 0.0, math.radians(3.0)]), b.accel_mps2
                )
            yield b

    events = _run(svc, blocks())
    lost = [(t, c) for t, n, c in events if n == "heading_lost"]
    assert [c for _, c in lost] == ["raised", "cleared"], events
    assert turn[0] <= lost[0][0] <= turn[1] + BLOCK_S  # lost as the turn is seen
    realigned = svc.pipeline.state.publishes_heading
    assert realigned and lost[1][0] > turn[1]
    # the journal: one WARNING line a change, with the identifier
    assert _journal(caplog) == [
        "alert 001 heading_lost raised (no heading (state MOTION))",
        "alert 001 heading_lost cleared",
    ]
    # an alarm rectified unacknowledged: the status says so until acknowledged
    st = {a["name"]: a for a in svc.status_dict()["alerts"]}
    assert (
        st["heading_lost"]["state"] == "rectified_unacknowledged" and not st["heading_lost"]["acknowledged"]
    )
    assert all(st[n]["state"] == "normal" for n in ("heading_degraded", "aiding_lost", "sensor_fault"))
    # ALR on the 0183 output: raised, repeated every 30 s while not normal, cleared
    alr = [m for m in _sent(out) if m["type"] == "ALR"]
    # raised, repeated at the 30 s grid (first poll at 0.49 s) while active, cleared
    assert [(m["alarm_id"], m["condition"], m["ack"]) for m in alr] == [
        ("001", "A", "V"),
        ("001", "A", "V"),
        ("001", "V", "V"),
    ]
    assert all(m["text"] == "HEADING LOST" for m in alr)
    # an ACK read on the aiding 0183 input (the reader's line hook) acknowledges
    assert svc.aiding is not None and svc.aiding.on_line is not None
    assert svc.aiding.on_line(sentence("INACN,111354.50,XYZ,1,,A,C").strip())  # another maker's alert 1
    st = {a["name"]: a for a in svc.status_dict()["alerts"]}
    assert st["heading_lost"]["state"] == "rectified_unacknowledged"
    assert svc.aiding.on_line(sentence("INACK,001").strip())
    assert not svc.aiding.on_line(
        sentence("GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W").strip()
    )
    st = {a["name"]: a for a in svc.status_dict()["alerts"]}
    assert st["heading_lost"]["state"] == "normal" and st["heading_lost"]["acknowledged"]
    svc.outputs["nmea0183"].poll(61.0)
    last = [m for m in _sent(out) if m["type"] == "ALR"][-1]
    assert (last["alarm_id"], last["condition"], last["ack"]) == ("001", "V", "A")
    assert _journal(caplog)[-1] == "alert 001 heading_lost acknowledged by ACK"


def test_degraded_at_the_alignment_and_cleared_as_the_refinement_brings_sigma_under(tmp_path):
    # a first pass learns the alignment's sigma and the refined one; the limit sits between
    probe, _ = _service(tmp_path / "probe", "[navigation]\nenabled = false\n")
    sigmas = []
    _run(probe, _still(probe.cfg, 40.0), hook=lambda t: sigmas.append((t, probe.pipeline.snapshot.sigma_rad)))
    known = [(t, s) for t, s in sigmas if s is not None]
    (first_t, first), refined = known[0], min(s for _, s in known)
    assert refined < first * al.DEGRADED_CLEAR_RATIO  # the case needs a refinement past the band
    limit_deg = math.degrees((first + refined / al.DEGRADED_CLEAR_RATIO) / 2.0)
    svc, out = _service(
        tmp_path / "run", f"[navigation]\nenabled = false\ndegraded_sigma_deg = {limit_deg:.6f}\n"
    )
    events = [(t, c) for t, n, c in _run(svc, _still(svc.cfg, 40.0)) if n == "heading_degraded"]
    assert [c for _, c in events] == ["raised", "cleared"]
    raised_t, cleared_t = events[0][0], events[1][0]
    wait_s = al.HEADING_DEGRADED.raise_after_s
    assert wait_s - 1e-6 <= raised_t - first_t <= wait_s + BLOCK_S  # the first heading, then its wait
    assert cleared_t - raised_t > al.HEADING_DEGRADED.clear_after_s
    alr = [m for m in _sent(out) if m["type"] == "ALR" and m["alarm_id"] == "002"]
    # raised; cleared before the first repeat, and a warning needs no acknowledgement once
    # its cause is gone (normal: acknowledge state A)
    assert [(m["condition"], m["ack"]) for m in alr] == [("A", "V"), ("V", "A")]


def test_aiding_lost_and_back_in_alf_with_the_cyclic_list(tmp_path):
    svc, out = _service(
        tmp_path,
        '[aiding]\nlost_after_s = 3.0\n[aiding.nmea0183]\nenabled = true\nurl = "/nonexistent-gnss"\n',
        sentences="alf",
    )

    def aid(t):
        if 30.0 <= t < 80.0:  # a GNSS that comes late, then stops
            svc.pipeline.aid(SpeedCourse(t, 0.0, 0.0, "test"))

    events = [(t, c) for t, n, c in _run(svc, _still(svc.cfg, 100.0), hook=aid) if n == "aiding_lost"]
    assert [c for _, c in events] == ["raised", "cleared", "raised"]
    assert events[0][0] < 30.0 and 30.0 + al.AIDING_LOST.clear_after_s <= events[1][0] < 45.0
    assert 80.0 + 3.0 <= events[2][0] <= 80.0 + 3.0 + 2 * BLOCK_S
    got = _sent(out)
    alf = [(m["alert_id"], m["state"], m["priority"], m["category"]) for m in got if m["type"] == "ALF"]
    assert alf == [("3", "V", "C", "B"), ("3", "N", "C", "B"), ("3", "V", "C", "B")]
    alc = [m for m in got if m["type"] == "ALC"]
    assert len(alc) == 4  # 0, 30, 60, 90 s
    listed = [[e[1] for e in m["entries"]] for m in alc]
    assert listed[1] == ["3"] and listed[2] == [] and listed[3] == ["3"]
    assert sum(m["type"] == "HBT" for m in got) == 2  # 0 and 60 s


def test_a_bias_step_is_a_sensor_fault_held_then_cleared(tmp_path, caplog):
    """Raised once the step is seen, held FAULT_HOLD_S, cleared; the NMEA 2000 heartbeat
    (126993, read by canboat's decoder) says Fault while it is raised."""
    decoder = pytest.importorskip("nmea2000.decoder")
    caplog.set_level(logging.WARNING, logger="gyroservice.daemon.alerts")
    log = tmp_path / "n2k.log"
    svc, _ = _service(tmp_path, "[navigation]\nenabled = false\n", n2k_log=log)
    step_t = 60.0

    def blocks():
        for still in _still(svc.cfg, 200.0):
            b = still
            if b.t_s[0] >= step_t:
                b = ImuBlock.from_arrays(
                    b.t_s, b.gyro_rad_s, b.accel_mps2 + np.array([0.0, 300.0 * MPS2_PER_UG, 0.0])
                )
            yield b

    events = [(t, c) for t, n, c in _run(svc, blocks()) if n == "sensor_fault"]
    assert [c for _, c in events] == ["raised", "cleared"]
    assert len(svc.pipeline.bias_steps.steps) == 1
    assert step_t < events[0][0] < step_t + 30.0
    held = events[1][0] - events[0][0]
    assert (
        al.FAULT_HOLD_S + al.SENSOR_FAULT.clear_after_s - BLOCK_S
        <= held
        <= al.FAULT_HOLD_S + al.SENSOR_FAULT.clear_after_s + BLOCK_S
    )
    assert _journal(caplog)[0] == "alert 004 sensor_fault raised (driver faults 0, bias steps 1)"
    svc.outputs.close()
    dec = decoder.NMEA2000Decoder()
    beats, alerts, texts = [], [], []
    for msg in CandumpReader(log):
        pgn = (msg.arbitration_id >> 8) & 0x3FFFF
        decoded = dec.decode(format_line(msg, "can0"))  # fast packets: None until the last frame
        if decoded is None or pgn not in (126993, 126983, 126985):
            continue
        fields = {f.id: f.value for f in decoded.fields}
        if pgn == 126993:
            beats.append((fields["sequenceCounter"], fields["dataTransmitOffset"], fields["equipmentStatus"]))
        elif pgn == 126983:
            alerts.append(
                (
                    msg.timestamp,
                    fields["alertId"],
                    fields["alertType"],
                    fields["alertCategory"],
                    fields["alertState"],
                    fields["alertOccurrenceNumber"],
                    fields["dataSourceNetworkIdName"],
                )
            )
        else:
            texts.append((fields["alertId"], fields["alertTextDescription"], fields["alertOccurrenceNumber"]))
    assert len(beats) == 4  # at the start, 60, 120 and 180 s
    assert [b[0] for b in beats] == [0, 1, 2, 3] and all(b[1] == pytest.approx(60.0) for b in beats)
    raised, cleared = events[0][0], events[1][0]
    assert raised < 120.5 < cleared  # the third beat falls inside the fault
    assert [b[2] for b in beats] == ["Operational", "Operational", "Fault", "Operational"]
    # 126983 / 126985 (``[output.nmea2000] alerts``): on the raise and the clear, 126983 every
    # 10 s in between; from our NAME
    publisher = svc.outputs["nmea2000"]
    name = publisher.name.to_int()  # type: ignore[attr-defined]
    assert {a[1:4] + a[5:] for a in alerts} == {(4, "Warning", "Technical", 1, name)}
    states = [a[4] for a in alerts]
    assert states[-1] == "Normal" and set(states[:-1]) == {"Active"}
    n_repeats = len(states) - 2
    assert int((cleared - raised) // 10.0) - 1 <= n_repeats <= int((cleared - raised) // 10.0) + 1
    assert texts == [(4, "IMU FAULT", 1), (4, "IMU FAULT", 1)]


def test_an_ack_on_the_aiding_port_acknowledges_and_aiding_still_comes_through(tmp_path):
    gnss = str(tmp_path / "gnss")
    cfg = load_config(
        aiding_config_path(tmp_path, "ack", f'[aiding.nmea0183]\nenabled = true\nurl = "{gnss}"\n')
    )
    monitor = AlertMonitor()
    monitor.set.evaluate(al.AlertInputs(INVALID, DaemonState.FAULT, None, 1.0), 0.0)
    lost = monitor.set.get(al.HEADING_LOST.alert_id)
    assert lost is not None and lost.state is al.AlertState.ACTIVE_UNACKNOWLEDGED
    pipe = FakePipe(3.5)
    readers = AidingReaders(cfg, lambda: pipe)
    readers.on_line = monitor.command
    src = readers.sources["nmea0183"]
    link = PtyLink(gnss)
    rmc = sentence("GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W").encode()

    async def main():
        task = asyncio.create_task(readers.tasks()["aiding-nmea0183"])
        try:
            assert await until(lambda: src.connected)
            link.write(sentence("INACK,001").encode() + rmc + b"$INACK,001*00\r\n")
            assert await until(lambda: len(pipe.records) == 2)
            assert await until(lambda: lost.state is al.AlertState.ACTIVE_ACKNOWLEDGED)
        finally:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
            link.close()

    asyncio.run(main())
    assert monitor.commands_refused == 1  # the one with the bad checksum
    assert src.status()["received"] == {"0183:RMC": 2}
    assert src.status()["rejected"] == {}  # the ACKs were not aiding: neither taken nor refused


@pytest.mark.parametrize("bad", ["off", "alr", "alf"])
def test_the_alerts_key_is_checked_by_the_config(tmp_path, bad):
    from gyroservice.config import ConfigError

    path = aiding_config_path(
        tmp_path, "cfg", f'[output.nmea0183]\nenabled = true\nurl = "file:{tmp_path}/o"\nalerts = "{bad}"\n'
    )
    assert load_config(path).output.nmea0183.alerts == bad
    path.write_text(path.read_text().replace(f'alerts = "{bad}"', 'alerts = "alarms"'))
    with pytest.raises(ConfigError, match="alerts"):
        load_config(path)


def test_replay_writes_the_alerts_on_the_data_clock(tmp_path, caplog):
    """``gyroservice replay`` with the 0183 output on a file: the same alert sentences, data-
    clocked (a replay has no time of day: the time field is null)."""
    from gyroservice.daemon.commands import replay
    from gyroservice.drivers import make_driver

    caplog.set_level(logging.WARNING, logger="gyroservice.daemon.alerts")
    out = tmp_path / "out.nmea"
    cfg = load_config(
        write_config(
            tmp_path,
            driver="kvh1750",
            url=str(tmp_path / "cap.bin"),
            transport="file",
            rate_hz=100.0,
            channel="replay",
            duration_s=5.0,
            n2k_enabled=False,
            level="WARNING",
            extra=f'[navigation]\nenabled = false\n[output.nmea0183]\nenabled = true\nurl = "file:{out}"\n'
            'alerts = "alr"\n',
        )
    )
    turn = (20.0, 22.0)
    blocks = []
    for still in _still(cfg, 60.0):
        b = still
        if turn[0] <= b.t_s[0] < turn[1]:
            b = ImuBlock.from_arrays(
                b.t_s, b.gyro_rad_s + np.array([0.0, 0.0, math.radians(3.0)]), b.accel_mps2
            )
        blocks.append(b)
    (tmp_path / "cap.bin").write_bytes(make_driver("kvh1750", 100.0, {}).encode(ImuBlock.concat(blocks)))
    pipe, _ = replay(cfg, str(tmp_path / "cap.bin"))
    assert pipe.motion_events >= 1 and pipe.state.publishes_heading
    alr = [m for m in _sent(out) if m["type"] == "ALR"]
    assert [(m["alarm_id"], m["condition"], m["ack"], m["time"]) for m in alr] == [
        ("001", "A", "V", ""),
        ("001", "A", "V", ""),  # the 30 s repeat, on the data clock
        ("001", "V", "V", ""),
    ]
    assert _journal(caplog) == [
        "alert 001 heading_lost raised (no heading (state MOTION))",
        "alert 001 heading_lost cleared",
    ]


def test_acn_acknowledges_asks_again_or_is_refused_with_arc():
    """ALF mode: ACN A acknowledges, ACN Q brings the alert's ALF again, O and S (not
    offered) and an unknown identifier are answered by ARC."""
    from types import SimpleNamespace

    writer = SimpleNamespace(extra=None)
    cfg = SimpleNamespace(output=SimpleNamespace(nmea0183=SimpleNamespace(alerts="alf", talker="HE")))
    monitor = AlertMonitor(wall_clock=lambda: 0.0)
    monitor.attach(cfg, {"nmea0183": writer})
    assert writer.extra is not None
    writer.extra(0.0)  # the first ALC and HBT
    monitor.set.evaluate(al.AlertInputs(INVALID, DaemonState.FAULT, None, 1.0), 1.0)
    assert [m["type"] for m in lines(writer.extra(1.0))] == ["ALF"]
    assert monitor.command(sentence("INACN,000001.00,,1,,A,C").strip(), 2.0)
    (alf,) = lines(writer.extra(2.0))
    assert (alf["type"], alf["alert_id"], alf["state"]) == ("ALF", "1", "A")  # active-acknowledged
    assert monitor.command(sentence("INACN,000001.00,,1,,Q,C").strip(), 3.0)
    assert [(m["type"], m["alert_id"], m["state"]) for m in lines(writer.extra(3.0))] == [("ALF", "1", "A")]
    for line in ("INACN,000001.00,,1,,O,C", "INACN,000001.00,,1,,S,C", "INACN,000001.00,,77,,A,C"):
        assert monitor.command(sentence(line).strip(), 4.0)
    arcs = [(m["type"], m["alert_id"], m["command"]) for m in lines(writer.extra(4.0))]
    assert arcs == [("ARC", "1", "O"), ("ARC", "1", "S"), ("ARC", "77", "A")]
    assert monitor.commands_refused == 3


def test_a_flood_of_bad_commands_is_counted_logged_once_and_answered_boundedly(caplog):
    from types import SimpleNamespace

    from gyroservice.output.alerts_0183 import MAX_QUEUED

    caplog.set_level(logging.DEBUG, logger="gyroservice.daemon.alerts")
    writer = SimpleNamespace(extra=None)
    cfg = SimpleNamespace(output=SimpleNamespace(nmea0183=SimpleNamespace(alerts="alf", talker="HE")))
    monitor = AlertMonitor(wall_clock=lambda: 0.0)
    monitor.attach(cfg, {"nmea0183": writer})
    assert writer.extra is not None
    writer.extra(0.0)
    for k in range(100):
        assert monitor.command("$INACK,001*00", 1.0)  # bad checksum
        assert monitor.command(sentence(f"INACN,000001.00,,{k + 100},,S,C").strip(), 1.0)  # unknown, S
    assert monitor.commands_refused == 200
    refused = [r for r in caplog.records if getattr(r, "event", None) == "alert_command_refused"]
    assert len(refused) == 200 and sum(r.levelno == logging.WARNING for r in refused) == 1
    assert len(lines(writer.extra(2.0))) == MAX_QUEUED
