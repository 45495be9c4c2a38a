"""Aiding at daemon level (R-NAV): ``gyroservice replay CAPTURE --aiding AIDLOG`` on a
moving KVH 1750 capture (a ship's run made by PyPI ``python-ins``, tests/helpers/voyage.py:
still at the quay for the alignment, then 5 m/s with turns of +90 and -60 deg) with an
aiding log written by the daemon's own writer (:class:`~gyroservice.aiding.inputs.AidingFeed`,
the recorder's path) holding 1 Hz NMEA 2000 129026 SOG/COG and 129025 positions from
the truth, plus one fix 50 m off and one SOG of 40 kn. The replay's JSON counts
received / used / rejected per kind with exactly the two bad aids rejected, and every
127250 the replay sends (decoded by canboat's ``nmea2000``) is within 3 sigma of the
truth through the turns."""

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

RATE_HZ = 200.0
T_END_S = 150.0
ALIGN_S = 30.0
TURNS = ((90.0, 60.0), (-60.0, 100.0))  # (deg, start s) at 6 deg/s peak
KN_MPS = 1852.0 / 3600.0
JUMP_AT_S, FAST_AT_S = 75, 110  # the bad aids: a fix 50 m off, a SOG of 40 kn
SHIFT_FROM_S = 90  # the other log: every fix from here on 78 m off (re-acquired)
FIX_NOISE_M = 2.0  # 1-sigma of the good fixes (129025 carries none: the filter assumes 5 m)
LSB_RAD = 1e-4  # 127250's resolution


def position_frame(lat_rad: float, lon_rad: float):
    """129025 Position, rapid update, from source 0x23 (canboat: latitude, longitude int32 1e-7 deg)."""
    import can

    data = int(round(math.degrees(lat_rad) * 1e7)).to_bytes(4, "little", signed=True) + int(
        round(math.degrees(lon_rad) * 1e7)
    ).to_bytes(4, "little", signed=True)
    return can.Message(arbitration_id=(2 << 26) | (129025 << 8) | 0x23, data=data, is_extended_id=True)


def write_aiding_log(
    path, tr, t_sample_s: np.ndarray, bad: bool = True, shift_from_s: int | None = None
) -> None:
    """Once a second from the alignment on: the truth's SOG/COG and a noisy fix, stamped
    with the data time of the sample they arrive after, through the daemon's writer.
    ``bad``: with the two bad aids; ``shift_from_s``: from then on every fix 78 m off the
    same way (a datum or antenna change: real, and consistent)."""
    lines: list[str] = []
    pipe = FakePipe(None)
    feed = AidingFeed(lambda: pipe, log_line=lines.append, wall_clock=lambda: 1.7e9)
    src = n2k_source()
    rng = np.random.default_rng(17)
    for sec in range(int(ALIGN_S) + 1, int(T_END_S) - 1):
        n = int(round(sec * RATE_HZ))  # truth index at the end of sample n - 1
        pipe.last_t_s = float(t_sample_s[n - 1])
        v = tr.v_ned_mps[n]
        sog = 40.0 * KN_MPS if bad and sec == FAST_AT_S else math.hypot(v[0], v[1])
        feed.frame(src, cog_sog_frame(math.atan2(v[1], v[0]), sog, sec), "can0")
        lat, lon, h = tr.lla[n]
        rm, rn = radii_m(lat)
        dn, de = rng.normal(0.0, FIX_NOISE_M, 2) + (
            np.array([30.0, -40.0]) if bad and sec == JUMP_AT_S else 0.0
        )
        if shift_from_s is not None and sec >= shift_from_s:
            dn, de = dn + 60.0, de - 50.0
        feed.frame(src, position_frame(lat + dn / (rm + h), lon + de / ((rn + h) * math.cos(lat))), "can0")
    path.write_text("\n".join(lines) + "\n")
    assert len(pipe.records) == 2 * len(range(int(ALIGN_S) + 1, int(T_END_S) - 1))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay-aid")
    tr = ship_truth(
        RATE_HZ,
        T_END_S,
        start_s=40.0,
        speed_up_s=15.0,
        turns=TURNS,
        turn_rate_dps=6.0,
        roll_deg=0.0,
        pitch_deg=0.0,
    )
    prof = fog_class_profile(RATE_HZ)
    save_sensor_profile(prof, d / "fogclass.toml")
    b = ImuBlock.concat(list(noisy_blocks(tr, draw_errors(prof, np.random.default_rng(5)), 5, block_s=5.0)))
    drv = make_driver("kvh1750", RATE_HZ, {})
    data = drv.encode(b)
    (d / "cap.bin").write_bytes(data)
    t_sample_s = make_driver("kvh1750", RATE_HZ, {}).feed(data).t_s  # the data clock replay will see
    assert len(t_sample_s) == len(b)
    write_aiding_log(d / "aiding.log", tr, t_sample_s)
    write_aiding_log(d / "shifted.log", tr, t_sample_s, bad=False, shift_from_s=SHIFT_FROM_S)
    cfg_path = write_config(
        d,
        driver="kvh1750",
        url=str(d / "cap.bin"),
        transport="file",
        rate_hz=RATE_HZ,
        channel="can0",
        duration_s=ALIGN_S,
        sensor="fogclass.toml",
        level="WARNING",
        extra="[aiding]\nlost_after_s = 5.0\n[aiding.nmea2000]\nenabled = true\n",
    )
    cfg_path.write_text(
        cfg_path.read_text()
        .replace("longitude_deg = 7.0", "longitude_deg = 10.0")
        .replace("height_m = 100.0", "height_m = 0.0")
    )
    code, result = _replay(d, cfg_path, "aiding.log", "n2k.log")
    return tr, t_sample_s, code, result, d, cfg_path


def _replay(d, cfg_path, aiding_log: str, out_log: str):
    """``gyroservice replay cap.bin --aiding LOG --out OUT``: (exit code, its JSON)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(
            [
                "replay",
                str(d / "cap.bin"),
                "--config",
                str(cfg_path),
                "--out",
                str(d / out_log),
                "--aiding",
                str(d / aiding_log),
            ]
        )
    return code, json.loads(out.getvalue())


def test_the_replays_json_counts_every_aid_and_rejects_the_two_bad_ones(run):
    _tr, _, code, result, *_ = run
    assert code == 0
    n_each = len(range(int(ALIGN_S) + 1, int(T_END_S) - 1))
    assert result["aiding"]["pipeline_received"] == {"n2k:129025": n_each, "n2k:129026": n_each}
    assert result["aiding"]["nmea2000"]["rejected"] == {}
    m = result["navigation"]["measurements"]
    pos, sc = m["position"], m["speed_course"]
    # aiding before the first heading is counted but not used (no navigator yet): the
    # navigator starts at the alignment's end, ALIGN_S + at most one window
    assert n_each - 2 <= pos["received"] <= n_each and sc["received"] == pos["received"]
    assert pos["rejected"] == 1 and pos["used"] == pos["received"] - 1
    assert sc["rejected"] == 1 and sc["used"] == sc["received"] - 1
    assert pos["reacquired"] == sc["reacquired"] == 0  # one bad aid never re-acquires
    assert result["navigation"]["speed_mps"] == pytest.approx(5.0, abs=0.1)
    assert result["navigation"]["position_sigma_m"] < 5.0


def test_the_heading_stays_within_its_sigma_through_the_turns(run):
    """Every 127250 after the first valid one: a heading, within 3 sigma of the truth at
    its data time (sigma: the largest the navigator reported, the alignment's), turns
    included."""
    tr, t_sample_s, _, result, d, _ = run
    check_headings(tr, t_sample_s, result, d / "n2k.log")


def test_a_lasting_shift_of_the_fixes_is_reacquired(run):
    """The other log: from SHIFT_FROM_S on every fix is 78 m off the same way. The first 9
    are rejected, the 10th re-acquires (the counters say so), all later ones are used,
    and the heading stays within its sigma as before."""
    tr, t_sample_s, _, _, d, cfg_path = run
    code, result = _replay(d, cfg_path, "shifted.log", "n2k-shifted.log")
    assert code == 0
    pos = result["navigation"]["measurements"]["position"]
    sc = result["navigation"]["measurements"]["speed_course"]
    assert pos["reacquired"] == 1 and pos["rejected"] == 9 and pos["used"] == pos["received"] - 9
    assert sc["rejected"] == 0 and sc["reacquired"] == 0
    check_headings(tr, t_sample_s, result, d / "n2k-shifted.log")


def check_headings(tr, t_sample_s, result, n2k_log) -> None:
    dec = nmea2000_decoder.NMEA2000Decoder()
    rows = []
    for msg in CandumpReader(n2k_log):
        if (msg.arbitration_id >> 8) & 0x3FFFF == 127250:
            f = {x.id: x.value for x in dec.decode(format_line(msg, "can0")).fields}
            rows.append((msg.timestamp, f["heading"]))
    first = next(i for i, (_, h) in enumerate(rows) if h is not None)
    assert all(h is not None for _, h in rows[first:]), "127250 not available after the first heading"
    t = np.array([r[0] for r in rows[first:]])
    hdg = np.array([r[1] for r in rows[first:]])
    # the publisher's clock is the data time covered: the last sample fed + one period
    k = np.searchsorted(t_sample_s, t - 1.0 / RATE_HZ + 1e-9, side="right")  # samples fed -> truth index
    assert t[0] <= ALIGN_S + 2.0 and t[-1] >= T_END_S - 1.0
    err = (hdg - tr.rph_rad[k, 2] + math.pi) % (2 * math.pi) - math.pi
    sigma = math.radians(result["solution"]["heading_sigma_deg"])
    in_turns = np.abs(tr.heading_rate_rad_s[k]) > math.radians(1.0)
    print(
        "replay aiding: max |err| deg",
        np.degrees(np.abs(err)).max(),
        "sigma deg",
        np.degrees(sigma),
        "turn headings",
        in_turns.sum(),
    )
    assert in_turns.sum() > 200  # 10 Hz through 50 s of turns
    assert np.all(np.abs(err) <= 3 * sigma + LSB_RAD), np.degrees(np.abs(err)).max()
    assert result["navigation"]["heading_sigma_deg"] <= result["solution"]["heading_sigma_deg"]
