"""The motion outputs other than TSS1, decoded by independent readers: PGN 127252 Heave by
canboat's decoder (the PyPI ``nmea2000`` package) from the frames the publisher logs with
``[output.nmea2000] heave = true``, and the ``$PASHR`` attitude sentence of the NMEA 0183
output by pynmea2 (its ``ASHRATT``: the RT300 / POS MV form)."""

from __future__ import annotations

import math

import pynmea2
import pytest

from gyroservice.config import ConfigError, load_config
from gyroservice.engine.options import EngineOptions
from gyroservice.integrity import Integrity, Verdict
from gyroservice.output.publisher import Nmea0183Writer, Nmea2000Publisher, publisher_from_config
from gyroservice.snapshot import Motion, Snapshot
from gyroservice.state import DaemonState
from gyroservice.wire import candump
from gyroservice.wire import nmea2000 as n2k
from tests.helpers.harness import capture_config

nmea2000_decoder = pytest.importorskip("nmea2000.decoder")

VALID = Integrity(Verdict.VALID)
HEAVE_M = -0.427


def _snap(heave_m: float | None = HEAVE_M, state: DaemonState = DaemonState.ALIGNED) -> Snapshot:
    motion = None if heave_m is None else Motion(heave_m, 0.2, 0.1, -0.1, 0.3, 0.05, settled=True)
    return Snapshot(
        state,
        heading_rad=math.radians(123.45),
        rate_rad_s=0.0,
        roll_rad=math.radians(-2.5),
        pitch_rad=math.radians(1.25),
        yaw_rad=math.radians(123.45),
        progress_pct=100.0,
        sigma_rad=math.radians(0.057),
        motion=motion,
    )


def _decode_log(path) -> list[tuple[int, dict]]:
    out = []
    decoder = nmea2000_decoder.NMEA2000Decoder()
    for line in path.read_text().splitlines():
        msg = decoder.decode(line)
        if msg is not None:
            out.append((msg.PGN, {f.id: f.value for f in msg.fields}))
    return out


# ------------------------------------------------------------------ 127252
@pytest.mark.parametrize(
    ("heave_m", "decoded"), [(1.234, 1.23), (-0.006, -0.01), (-400.0, -327.68), (None, None)]
)
def test_the_heave_frame_decodes_independently(heave_m, decoded):
    f = n2k.encode_heave(17, heave_m, 40)
    assert n2k.parse_can_id(f.arbitration_id).pgn == 127252 and len(f.data) == 8
    line = candump.format_data_line(f.arbitration_id, bytes(f.data), "can0", 1700000000.0)
    msg = nmea2000_decoder.NMEA2000Decoder().decode(line)
    fields = {x.id: x.value for x in msg.fields}
    assert msg.PGN == 127252 and fields["sid"] == 17
    assert fields["heave"] == (None if decoded is None else pytest.approx(decoded))


def _publish(tmp_path, heave: bool, snaps) -> list[tuple[int, dict]]:
    log = tmp_path / f"bus-{heave}.log"
    pub = Nmea2000Publisher(
        interface=None, log=log, name=n2k.IsoName(unique_number=7), source_address=40, heave=heave
    )
    now = 100.0
    try:
        for snap in snaps:
            for _ in range(10):  # 1 s of 100 ms polls
                pub.update(snap, VALID)
                pub.poll(now)
                now += 0.1
    finally:
        pub.close()
    return _decode_log(log)


def test_the_publisher_sends_heave_with_every_heading_when_asked(tmp_path):
    frames = _publish(tmp_path, True, [_snap(), _snap(None)])
    headings = [f for pgn, f in frames if pgn == 127250]
    heaves = [f for pgn, f in frames if pgn == 127252]
    assert len(heaves) == len(headings) > 10
    # the same SID as the heading it goes with; the motion's heave, then not available
    assert [h["sid"] for h in heaves] == [h["sid"] for h in headings]
    values = [h["heave"] for h in heaves]
    assert pytest.approx(round(HEAVE_M, 2)) in values and values[-1] is None
    assert all(v is None or v == pytest.approx(round(HEAVE_M, 2)) for v in values)
    assert not [f for pgn, f in _publish(tmp_path, False, [_snap()]) if pgn == 127252]


def _config(tmp_path, extra: str):
    return capture_config(tmp_path, extra, n2k_enabled=True)


def test_the_heave_key_reaches_the_publisher_and_the_engine(tmp_path):
    path = _config(tmp_path, "")
    path.write_text(path.read_text().replace("[output.nmea2000]\n", "[output.nmea2000]\nheave = true\n", 1))
    on = load_config(path)
    assert on.output.nmea2000.heave is True
    pub = publisher_from_config(on, to_file=str(tmp_path / "x.log"))
    try:
        assert pub.heave
    finally:
        pub.close()
    assert EngineOptions.from_config(on).heave is not None
    off = load_config(_config(tmp_path / "off", ""))
    assert off.output.nmea2000.heave is False and EngineOptions.from_config(off).heave is None


# ------------------------------------------------------------------ PASHR
class _Port:
    def __init__(self) -> None:
        self.data = b""

    def write(self, data: bytes) -> int:
        self.data += data
        return len(data)

    def close(self) -> None:
        pass


def _writer(sentences) -> tuple[Nmea0183Writer, _Port]:
    port = _Port()
    w = Nmea0183Writer(
        "loop://",
        38400,
        rate_hz=10.0,
        serial_factory=lambda *a, **k: port,
        sentences=sentences,
        utc_clock=lambda: 1700000000.125,
    )
    return w, port


def test_pashr_decodes_with_pynmea2():
    w, port = _writer(("HDT", "PASHR"))
    w.update(_snap(), VALID)
    w.poll(0.0)
    lines = port.data.decode().split("\r\n")
    assert lines[0].startswith("$HEHDT") and lines[1].startswith("$PASHR") and lines[2] == ""
    m = pynmea2.parse(lines[1], check=True)
    assert type(m).__name__ == "ASHRATT"
    assert (m.timestamp.hour, m.timestamp.minute, m.timestamp.second) == (22, 13, 20)
    assert m.timestamp.microsecond == 125000
    assert m.true_heading == pytest.approx(123.45) and m.is_true_heading == "T"
    # roll positive starboard down (here port down: negative), pitch positive bow up
    assert m.roll == pytest.approx(-2.5) and m.pitch == pytest.approx(1.25)
    assert m.heave == pytest.approx(round(HEAVE_M, 2))
    assert m.heading_accuracy == pytest.approx(0.057) and m.roll_accuracy is None
    assert (int(m.aiding_status), int(m.imu_status)) == (0, 1)


def test_pashr_without_heading_or_motion_leaves_those_fields_empty():
    w, port = _writer(("PASHR",))
    w.update(_snap(None, DaemonState.ALIGNING).published(), Integrity(Verdict.INVALID))
    w.poll(0.0)
    m = pynmea2.parse(port.data.decode().strip(), check=True)
    assert m.true_heading is None and m.heave is None and m.heading_accuracy is None
    assert m.roll == pytest.approx(-2.5)  # roll and pitch go out before a heading
    w.poll(5.0)  # stale: no attitude, IMU flag 0
    m = pynmea2.parse(port.data.decode().split("\r\n")[-2], check=True)
    assert m.roll is None and int(m.imu_status) == 0


def test_the_default_sentences_are_unchanged_and_pashr_turns_the_filter_on(tmp_path):
    table = '\n[output.nmea0183]\nenabled = true\nurl = "udp://127.0.0.1:10110"\n'
    cfg = load_config(_config(tmp_path, table))
    assert cfg.output.nmea0183.sentences == ["THS", "HDT", "ROT"]
    assert EngineOptions.from_config(cfg).heave is None
    cfg = load_config(_config(tmp_path / "p", table + 'sentences = ["THS", "PASHR"]\n'))
    assert EngineOptions.from_config(cfg).heave is not None
    with pytest.raises(ConfigError, match=r"output\.nmea0183\.sentences"):
        load_config(_config(tmp_path / "bad", table + 'sentences = ["HDT", "XYZ"]\n'))


def test_the_line_check_counts_the_configured_sentences(tmp_path):
    serial = '\n[output.nmea0183]\nenabled = true\nurl = "/dev/ttyUSB0"\nbaudrate = 4800\nrate_hz = 5\n'
    assert load_config(_config(tmp_path, serial)).output.nmea0183.rate_hz == 5  # THS+HDT+ROT fit
    with pytest.raises(ConfigError, match=r"THS\+HDT\+ROT\+PASHR"):
        load_config(_config(tmp_path / "p", serial + 'sentences = ["THS", "HDT", "ROT", "PASHR"]\n'))
    assert load_config(_config(tmp_path / "h", serial + 'sentences = ["HDT", "PASHR"]\n'))
