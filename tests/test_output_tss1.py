"""TSS1 (gyroservice.wire.tss1, [output.tss1]) read back by a parser written here from the
public format description (NovAtel OEM7 "TSS1" log; Norwegian Subsea "TSS1"; Kongsberg
"Teledyne TSS1 datagram format"), not from the encoder:

    :XXAAAASMHHHHQMRRRRSMPPPP<CR><LF>

XX horizontal acceleration, unsigned hex, 3.83 cm/s^2 a bit; AAAA vertical acceleration,
two's complement hex, 0.0625 cm/s^2 a bit, up positive; a space; heave sign and 4 digits
of cm, up positive; status U/u (settled / settling); roll sign and 4 digits of 0.01 deg,
port up positive (TSS roll: sin = sin(roll) cos(pitch)); a space; pitch, bow up positive.
"""

from __future__ import annotations

import math
import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

from gyroservice.config import ConfigError, load_config
from gyroservice.daemon.commands import replay
from gyroservice.integrity import Integrity, Verdict
from gyroservice.output.registry import build_outputs
from gyroservice.output.tss1 import Tss1Writer
from gyroservice.snapshot import Motion, Snapshot
from gyroservice.state import DaemonState
from gyroservice.wire import tss1 as wire_tss1
from gyroservice.wire.tss1 import tss1
from tests.helpers.harness import capture_config

RECORD = re.compile(
    r"^:(?P<xx>[0-9A-F]{2})(?P<aaaa>[0-9A-F]{4}) (?P<hs>[ -])(?P<h>\d{4})(?P<q>[UuGgHhFf])"
    r"(?P<rs>[ -])(?P<r>\d{4}) (?P<ps>[ -])(?P<p>\d{4})\r\n$"
)


def parse(record: str) -> dict:
    """The fields of one record, in SI units (m, m/s^2, deg), from the public description."""
    m = RECORD.match(record)
    assert m is not None, repr(record)
    aaaa = int(m["aaaa"], 16)
    if aaaa >= 0x8000:
        aaaa -= 0x10000

    def signed(sign: str, digits: str) -> int:
        return -int(digits) if sign == "-" else int(digits)

    return {
        "accel_horizontal_mps2": int(m["xx"], 16) * 0.0383,
        "accel_up_mps2": aaaa * 0.0625e-2,
        "heave_m": signed(m["hs"], m["h"]) * 0.01,
        "status": m["q"],
        "roll_deg": signed(m["rs"], m["r"]) * 0.01,
        "pitch_deg": signed(m["ps"], m["p"]) * 0.01,
    }


def test_a_known_record():
    rec = tss1(
        -1.234,
        math.radians(-3.25),
        math.radians(3.19),
        accel_up_mps2=-0.0337,
        accel_horizontal_mps2=0.0,
        settled=True,
    )
    assert len(rec) == 27
    f = parse(rec)
    assert f["heave_m"] == pytest.approx(-1.23) and f["status"] == "U"
    assert f["pitch_deg"] == pytest.approx(3.19)
    # TSS roll: asin(sin(roll) cos(pitch)), not the Euler roll
    tss_roll = math.degrees(math.asin(math.sin(math.radians(-3.25)) * math.cos(math.radians(3.19))))
    assert f["roll_deg"] == pytest.approx(round(tss_roll, 2)) and f["roll_deg"] != -3.25
    assert f["accel_up_mps2"] == pytest.approx(-0.0337, abs=0.000625)
    assert rec[1:7] == "00FFCA"  # -54 bits of 0.0625 cm/s^2 in two's complement


@given(
    heave=st.floats(-99.0, 99.0),
    roll=st.floats(-60.0, 60.0),
    pitch=st.floats(-60.0, 60.0),
    up=st.floats(-20.0, 20.0),
    horiz=st.floats(0.0, 9.7),
    settled=st.booleans(),
)
def test_any_value_in_range_decodes_within_one_bit(heave, roll, pitch, up, horiz, settled):
    f = parse(
        tss1(
            heave,
            math.radians(roll),
            math.radians(pitch),
            accel_up_mps2=up,
            accel_horizontal_mps2=horiz,
            settled=settled,
        )
    )
    assert abs(f["heave_m"] - heave) <= 0.005 + 1e-9
    assert abs(f["pitch_deg"] - pitch) <= 0.005 + 1e-9
    tss_roll = math.degrees(math.asin(math.sin(math.radians(roll)) * math.cos(math.radians(pitch))))
    assert abs(f["roll_deg"] - tss_roll) <= 0.005 + 1e-9
    assert abs(f["accel_up_mps2"] - up) <= 0.000625 / 2 + 1e-9
    assert abs(f["accel_horizontal_mps2"] - horiz) <= 0.0383 / 2 + 1e-9
    assert f["status"] == ("U" if settled else "u")


def test_out_of_range_values_are_clamped_not_wrapped():
    f = parse(tss1(150.0, 0.0, math.radians(-95.0), accel_up_mps2=-50.0, accel_horizontal_mps2=30.0))
    assert f["heave_m"] == pytest.approx(99.99) and f["pitch_deg"] == pytest.approx(-95.0)
    assert f["accel_up_mps2"] == pytest.approx(-20.48) and f["accel_horizontal_mps2"] == pytest.approx(
        0xFF * 0.0383
    )


VALID = Integrity(Verdict.VALID)
MOTION = Motion(0.42, 0.1, 0.0, 0.0, -0.2, 0.3, settled=True)


def _snap(motion: Motion | None = MOTION, roll_deg: float | None = 2.0) -> Snapshot:
    return Snapshot(
        DaemonState.ALIGNED,
        heading_rad=1.0,
        roll_rad=None if roll_deg is None else math.radians(roll_deg),
        pitch_rad=math.radians(-1.0),
        sigma_rad=0.001,
        motion=motion,
    )


class _Port:
    def __init__(self) -> None:
        self.written: list[bytes] = []

    def write(self, data: bytes) -> int:
        self.written.append(data)
        return len(data)

    def close(self) -> None:
        pass


def _writer(rate_hz: float = 10.0) -> tuple[Tss1Writer, _Port]:
    port = _Port()
    return Tss1Writer("loop://", 9600, rate_hz=rate_hz, serial_factory=lambda *a, **k: port), port


@pytest.mark.parametrize(
    ("motion", "verdict", "status"),
    [
        (MOTION, Verdict.VALID, "U"),
        (Motion(0.42, 0.1, 0.0, 0.0, -0.2, 0.3, settled=False), Verdict.VALID, "u"),
        (MOTION, Verdict.ESTIMATED, "u"),
        (None, Verdict.VALID, "u"),
    ],
)
def test_the_status_flag_is_the_verdict_and_the_settling(motion, verdict, status):
    w, port = _writer()
    w.update(_snap(motion), Integrity(verdict))
    w.poll(0.0)
    f = parse(port.written[-1].decode())
    assert f["status"] == status
    assert f["heave_m"] == pytest.approx(0.42 if motion is not None else 0.0)
    assert f["pitch_deg"] == pytest.approx(-1.0)


def test_no_record_without_roll_and_pitch_or_when_stale():
    w, port = _writer()
    w.update(_snap(roll_deg=None), VALID)
    w.poll(0.0)
    assert b"".join(port.written) == b""
    w.update(_snap(), VALID)
    w.poll(0.1)
    assert b"".join(port.written) != b""
    n = len(b"".join(port.written))
    w.poll(5.0)  # no update for 4.9 s: stale
    assert len(b"".join(port.written)) == n


def test_100_hz_is_100_records_a_second():
    w, port = _writer(100.0)
    for k in range(201):
        t = k * 0.005
        w.update(_snap(), VALID)
        w.poll(t)
    assert b"".join(port.written).count(b"\r\n") == pytest.approx(100, abs=1)


def test_the_record_is_encoded_once_per_snapshot_and_a_new_snapshot_gives_new_bytes(monkeypatch):
    """At 100 Hz with a snapshot every 0.1 s (the daemon's reads), the polls between two
    snapshots send the bytes encoded at the first; a new snapshot, or a new verdict with
    it, gives the record of the new values."""
    encoded: list[str] = []
    encode = wire_tss1.tss1

    def counting(*args, **kwargs):
        encoded.append(encode(*args, **kwargs))
        return encoded[-1]

    monkeypatch.setattr("gyroservice.output.tss1.wire.tss1", counting)
    w, port = _writer(100.0)
    w.update(_snap(roll_deg=2.0), VALID)
    for k in range(10):
        w.poll(k * 0.01)
    assert len(port.written) == 10 and len(encoded) == 1
    assert all(b is port.written[0] for b in port.written)  # the same bytes, not a copy
    assert parse(port.written[0].decode())["roll_deg"] == pytest.approx(2.0, abs=0.01)

    w.update(_snap(roll_deg=-3.5), VALID)
    w.poll(0.1)
    assert len(encoded) == 2 and port.written[-1] != port.written[0]
    assert parse(port.written[-1].decode())["roll_deg"] == pytest.approx(-3.5, abs=0.01)

    w.update(_snap(roll_deg=-3.5), Integrity(Verdict.ESTIMATED))  # same values, new verdict
    w.poll(0.11)
    assert len(encoded) == 3 and parse(port.written[-1].decode())["status"] == "u"
    assert w.sentences(0.115) == port.written[-1].decode()


def _config(tmp_path, table: str, extra: str = ""):
    return capture_config(tmp_path, f"\n[output.tss1]\n{table}\n{extra}")


@pytest.mark.parametrize(
    ("table", "text"),
    [
        ("enabled = true", "url: required"),
        ('enabled = true\nurl = "/dev/ttyUSB0"\nrate_hz = 100\nbaudrate = 9600', "rate_hz"),
        ('enabled = true\nurl = "udp://127.0.0.1:5602"\nrate_hz = 200', "rate_hz"),
        ('enabled = true\nurl = "udp://:x"', "url"),
        ('enabled = true\nurl = "udp://127.0.0.1:5602"\nrat_hz = 10', "rat_hz"),
    ],
)
def test_bad_tables_are_refused_at_config_time(tmp_path, table, text):
    with pytest.raises(ConfigError) as e:
        load_config(_config(tmp_path, table))
    assert "tss1" in str(e.value) and text in str(e.value)


def test_the_table_builds_a_writer_and_turns_the_heave_filter_on(tmp_path):
    from gyroservice.engine.options import EngineOptions

    cfg = load_config(_config(tmp_path, 'enabled = true\nurl = "udp://127.0.0.1:5602"\nrate_hz = 50'))
    outputs = build_outputs(cfg)
    assert isinstance(outputs["tss1"], Tss1Writer)
    for o in outputs.values():
        o.close()
    assert EngineOptions.from_config(cfg).heave is not None
    off = load_config(_config(tmp_path / "off", 'enabled = false\nurl = "udp://127.0.0.1:5602"'))
    assert EngineOptions.from_config(off).heave is None


def test_replay_writes_tss1_to_a_file_data_clocked(tmp_path):
    from gyroservice.drivers import make_driver
    from gyroservice.earth import Site
    from gyroservice.samples import ImuBlock
    from gyroservice.sim import ImuErrors, Pose, simulate_static

    out = tmp_path / "motion.tss1"
    cfg = load_config(_config(tmp_path, 'enabled = true\nurl = "file:motion.tss1"\nrate_hz = 20'))
    assert cfg.output.plugins["tss1"].url == f"file:{out}"  # relative to the config's folder
    duration_s = 20.0
    site = Site.from_deg(45.0, 7.0, 100.0)
    err = ImuErrors.from_profile(cfg.sensor_profile, None)
    roll, pitch = math.radians(1.5), math.radians(-0.7)
    b = ImuBlock.concat(
        list(simulate_static(Pose(site, roll, pitch, math.radians(30.0)), err, 200.0, duration_s, seed=3))
    )
    (tmp_path / "cap.bin").write_bytes(make_driver("kvh1750", 200.0, {}).encode(b))
    pipe, _ = replay(cfg, str(tmp_path / "cap.bin"))
    records = out.read_bytes().decode("ascii").splitlines(keepends=True)
    assert pipe.state == "ALIGNED" and records
    assert pipe.heave is not None and pipe.heave.samples > 0  # the heave filter ran
    fields = [parse(r) for r in records]
    # 20 Hz of data time from the first attitude on: at most the data's duration's worth
    assert len(records) <= duration_s * 20 + 1
    assert all(f["status"] == "u" for f in fields)  # the filter settles in minutes, not 20 s
    tss_roll = math.degrees(math.asin(math.sin(roll) * math.cos(pitch)))
    last = fields[-1]
    assert last["roll_deg"] == pytest.approx(tss_roll, abs=0.05)
    assert last["pitch_deg"] == pytest.approx(math.degrees(pitch), abs=0.05)
    assert abs(last["heave_m"]) < 0.05  # a still base
    replay(cfg, str(tmp_path / "cap.bin"))  # a second replay starts the file afresh
    assert out.read_bytes().count(b"\r\n") == len(records)


def test_replay_refuses_a_file_it_did_not_create(tmp_path):
    (tmp_path / "cap.bin").write_bytes(b"")
    cfg = load_config(_config(tmp_path, 'enabled = true\nurl = "file:motion.tss1"'))
    (tmp_path / "motion.tss1").write_text("someone else's\n")  # exists, not made by gyroservice
    with pytest.raises(OSError, match=r"output\.tss1\.url"):
        replay(cfg, str(tmp_path / "cap.bin"))
    assert (tmp_path / "motion.tss1").read_text() == "someone else's\n"


def test_no_datagram_at_all_without_roll_and_pitch_over_udp():
    """Without a record to send (no roll and pitch yet) nothing goes out: not an empty
    datagram at the record rate; the first record goes out once there is one."""
    import socket

    from gyroservice.output.tss1 import Tss1Options, tss1_writer

    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.2)
    w = tss1_writer(Tss1Options(enabled=True, url=f"udp://127.0.0.1:{rx.getsockname()[1]}", rate_hz=100))
    try:
        w.update(_snap(roll_deg=None), VALID)
        for k in range(5):
            w.poll(0.01 * k)
        w.update(_snap(), VALID)
        w.poll(0.05)
        first = rx.recv(4096)
    finally:
        w.close()
        rx.close()
    assert parse(first.decode())["pitch_deg"] == pytest.approx(-1.0)
