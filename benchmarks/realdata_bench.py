"""Real recordings through the shipped command line: every alignment method at 60, 120,
300 s and the whole file, and the daemon's replay with the shipped config, against an
independent reference heading; writes docs/reports/realdata.md's tables and docs/reports/realdata-daemon.png.

The recording (PSINS toolbox, lasergyro.imu, BSD-2) is not in the repository: the bench
finds it in --data-dir, else $GYROSERVICE_REALDATA_DIR, else <repo root>/../shared/realdata/,
and says so and exits 1 when it is absent. Every run is a subprocess of the command a user
types (``gyroservice align FILE --format psins ...``, ``gyroservice replay``), so a
refusal, a crash, a NaN or a time-out is a row of the table, never the end of the bench.

Run:  .venv/bin/python -m benchmarks.realdata_bench               (about 1-2 min of CPU)
      .venv/bin/python -m benchmarks.realdata_bench --no-write    (print only)

The doc's text around the tables is kept: only the blocks between the
``<!-- realdata-bench:NAME -->`` and ``<!-- /realdata-bench:NAME -->`` markers are replaced.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
RECORDING = "lasergyro.imu"
#: the independent reference: the recording's stated heading (PSINS yaw -90.6 deg, counter-clockwise)
#: = 90.6 deg true; PSINS's i0, Kalman and compass-loop alignments agree within 0.09 deg at 300 s
REFERENCE_HEADING_DEG = 90.6
METHODS = ("auto", "coarse", "coarse-direct", "differential", "fine", "sway", "two-position")
WINDOWS_S: tuple[float | None, ...] = (60.0, 120.0, 300.0, None)  # None: the whole file
#: the motion gate opened by hand (the issue's second look): limits no real base reaches
OPEN_GATE = ("--max-vibration-mg", "1000", "--max-rate-dps", "10")
#: the daemon's built-in profile for a navigation-grade unit (no profile of this RLG ships)
DAEMON_SENSOR = "fog100"
TIMEOUT_S = 600.0


def find_realdata_dir(explicit: str | None = None) -> Path | None:
    """The directory holding the recordings: ``explicit``, $GYROSERVICE_REALDATA_DIR, or
    <repo root>/../shared/realdata/; None when none of them holds the recording."""
    for cand in (
        explicit,
        os.environ.get("GYROSERVICE_REALDATA_DIR"),
        str(REPO.parent / "shared" / "realdata"),
    ):
        if cand and (Path(cand) / RECORDING).is_file():
            return Path(cand)
    return None


def angle_err_deg(a_deg: float, ref_deg: float) -> float:
    """a - ref wrapped to (-180, 180] deg."""
    return (a_deg - ref_deg + 180.0) % 360.0 - 180.0


def gyroservice(*args: str, timeout: float = TIMEOUT_S) -> tuple[int, str, str, float]:
    """Run ``gyroservice ARGS`` (this interpreter's package); returns (exit code, stdout,
    stderr, CPU s of the child)."""
    t0 = os.times()
    try:
        p = subprocess.run(
            [sys.executable, "-m", "gyroservice", *args],
            capture_output=True,
            text=True,
            timeout=timeout,
            cwd=tempfile.gettempdir(),
            check=False,
        )
        code, out, err = p.returncode, p.stdout, p.stderr
    except subprocess.TimeoutExpired:
        code, out, err = -1, "", f"timed out after {timeout:.0f} s"
    t1 = os.times()
    return code, out, err, (t1.children_user - t0.children_user) + (t1.children_system - t0.children_system)


@dataclass
class Row:
    method: str
    window_s: float | None
    gate: str  # "defaults" | "open"
    heading_deg: float | None = None
    sigma_deg: float | None = None
    method_used: str | None = None
    used_s: float | None = None
    refusal: str | None = None
    cpu_s: float = 0.0
    extra: dict = field(default_factory=dict)

    @property
    def err_deg(self) -> float | None:
        return None if self.heading_deg is None else angle_err_deg(self.heading_deg, REFERENCE_HEADING_DEG)

    @property
    def covered(self) -> bool | None:
        e, s = self.err_deg, self.sigma_deg
        return None if e is None or s is None else abs(e) <= 3.0 * s

    def as_dict(self) -> dict:
        return {
            "method": self.method,
            "window_s": self.window_s,
            "gate": self.gate,
            "heading_deg": self.heading_deg,
            "err_deg": self.err_deg,
            "sigma_deg": self.sigma_deg,
            "covered_3sigma": self.covered,
            "method_used": self.method_used,
            "used_s": self.used_s,
            "refusal": self.refusal,
            "cpu_s": round(self.cpu_s, 2),
        }


def _one_line(text: str) -> str:
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    if not lines:
        return "(no message)"
    last = lines[-1]
    return re.sub(r"^gyroservice align: error: ", "", last)[:400]


def align_row(path: Path, method: str, window_s: float | None, gate: str) -> Row:
    args = ["align", str(path), "--format", "psins", "--method", method, "--json"]
    if window_s is not None:
        args += ["--duration", f"{window_s:g}"]
    if gate == "open":
        args += list(OPEN_GATE)
    code, out, err, cpu = gyroservice(*args)
    row = Row(method, window_s, gate, cpu_s=cpu)
    if code != 0:
        row.refusal = f"exit {code}: {_one_line(err)}"
        return row
    try:
        sol = json.loads(out)
        h, s = float(sol["heading_deg"]), float(sol["heading_sigma_deg"])
    except (ValueError, KeyError, TypeError) as exc:
        row.refusal = f"exit 0 but no readable heading ({type(exc).__name__}: {str(exc)[:120]})"
        return row
    if not (math.isfinite(h) and math.isfinite(s)):
        row.refusal = f"exit 0 with a non-finite answer: heading {h}, sigma {s}"
        return row
    row.heading_deg, row.sigma_deg = h, s
    row.method_used = sol.get("method_used") or sol.get("method")
    row.used_s = sol.get("duration_s")
    return row


# ---------------------------------------------------------------- the daemon
def daemon_config(work: Path, imu_path: Path, site: tuple[float, float, float], sensor: str) -> Path:
    """The shipped config/gyroservice.toml with only [site] (the recording's) and [input]
    (the psins driver over the file, 100 Hz, ``sensor``) replaced, and the status socket in
    ``work``. Everything else (alignment method auto, duration, stationarity, navigation)
    is as shipped."""
    text = (REPO / "config" / "gyroservice.toml").read_text()
    lat, lon, h = site
    for key, value in (("latitude_deg", lat), ("longitude_deg", lon), ("height_m", h)):
        text = re.sub(rf"(?m)^{key} = [-+0-9.eE]+", f"{key} = {value!r}", text, count=1)
    i, j = text.index("[input]"), text.index("[alignment]")
    text = (
        text[:i] + f'[input]\ndriver = "psins"\ntransport = "file"\nurl = "{imu_path}"\nrate_hz = 100.0\n'
        f'sensor = "{sensor}"\n\n' + text[j:]
    )
    text = re.sub(r'(?m)^socket = "[^"]*"', f'socket = "{work / "status.sock"}"', text, count=1)
    p = work / "gyroservice.toml"
    p.write_text(text)
    return p


def published_headings(n2k_log: Path) -> list[tuple[float, float]]:
    """(data time s, heading deg) of every 127250 with a heading in a candump -L file,
    decoded by the independent ``nmea2000`` package."""
    from nmea2000.decoder import NMEA2000Decoder

    from gyroservice.output.candump import CandumpReader
    from gyroservice.wire.candump import format_line

    dec = NMEA2000Decoder()
    out = []
    for msg in CandumpReader(n2k_log):
        if (msg.arbitration_id >> 8) & 0x3FFFF != 127250:
            continue
        fields = {x.id: x.value for x in dec.decode(format_line(msg, "can0")).fields}
        h = fields.get("heading")
        if h is not None:
            out.append((float(msg.timestamp), math.degrees(float(h)) % 360.0))
    return out


def daemon_run(imu_path: Path, work: Path, sensor: str) -> dict:
    from gyroservice.io_psins import read_psins_header

    hdr = read_psins_header(imu_path)
    cfg = daemon_config(work, imu_path, (hdr.latitude_deg, hdr.longitude_deg, hdr.height_m), sensor)
    import tomllib

    duration_s = float(tomllib.loads(cfg.read_text())["alignment"]["duration_s"])
    n2k = work / "n2k.log"
    code, out, err, cpu = gyroservice("replay", str(imu_path), "--config", str(cfg), "--out", str(n2k))
    res: dict = {"exit": code, "cpu_s": round(cpu, 2), "duration_s": duration_s, "sensor": sensor}
    try:
        j = json.loads(out)
    except ValueError:
        res["error"] = _one_line(err)
        j = {}
    res["state"], res["state_reason"] = j.get("state"), j.get("state_reason")
    res["motion_events"] = j.get("motion_events")
    sol = j.get("solution") or {}
    res["final"] = {k: sol.get(k) for k in ("method_used", "heading_deg", "heading_sigma_deg", "duration_s")}
    hs = published_headings(n2k) if n2k.exists() else []
    res["published"] = [(round(t, 3), round(angle_err_deg(h, REFERENCE_HEADING_DEG), 4)) for t, h in hs]
    return res


def daemon_summary(res: dict) -> dict:
    pub = res["published"]
    t0 = 0.0  # the recording's data clock starts at its header t0 (0 s); first sample at one interval
    s = {
        "first_s": None,
        "max_abs_err_deg": None,
        "max_abs_err_after_300_deg": None,
        "final_err_deg": None,
        "n": len(pub),
    }
    if pub:
        s["first_s"] = pub[0][0] - t0
        s["first_err_deg"] = pub[0][1]
        s["max_abs_err_deg"] = max(abs(e) for _, e in pub)
        late = [abs(e) for t, e in pub if t >= 300.0]
        s["max_abs_err_after_300_deg"] = max(late) if late else None
        s["final_err_deg"] = pub[-1][1]
    return s


def plot_daemon(res: dict, png: Path, commit: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pub = res["published"]
    fig, ax = plt.subplots(figsize=(8, 3.6), dpi=110)
    if pub:
        ax.plot(
            [t for t, _ in pub],
            [e for _, e in pub],
            ".",
            ms=1.5,
            label="published 127250 heading - reference",
        )
    else:
        ax.text(0.5, 0.5, "no heading published", transform=ax.transAxes, ha="center")
    for y in (-1.0, 1.0):
        ax.axhline(y, color="r", lw=0.6, ls="--")
    for y in (-0.5, 0.5):
        ax.axhline(y, color="orange", lw=0.6, ls=":")
    ax.axvline(res["duration_s"] + 5.0, color="g", lw=0.6, ls="--", label="duration_s + 5 s")
    ax.axvline(300.0, color="orange", lw=0.6, ls=":", label="300 s (target 0.5 deg after)")
    ax.set_xlabel("data time, s")
    ax.set_ylabel("heading error, deg")
    if pub:
        lim = max(2.0, min(20.0, 1.1 * max(abs(e) for _, e in pub)))
        ax.set_ylim(-lim, lim)
    ax.set_title(
        f"gyroservice replay, shipped config, lasergyro.imu (ref 90.6 deg), commit {commit}", fontsize=8
    )
    ax.legend(fontsize=7, loc="upper right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)


# ---------------------------------------------------------------- what the base does
BANDS_HZ = ((1.0, 3.0), (10.0, 49.0))  # suspension rocking; engine lines


def base_look(imu_path: Path) -> dict:
    """A spectral look at the recording (body FRD): per band the rms of the band-passed
    gyro (deg/h) and accelerometer (mg) and the frequency of the largest Welch PSD peak
    per axis; and the tilt of each minute's mean specific force, with the steps between
    consecutive minutes (deg)."""
    import numpy as np
    from scipy.signal import butter, sosfiltfilt, welch

    from gyroservice.io_psins import read_psins_blocks, read_psins_header
    from gyroservice.samples import ImuBlock

    hdr = read_psins_header(imu_path)
    b = ImuBlock.concat(list(read_psins_blocks(imu_path)))
    fs = hdr.rate_hz
    out: dict = {"bands": [], "rate_hz": fs, "duration_s": float(b.t_s[-1] - b.t_s[0] + 1.0 / fs)}
    for lo, hi in BANDS_HZ:
        sos = butter(4, [lo, hi], btype="band", fs=fs, output="sos")
        row = {"band_hz": (lo, hi)}
        for name, x, scale in (
            ("gyro_dph", b.gyro_rad_s, math.degrees(1.0) * 3600.0),
            ("accel_mg", b.accel_mps2, 1.0 / 9.80665e-3),
        ):
            y = sosfiltfilt(sos, x - x.mean(axis=0), axis=0)
            f, p = welch(x - x.mean(axis=0), fs=fs, nperseg=4096, axis=0)
            m = (f >= lo) & (f < hi)
            row[name] = [float(v) for v in np.sqrt(np.mean(y**2, axis=0)) * scale]
            row[name + "_peak_hz"] = [float(f[m][int(np.argmax(p[m, k]))]) for k in range(3)]
        out["bands"].append(row)
    n = int(round(60.0 * fs))
    k = len(b) // n
    fm = b.accel_mps2[: k * n].reshape(k, n, 3).mean(axis=1)
    roll = np.degrees(np.arctan2(-fm[:, 1], -fm[:, 2]))
    pitch = np.degrees(np.arctan2(fm[:, 0], np.hypot(fm[:, 1], fm[:, 2])))
    steps = np.hypot(np.diff(roll), np.diff(pitch))
    out["tilt"] = {
        "minutes": k,
        "roll_range_deg": [float(roll.min()), float(roll.max())],
        "pitch_range_deg": [float(pitch.min()), float(pitch.max())],
        "step_median_deg": float(np.median(steps)),
        "step_max_deg": float(steps.max()),
        "steps_over_0p1_deg": int((steps > 0.1).sum()),
    }
    return out


def base_table(look: dict) -> str:
    axes = ("F", "R", "D")
    out = [
        "| band | gyro rms F / R / D (deg/h) | peak (Hz) | accel rms F / R / D (mg) | peak (Hz) |",
        "|---|---|---|---|---|",
    ]
    for r in look["bands"]:
        lo, hi = r["band_hz"]
        g = " / ".join(f"{v:.0f}" for v in r["gyro_dph"])
        a = " / ".join(f"{v:.2f}" for v in r["accel_mg"])
        gp = " / ".join(f"{v:.1f}" for v in r["gyro_dph_peak_hz"])
        ap = " / ".join(f"{v:.1f}" for v in r["accel_mg_peak_hz"])
        out.append(f"| {lo:g}-{hi:g} Hz | {g} | {gp} | {a} | {ap} |")
    t = look["tilt"]
    out.append("")
    out.append(
        f"Tilt of each minute's mean specific force ({t['minutes']} minutes): roll "
        f"{t['roll_range_deg'][0]:.3f} to {t['roll_range_deg'][1]:.3f} deg, pitch "
        f"{t['pitch_range_deg'][0]:.3f} "
        f"to {t['pitch_range_deg'][1]:.3f} deg; step between consecutive minutes median "
        f"{t['step_median_deg']:.3f} deg, largest {t['step_max_deg']:.3f} deg, "
        f"{t['steps_over_0p1_deg']} steps above 0.1 deg. (Axes {', '.join(axes)}: body forward, right, down.)"
    )
    return "\n".join(out)


# ---------------------------------------------------------------- tables
def _w(w: float | None) -> str:
    return "whole (1847 s)" if w is None else f"{w:g} s"


def align_table(rows: list[Row]) -> str:
    out = [
        "| method | window | heading (deg) | error (deg) | 1 sigma (deg) | abs(err) <= 3 sigma "
        "| method used, data used | refusal |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r.heading_deg is None:
            msg = (r.refusal or "").replace("|", "/")
            out.append(f"| {r.method} | {_w(r.window_s)} | - | - | - | - | - | {msg} |")
            continue
        used = f"{r.method_used}, {r.used_s:.0f} s" if r.used_s is not None else f"{r.method_used}"
        out.append(
            f"| {r.method} | {_w(r.window_s)} | {r.heading_deg:.3f} | {r.err_deg:+.3f} | {r.sigma_deg:.3f} | "
            f"{'yes' if r.covered else '**no**'} | {used} | |"
        )
    return "\n".join(out)


def daemon_table(res: dict) -> str:
    s = daemon_summary(res)
    f = res["final"]

    def num(v, fmt):
        return "-" if v is None else format(v, fmt)

    lines = [
        "| what | value |",
        "|---|---|",
        "| config | config/gyroservice.toml; [site] the header's, [input] driver psins over the file at 100 "
        f"Hz, sensor {res['sensor']} |",
        f"| alignment duration_s | {res['duration_s']:g} s (target: first heading by "
        f"{res['duration_s'] + 5:g} s) |",
        f"| first published heading | {num(s['first_s'], '.2f')} s, error "
        f"{num(s.get('first_err_deg'), '+.3f')} deg |",
        f"| published 127250 headings | {s['n']} |",
        f"| largest abs error, all published | {num(s['max_abs_err_deg'], '.3f')} deg (target 1.0) |",
        f"| largest abs error after 300 s | {num(s['max_abs_err_after_300_deg'], '.3f')} deg (target 0.5) |",
        f"| last published error | {num(s['final_err_deg'], '+.3f')} deg |",
        f"| final state | {res.get('state')} ({res.get('state_reason')}), {res.get('motion_events')} motion "
        "events |",
        f"| final solution | {f.get('method_used')}, heading {num(f.get('heading_deg'), '.3f')} deg, "
        f"1 sigma {num(f.get('heading_sigma_deg'), '.3f')} deg, over {num(f.get('duration_s'), '.0f')} s |",
        f"| replay exit code, CPU | {res['exit']}, {res['cpu_s']:.1f} s |",
    ]
    if res.get("error"):
        lines.append(f"| error | {res['error']} |")
    return "\n".join(lines)


def error_over_time(res: dict) -> str:
    """The published error at a few data times (the last heading published by then)."""
    pub = res["published"]
    out = ["| data time (s) | 65 | 125 | 185 | 305 | 600 | 900 | 1200 | 1500 | 1800 |", "|---|" + "---|" * 9]
    cells = []
    for t_q in (65, 125, 185, 305, 600, 900, 1200, 1500, 1800):
        before = [e for t, e in pub if t <= t_q]
        cells.append("-" if not before else f"{before[-1]:+.3f}")
    out.append("| published error (deg) | " + " | ".join(cells) + " |")
    return "\n".join(out)


def replace_block(text: str, name: str, body: str) -> str:
    a, b = f"<!-- realdata-bench:{name} -->", f"<!-- /realdata-bench:{name} -->"
    if a not in text or b not in text:
        raise SystemExit(f"docs/reports/realdata.md: markers {a} ... {b} missing")
    i, j = text.index(a) + len(a), text.index(b)
    return text[:i] + "\n" + body.rstrip() + "\n" + text[j:]


def commit_id() -> str:
    try:
        c = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True, check=False
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=REPO,
            capture_output=True,
            text=True,
            check=False,
        ).stdout.strip()
        return c + ("+changes" if dirty else "") if c else "unknown"
    except OSError:
        return "unknown"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data-dir", default=None)
    ap.add_argument("--no-write", action="store_true", help="print the tables, write no docs")
    ap.add_argument(
        "--no-open-gate", action="store_true", help="skip the runs with the motion gate opened by hand"
    )
    ap.add_argument("--no-daemon", action="store_true")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--sensor", default=DAEMON_SENSOR, help="the daemon's [input] sensor profile")
    ap.add_argument("--json", default=None, help="also write every number to this JSON file")
    args = ap.parse_args(argv)
    d = find_realdata_dir(args.data_dir)
    if d is None:
        print(
            f"realdata_bench: {RECORDING} not found: give --data-dir, set GYROSERVICE_REALDATA_DIR, or put "
            f"it in {REPO.parent / 'shared' / 'realdata'}",
            file=sys.stderr,
        )
        return 1
    imu = d / RECORDING
    commit = commit_id()
    t_start = time.monotonic()
    gates = ("defaults",) + (() if args.no_open_gate else ("open",))
    rows: dict[str, list[Row]] = {g: [] for g in gates}
    for gate in gates:
        for method in args.methods.split(","):
            for w in WINDOWS_S:
                r = align_row(imu, method, w, gate)
                rows[gate].append(r)
                desc = (
                    f"{r.heading_deg:.3f} deg, err {r.err_deg:+.3f}, sigma {r.sigma_deg:.3f}, "
                    f"{r.method_used} on {r.used_s} s"
                    if r.heading_deg is not None
                    else r.refusal
                )
                print(f"[{gate}] {method:13s} {_w(w):15s} {desc}  (CPU {r.cpu_s:.1f} s)", flush=True)
    look = base_look(imu)
    res = None
    if not args.no_daemon:
        with tempfile.TemporaryDirectory(prefix="gs-realdata-") as work:
            res = daemon_run(imu, Path(work), args.sensor)
        print(json.dumps(daemon_summary(res)), f"final {res['final']}", flush=True)
    print(f"bench wall time {time.monotonic() - t_start:.0f} s, commit {commit}")
    if args.json:
        Path(args.json).write_text(
            json.dumps(
                {
                    "commit": commit,
                    "rows": {g: [r.as_dict() for r in rs] for g, rs in rows.items()},
                    "daemon": res,
                    "base": look,
                },
                indent=1,
                allow_nan=False,
            )
        )
    tables = {"base": base_table(look), "align": align_table(rows["defaults"])}
    if "open" in rows:
        tables["align-open"] = align_table(rows["open"])
    if res is not None:
        tables["daemon"] = daemon_table(res) + "\n\n" + error_over_time(res)
    for name, body in tables.items():
        print(f"\n{name}\n{body}")
    if args.no_write:
        return 0
    doc = REPO / "docs" / "reports" / "realdata.md"
    text = doc.read_text()
    text = re.sub(r"measured at commit [0-9a-f]+(\+changes)?", f"measured at commit {commit}", text)
    for name, body in tables.items():
        text = replace_block(text, name, body)
    doc.write_text(text)
    if res is not None:
        plot_daemon(res, REPO / "docs" / "reports" / "realdata-daemon.png", commit)
    print(f"wrote {doc}" + (" and docs/reports/realdata-daemon.png" if res is not None else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
