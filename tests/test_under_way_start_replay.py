"""The start under way through the daemon's replay path: ``gyroservice replay CAPTURE
--aiding AIDLOG`` of a KVH 1750 capture that begins on a ship already at 5 m/s (PyPI
``python-ins``, tests/helpers/voyage.py; a 90 deg turn 20 s in), with 1 Hz NMEA 2000 129026
SOG/COG and 129025 fixes written by the daemon's own aiding-log writer. The JSON names the
start and the method, the first heading comes within a minute, and every 127250 the replay
sends after it (decoded by canboat's ``nmea2000``) is within 3 sigma of the truth."""

from __future__ import annotations

import contextlib
import io
import json
import math

import numpy as np
import pytest

nmea2000_decoder = pytest.importorskip("nmea2000.decoder")

from gyroservice.aiding.inputs import AidingFeed, n2k_source
from gyroservice.cli import main
from gyroservice.config.profiles import save_sensor_profile
from gyroservice.drivers import make_driver
from gyroservice.earth import radii_m
from gyroservice.output.candump import CandumpReader
from gyroservice.samples import ImuBlock
from gyroservice.wire.candump import format_line
from tests.helpers.aiding import FakePipe
from tests.helpers.harness import write_config
from tests.helpers.voyage import draw_errors, fog_class_profile, noisy_blocks, ship_truth
from tests.test_e2e_nav_pty import cog_sog_frame
from tests.test_replay_aiding_nav import position_frame

RATE_HZ = 200.0
START_S = 80.0  # the capture begins here: at 5 m/s since 60 s
DATA_S = 120.0
TURN = ((90.0, START_S + 20.0),)


def write_aiding_log(path, tr, t_sample_s: np.ndarray, k0: int) -> int:
    """Once a second: the truth's SOG/COG (noise 0.05 m/s, 0.3 deg) and a 2 m fix, stamped
    with the data time of the sample they arrive after. Returns the records written."""
    lines: list[str] = []
    pipe = FakePipe(None)
    feed = AidingFeed(lambda: pipe, log_line=lines.append, wall_clock=lambda: 1.7e9)
    src = n2k_source()
    rng = np.random.default_rng(23)
    n_rec = 0
    for sec in range(1, int(DATA_S) - 1):
        n = int(round(sec * RATE_HZ))  # samples of the capture fed
        pipe.last_t_s = float(t_sample_s[n - 1])
        v = tr.v_ned_mps[k0 + n]
        sog = math.hypot(v[0], v[1]) + rng.normal(0.0, 0.05)
        cog = math.atan2(v[1], v[0]) + rng.normal(0.0, math.radians(0.3))
        feed.frame(src, cog_sog_frame(cog, sog, sec), "can0")
        lat, lon, h = tr.lla[k0 + n]
        rm, rn = radii_m(lat)
        dn, de = rng.normal(0.0, 2.0, 2)
        feed.frame(src, position_frame(lat + dn / (rm + h), lon + de / ((rn + h) * math.cos(lat))), "can0")
        n_rec += 2
    path.write_text("\n".join(lines) + "\n")
    assert len(pipe.records) == n_rec
    return n_rec


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay-under-way")
    tr = ship_truth(RATE_HZ, START_S + DATA_S, start_s=0.0, speed_up_s=60.0, turns=TURN, turn_rate_dps=3.0)
    prof = fog_class_profile(RATE_HZ)
    save_sensor_profile(prof, d / "fogclass.toml")
    k0 = int(round(START_S * RATE_HZ))
    errors = draw_errors(prof, np.random.default_rng(8))
    b = ImuBlock.concat(list(noisy_blocks(tr, errors, 8, block_s=5.0, start=k0)))
    data = make_driver("kvh1750", RATE_HZ, {}).encode(b)
    (d / "cap.bin").write_bytes(data)
    t_sample_s = make_driver("kvh1750", RATE_HZ, {}).feed(data).t_s  # the data clock replay sees
    assert len(t_sample_s) == len(b)
    n_rec = write_aiding_log(d / "aiding.log", tr, t_sample_s, k0)
    cfg_path = write_config(
        d,
        driver="kvh1750",
        url=str(d / "cap.bin"),
        transport="file",
        rate_hz=RATE_HZ,
        channel="can0",
        duration_s=60.0,
        sensor="fogclass.toml",
        level="WARNING",
        extra="[aiding]\nlost_after_s = 5.0\n[aiding.nmea2000]\nenabled = true\n"
        "[navigation.filter]\nsog_sigma_mps = 0.05\ncog_sigma_deg = 0.3\n",
    )
    cfg_path.write_text(
        cfg_path.read_text()
        .replace("longitude_deg = 7.0", "longitude_deg = 10.0")
        .replace("height_m = 100.0", "height_m = 0.0")
    )
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(
            [
                "replay",
                str(d / "cap.bin"),
                "--config",
                str(cfg_path),
                "--out",
                str(d / "n2k.log"),
                "--aiding",
                str(d / "aiding.log"),
            ]
        )
    return tr, k0, t_sample_s, code, json.loads(out.getvalue()), d, n_rec


def test_the_replay_says_it_started_under_way(run):
    _tr, _k0, _t, code, result, _d, n_rec = run
    assert code == 0
    assert result["start"] == "under way"
    assert result["solution"]["method"] == "in-motion"
    uw = result["navigation"]["under_way"]
    assert uw["handover"] is not None and uw["handover"]["aligning_s"] <= 60.0
    assert result["first_heading_t_s"] is not None
    assert sum(result["aiding"]["pipeline_received"].values()) == n_rec
    assert result["navigation"]["measurements"]["speed_course"]["used"] > 0


def test_every_heading_sent_is_within_three_sigma(run):
    tr, k0, t_sample_s, _code, result, d, _ = run
    dec = nmea2000_decoder.NMEA2000Decoder()
    rows = []
    for msg in CandumpReader(d / "n2k.log"):
        if (msg.arbitration_id >> 8) & 0x3FFFF == 127250:
            f = {x.id: x.value for x in dec.decode(format_line(msg, "can0")).fields}
            rows.append((msg.timestamp, f["heading"]))
    first = next(i for i, (_, h) in enumerate(rows) if h is not None)
    assert rows[first][0] - float(t_sample_s[0]) <= 61.0  # the first heading within a minute of data
    assert all(h is not None for _, h in rows[first:]), "127250 not available after the first heading"
    t = np.array([r[0] for r in rows[first:]])
    hdg = np.array([r[1] for r in rows[first:]])
    k = np.searchsorted(t_sample_s, t - 1.0 / RATE_HZ + 1e-9, side="right")
    err = (hdg - tr.rph_rad[k0 + k, 2] + math.pi) % (2 * math.pi) - math.pi
    sigma = math.radians(result["navigation"]["under_way"]["handover"]["heading_sigma_deg"]) * 1.5
    assert len(t) > 100
    assert np.all(np.abs(err) <= 3 * sigma + 1e-4), np.degrees(np.abs(err)).max()
