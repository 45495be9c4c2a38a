"""Real recordings: the PSINS text IMU reader, and the issue's numbers on a real
ring-laser-gyro recording (PSINS toolbox ``lasergyro.imu``, BSD-2; docs/reports/realdata.md).

The reader's tests write their own small files (header + count rows) and need nothing
else. The recording is not in the repository: the tests that use it find it in
``$GYROSERVICE_REALDATA_DIR`` or ``<repo root>/../shared/realdata/`` and skip, saying so,
when it is absent. The independent reference is the recording's stated heading, 90.6 deg
true (PSINS yaw -90.6 deg, counter-clockwise), which PSINS's own inertial-frame, Kalman and
compass-loop alignments reproduce within 0.09 deg at 300 s.
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest

from gyroservice.cli import main
from gyroservice.constants import RAD_PER_ARCSEC
from gyroservice.io_psins import PsinsFormatError, read_psins_blocks, read_psins_counts, read_psins_header
from gyroservice.samples import ImuBlock
from tests.helpers.psins_files import G_HEADER, carried_counts, still_counts, write_psins

REPO = Path(__file__).resolve().parent.parent
RECORDING = "lasergyro.imu"
REFERENCE_HEADING_DEG = 90.6


def _all(path, **kw) -> ImuBlock:
    return ImuBlock.concat(list(read_psins_blocks(path, **kw)))


# ---------------------------------------------------------------- the reader, on its own files
def test_header_site_heading_and_scales(tmp_path):
    p = write_psins(
        tmp_path / "a.imu",
        np.zeros((3, 6)),
        yaw_ccw_deg=-90.6,
        lat=34.246048,
        lon=108.909664,
        h=380.0,
        interval_ms=10.0,
        att=(0.8, 0.3),
        vel=(1.0, 2.0, 3.0),
    )
    hdr = read_psins_header(p)
    assert hdr.heading_deg == pytest.approx(90.6)
    assert hdr.yaw_ccw_deg == pytest.approx(-90.6)
    assert (hdr.pitch_deg, hdr.roll_deg) == pytest.approx((0.8, 0.3))
    assert hdr.velocity_ned_mps == pytest.approx((2.0, 1.0, -3.0))  # (VN, VE, -VU)
    assert (hdr.latitude_deg, hdr.longitude_deg, hdr.height_m) == pytest.approx(
        (34.246048, 108.909664, 380.0)
    )
    assert hdr.interval_s == pytest.approx(0.01) and hdr.rate_hz == pytest.approx(100.0)
    assert hdr.gravity_mps2 == pytest.approx(G_HEADER)
    assert hdr.gyro_rad_per_count() == pytest.approx([0.1 * RAD_PER_ARCSEC] * 3)
    assert hdr.accel_mps_per_count() == pytest.approx([125e-6 * G_HEADER] * 3)
    assert not hdr.dithered
    # a counter-clockwise yaw of +30 deg is 330 deg true
    assert read_psins_header(
        write_psins(tmp_path / "b.imu", np.zeros((1, 6)), yaw_ccw_deg=30.0)
    ).heading_deg == pytest.approx(330.0)


def test_scale_factors_and_axis_mapping_rfu_to_frd(tmp_path):
    """One count on one PSINS axis at a time: x (right) -> FRD index 1, y (forward) -> 0,
    z (up) -> minus FRD index 2; gyro 0.1 arcsec and accelerometer 125 ug(header g)*s per
    count, over the 10 ms interval."""
    counts = np.zeros((6, 6))
    counts[0, 0] = counts[1, 1] = counts[2, 2] = 7  # gyro x, y, z
    counts[3, 3] = counts[4, 4] = counts[5, 5] = 80  # accel x, y, z
    b = _all(write_psins(tmp_path / "a.imu", counts))
    dt = 0.01
    w = 7 * 0.1 * RAD_PER_ARCSEC / dt
    f = 80 * 125e-6 * G_HEADER / dt
    np.testing.assert_allclose(b.gyro_rad_s[:3], [[0, w, 0], [w, 0, 0], [0, 0, -w]], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(b.accel_mps2[3:], [[0, f, 0], [f, 0, 0], [0, 0, -f]], rtol=1e-12, atol=1e-12)
    assert not b.gyro_rad_s[3:].any() and not b.accel_mps2[:3].any()
    # a level unit at rest: 80 counts up per 10 ms is g, and FRD's down axis reads -g
    assert f == pytest.approx(G_HEADER)
    np.testing.assert_allclose(b.t_s, 0.01 * np.arange(1, 7), rtol=0, atol=1e-12)
    assert b.valid.all()


def test_carried_remainder_counts_sum_to_the_true_increment(tmp_path):
    """A rate of 0.37 count per sample quantised with the remainder carried: each row is
    0 or 1 count, but the decoded increments over any stretch sum to the true angle within
    one count, and the mean rate is the true rate (the quantisation does not accumulate)."""
    n = 2000
    lsb_g, lsb_a = 0.1 * RAD_PER_ARCSEC, 125e-6 * G_HEADER
    rate_rfu = np.array([0.37, -1.61, 8.46]) * lsb_g / 0.01  # rad/s on x, y, z (RFU)
    force_rfu = np.array([0.013, -0.29, 80.004]) * lsb_a / 0.01  # m/s^2
    inc = np.hstack([np.tile(rate_rfu * 0.01, (n, 1)), np.tile(force_rfu * 0.01, (n, 1))])
    counts = carried_counts(inc, np.array([lsb_g] * 3 + [lsb_a] * 3))
    assert set(np.unique(counts[:, 0])) <= {0.0, 1.0}  # really quantised
    b = _all(write_psins(tmp_path / "q.imu", counts))
    ang = np.cumsum(b.gyro_rad_s * 0.01, axis=0)
    vel = np.cumsum(b.accel_mps2 * 0.01, axis=0)
    k = np.arange(1, n + 1)[:, None]
    true_ang = k * np.array([rate_rfu[1], rate_rfu[0], -rate_rfu[2]]) * 0.01  # in FRD
    true_vel = k * np.array([force_rfu[1], force_rfu[0], -force_rfu[2]]) * 0.01
    assert np.abs(ang - true_ang).max() <= lsb_g * (1 + 1e-9)
    assert np.abs(vel - true_vel).max() <= lsb_a * (1 + 1e-9)
    np.testing.assert_allclose(
        b.gyro_rad_s.mean(axis=0), true_ang[-1] / (n * 0.01), rtol=0, atol=1.001 * lsb_g / (n * 0.01)
    )  # one count over the run


def test_dither_column_sets_times_and_intervals(tmp_path):
    """A 7th column is the sample's time dither in us: t_k = t0 + k ts + cumsum(dither),
    and each increment is divided by its own interval."""
    counts = np.zeros((4, 7))
    counts[:, 2] = 10  # gyro z
    counts[:, 6] = [0, 500, -500, 250]  # us
    p = write_psins(tmp_path / "d.imu", counts, t0=5.0)
    assert read_psins_header(p).dithered
    b = _all(p)
    np.testing.assert_allclose(
        b.t_s, 5.0 + 0.01 * np.arange(1, 5) + np.cumsum([0, 500, -500, 250]) * 1e-6, atol=1e-12
    )
    dt = np.array([0.01, 0.0105, 0.0095, 0.01025])
    np.testing.assert_allclose(b.gyro_rad_s[:, 2], -10 * 0.1 * RAD_PER_ARCSEC / dt, rtol=1e-9)


def test_chunks_give_the_same_blocks(tmp_path):
    rng = np.random.default_rng(3)
    counts = rng.integers(-20, 20, size=(1001, 7))
    counts[:, 6] = rng.integers(-100, 100, size=1001)
    p = write_psins(tmp_path / "c.imu", counts)
    one, many = _all(p, chunk_rows=100_000), _all(p, chunk_rows=37)
    for a, b in ((one.t_s, many.t_s), (one.gyro_rad_s, many.gyro_rad_s), (one.accel_mps2, many.accel_mps2)):
        np.testing.assert_array_equal(a, b)
    assert sum(c.shape[0] for _, c in read_psins_counts(p, chunk_rows=37)) == 1001


@pytest.mark.parametrize(
    "mangle, message",
    [
        (lambda s: s.replace("PSINS-format SIMU", "some other"), "line 1: not a PSINS-format SIMU file"),
        (
            lambda s: s.replace("0 0 80\n1 2 3", "0 0 80\n1 2 x"),
            "line 15: not a row of 6 or 7 numbers: '1 2 x 4 5 6'",
        ),
        (
            lambda s: s.replace("0 0 80\n1 2 3 4 5 6", "0 0 80\n1 2 3 4 5"),
            "line 15: not a row of 6 or 7 numbers",
        ),
        (lambda s: s.replace("108.90000000", "nan"), "NaN or infinite"),
        (lambda s: s.replace("10.00000000", "0.0"), "sampling interval 0.0 ms must be > 0"),
        (lambda s: s.replace("0.100000 0.100000 0.100000", "0.100000 -0.1 0.100000"), "scale factors"),
        (lambda s: s.split("0.000000 0.000000 -90.6")[0], "ends before header row 1"),
    ],
)
def test_malformed_files_are_clear_errors(tmp_path, mangle, message):
    good = write_psins(tmp_path / "g.imu", np.array([[0, 0, 2, 0, 0, 80], [1, 2, 3, 4, 5, 6]]))
    bad = tmp_path / "b.imu"
    bad.write_text(mangle(good.read_text()))
    with pytest.raises(PsinsFormatError, match=re.escape(message)):
        list(read_psins_blocks(bad))


def test_align_cli_reads_psins_and_takes_the_site_from_the_header(tmp_path, capsys):
    """End to end on independent truth: pyins increments of a unit at rest (heading 123.4
    deg, roll 0.5, pitch -0.7 deg, 34.25 N), to RFU, quantised to 0.1 arcsec / 125 ug*s
    counts with the remainder carried, written as a .imu with that site in its header;
    ``align --format psins`` without --lat finds the heading. The motion gate is opened:
    the 12.5 mg accelerometer quantum per sample is the stationarity gate's business (a
    separate change), the reader's is to deliver what the counts say."""
    rate, dur, lat = 100.0, 60.0, 34.25
    n = int(rate * dur)
    counts = still_counts(lat, (0.5, -0.7, 123.4), rate, dur)
    p = write_psins(tmp_path / "still.imu", counts, yaw_ccw_deg=0.0, lat=lat, lon=108.9, h=380.0)
    code = main(
        [
            "align",
            str(p),
            "--format",
            "psins",
            "--method",
            "differential",
            "--json",
            "--max-vibration-mg",
            "1000",
            "--max-rate-dps",
            "10",
        ]
    )
    out = capsys.readouterr()
    assert code == 0, out.err
    sol = json.loads(out.out)
    assert sol["latitude_deg"] == pytest.approx(lat)
    err = (sol["heading_deg"] - 123.4 + 180) % 360 - 180
    assert abs(err) < 0.05, sol["heading_deg"]
    assert sol["roll_deg"] == pytest.approx(0.5, abs=0.01) and sol["pitch_deg"] == pytest.approx(
        -0.7, abs=0.01
    )
    assert sol["samples"] == n


def test_align_cli_format_errors(tmp_path, capsys):
    csv = tmp_path / "x.csv"
    csv.write_text("t,gx,gy,gz,ax,ay,az\n0.01,0,0,0,0,0,-9.8\n")
    assert main(["align", str(csv), "--format", "psins"]) == 2
    assert "not a PSINS-format SIMU file" in capsys.readouterr().err
    assert main(["align", str(csv)]) == 2
    assert "--lat is required" in capsys.readouterr().err
    assert main(["align", str(csv), "--format", "kvh1750", "--lat", "45"]) == 2
    assert "offline formats are csv, psins" in capsys.readouterr().err


# ---------------------------------------------------------------- the real recording
def realdata_dir() -> Path | None:
    for cand in (os.environ.get("GYROSERVICE_REALDATA_DIR"), str(REPO.parent / "shared" / "realdata")):
        if cand and (Path(cand) / RECORDING).is_file():
            return Path(cand)
    return None


@pytest.fixture(scope="module")
def recording() -> Path:
    d = realdata_dir()
    if d is None:
        pytest.skip(
            f"real recording {RECORDING} (PSINS toolbox, BSD-2) not found: set GYROSERVICE_REALDATA_DIR "
            f"or put it in {REPO.parent / 'shared' / 'realdata'} (it may not be committed)"
        )
    return d / RECORDING


def err_deg(h: float) -> float:
    return (h - REFERENCE_HEADING_DEG + 180.0) % 360.0 - 180.0


def test_recording_header_and_size(recording):
    hdr = read_psins_header(recording)
    assert hdr.heading_deg == pytest.approx(REFERENCE_HEADING_DEG)
    assert (hdr.latitude_deg, hdr.longitude_deg, hdr.height_m) == pytest.approx(
        (34.246048, 108.909664, 380.0)
    )
    assert hdr.rate_hz == pytest.approx(100.0)
    n, f_sum = 0, np.zeros(3)
    for b in read_psins_blocks(recording):
        n += len(b)
        f_sum += b.accel_mps2.sum(axis=0)
    assert n == 184_718
    f_mean = f_sum / n
    assert np.linalg.norm(f_mean) == pytest.approx(9.7966, abs=0.01)  # gravity at 34.25 N, 380 m
    assert f_mean[2] < -9.7  # Z up in the file: FRD down reads -g on a near-level unit


ALIGN_CASES = [(m, w) for w in (60.0, 120.0, 300.0) for m in ("auto", "sway")]
#: the still methods on the disturbed base: their window means carry its net attitude change
#: (degrees of heading), so they refuse and name the methods that fit
#: (docs/design/alignment.md, "Base motion")
STILL_CASES = [
    (m, w) for w in (60.0, 120.0, 300.0) for m in ("coarse", "coarse-direct", "differential", "fine")
]
#: the issue's bounds: within 0.5 / 0.3 deg of the reference, sigma <= 1.0 / 0.5 deg (60 s: no
#: bound is set there; the 120 s one is held as a floor of sanity)
BOUNDS = {60.0: (0.5, 1.0), 120.0: (0.5, 1.0), 300.0: (0.3, 0.5)}


def _align(path: Path, method: str, window_s: float, capsys) -> tuple[int, dict | None, str]:
    code = main(
        ["align", str(path), "--format", "psins", "--method", method, "--duration", f"{window_s:g}", "--json"]
    )
    out = capsys.readouterr()
    return code, (json.loads(out.out) if code == 0 else None), out.err


@pytest.mark.parametrize("method, window_s", [pytest.param(m, w, id=f"{m}-{w:g}s") for m, w in ALIGN_CASES])
def test_align_on_the_recording_within_the_issue_bounds(recording, capsys, method, window_s):
    code, sol, err = _align(recording, method, window_s, capsys)
    assert code == 0, f"{method} at {window_s:g} s refused: {err.strip()}"
    h, s = sol["heading_deg"], sol["heading_sigma_deg"]
    assert math.isfinite(h) and math.isfinite(s)
    e = err_deg(h)
    max_err, max_sigma = BOUNDS[window_s]
    assert abs(e) <= max_err, f"{method} at {window_s:g} s: {h:.3f} deg, {e:+.3f} off (bound {max_err})"
    assert s <= max_sigma, f"{method} at {window_s:g} s: sigma {s:.3f} deg > {max_sigma}"
    assert abs(e) <= 3.0 * s, (
        f"{method} at {window_s:g} s: error {e:+.3f} deg not covered by 3 sigma ({s:.3f})"
    )
    if method == "auto":  # all the data since the last real motion: this base never turns or travels
        assert sol["duration_s"] >= 0.95 * window_s, f"auto used {sol['duration_s']:.0f} s of {window_s:g} s"


@pytest.mark.parametrize("method, window_s", [pytest.param(m, w, id=f"{m}-{w:g}s") for m, w in STILL_CASES])
def test_still_methods_refuse_the_disturbed_base_and_name_the_ones_that_fit(
    recording, capsys, method, window_s
):
    """No silent wrong answer: with the gate opened by hand these methods are 3-25 deg off here
    (docs/reports/realdata.md); with the shipped gate they refuse and say what to use instead."""
    code, sol, err = _align(recording, method, window_s, capsys)
    assert code != 0 and sol is None
    assert "sway" in err and "auto" in err, err
    assert "nan" not in err.lower()


@pytest.mark.parametrize("window_s", [120.0, 300.0])
def test_sway_with_the_gate_opened_finds_the_reference(recording, capsys, window_s):
    """The reader on real data, through the attitude-integrating method with the motion gate
    opened by hand (limits no base reaches): within the issue's 0.5 / 0.3 deg of the
    reference and covered at 3 sigma. An axis, sign or scale slip in the reader would put
    the heading degrees off (or tens of degrees: a swapped forward/right axis is 90)."""
    code = main(
        [
            "align",
            str(recording),
            "--format",
            "psins",
            "--method",
            "sway",
            "--duration",
            f"{window_s:g}",
            "--json",
            "--max-vibration-mg",
            "1000",
            "--max-rate-dps",
            "10",
        ]
    )
    out = capsys.readouterr()
    assert code == 0, out.err
    sol = json.loads(out.out)
    e = err_deg(sol["heading_deg"])
    assert abs(e) <= BOUNDS[window_s][0], f"sway at {window_s:g} s: {e:+.3f} deg off"
    assert abs(e) <= 3.0 * sol["heading_sigma_deg"]
    assert sol["roll_deg"] == pytest.approx(0.3, abs=0.2) and sol["pitch_deg"] == pytest.approx(0.9, abs=0.2)


@pytest.mark.parametrize("window_s", [120.0, 300.0])
def test_two_position_refuses_a_recording_without_a_turn(recording, capsys, window_s):
    """The recording has no turn: two-position cannot answer, and says what is missing."""
    code, sol, err = _align(recording, "two-position", window_s, capsys)
    assert code == 2 and sol is None
    assert "turn" in err and "nan" not in err.lower()


# ---------------------------------------------------------------- the daemon on the recording
def daemon_config(work: Path, imu_path: Path, hdr) -> Path:
    """The shipped config with [site] the header's and [input] the psins driver over the
    file (100 Hz, the navigation-grade built-in profile fog100); the rest as shipped."""
    text = (REPO / "config" / "gyroservice.toml").read_text()
    for key, value in (
        ("latitude_deg", hdr.latitude_deg),
        ("longitude_deg", hdr.longitude_deg),
        ("height_m", hdr.height_m),
    ):
        text = re.sub(rf"(?m)^{key} = [-+0-9.eE]+", f"{key} = {value!r}", text, count=1)
    i, j = text.index("[input]"), text.index("[alignment]")
    text = (
        text[:i] + f'[input]\ndriver = "psins"\ntransport = "file"\nurl = "{imu_path}"\nrate_hz = 100.0\n'
        f'sensor = "fog100"\n\n' + text[j:]
    )
    text = re.sub(r'(?m)^socket = "[^"]*"', f'socket = "{work / "status.sock"}"', text, count=1)
    p = work / "gyroservice.toml"
    p.write_text(text)
    return p


@pytest.fixture(scope="module")
def daemon_replay(recording, tmp_path_factory):
    """``replay`` of the recording (the psins driver) with the shipped config: (duration_s, [(data time s,
    heading deg)] of every 127250 published, decoded by the independent nmea2000 package,
    the pipeline)."""
    decoder = pytest.importorskip("nmea2000.decoder")
    from gyroservice.config import load_config
    from gyroservice.daemon.commands import replay
    from gyroservice.output.candump import CandumpReader
    from gyroservice.wire.candump import format_line

    work = tmp_path_factory.mktemp("realdata")
    cfg = load_config(daemon_config(work, recording, read_psins_header(recording)))
    pipe, _ = replay(cfg, str(recording), out=str(work / "n2k.log"))
    dec = decoder.NMEA2000Decoder()
    pub = []
    for msg in CandumpReader(work / "n2k.log"):
        if (msg.arbitration_id >> 8) & 0x3FFFF != 127250:
            continue
        fields = {x.id: x.value for x in dec.decode(format_line(msg, "can0")).fields}
        if fields.get("heading") is not None:
            pub.append((float(msg.timestamp), math.degrees(float(fields["heading"])) % 360.0))
    return float(cfg.alignment.duration_s), pub, pipe


def test_daemon_replay_ends_with_a_finite_answer(daemon_replay):
    _, pub, pipe = daemon_replay
    assert pipe.samples_in == 184_718
    assert pub, "no heading published in 1847 s"
    assert all(math.isfinite(h) for _, h in pub)
    assert pipe.solution is not None and math.isfinite(pipe.solution.heading_deg)


def test_daemon_first_heading_by_duration_plus_5_s(daemon_replay):
    duration_s, pub, _ = daemon_replay
    assert pub and pub[0][0] <= duration_s + 5.0, f"first heading at {pub[0][0] if pub else None} s"


def test_daemon_every_published_heading_within_1_deg(daemon_replay):
    _, pub, _ = daemon_replay
    assert pub
    worst = max(pub, key=lambda p: abs(err_deg(p[1])))
    assert abs(err_deg(worst[1])) <= 1.0, f"{err_deg(worst[1]):+.3f} deg at {worst[0]:.1f} s"


def test_daemon_published_headings_within_half_a_degree_after_300_s(daemon_replay):
    _, pub, _ = daemon_replay
    late = [(t, h) for t, h in pub if t >= 300.0]
    assert late, "no heading published after 300 s"
    worst = max(late, key=lambda p: abs(err_deg(p[1])))
    assert abs(err_deg(worst[1])) <= 0.5, f"{err_deg(worst[1]):+.3f} deg at {worst[0]:.1f} s"
