"""Live-daemon and replay performance: CPU, latency, replay speed, memory (R-PERF).

Run:  .venv/bin/python -m benchmarks.perf_daemon            (everything; writes docs/reports/perf-daemon.md)
      .venv/bin/python -m benchmarks.perf_daemon live latency --reps 3 --no-write

Measurements (each against the project's per-frame path in the same run, where it
applies: ``benchmarks/_perframe.py`` runs the same daemon with the driver fed one
36-byte frame per call):

* ``live``: ``gyroservice run`` as a subprocess reading KVH 1750 Format A frames from a
  pty; a writer thread here streams simulated frames with ``gyroservice.sim.stream.emit``
  at real time (20 ms writes); NMEA 2000 to a python-can ``virtual`` bus. CPU time of the
  daemon process (``/proc/PID/stat`` utime+stime, all threads) over ``--seconds`` of
  steady-state input after a warm-up, divided by the seconds of data the daemon counted
  (status socket): CPU-s per s of input = fraction of one core. 1 kHz and 5 kHz.
* ``latency``: daemon as above at 1 kHz with a 2 s alignment; the writer timestamps
  (``time.time``, just before the write) the write that carries the last byte of the sample completing the
  alignment window; the daemon's candump log (``[output.nmea2000] log``, timestamped with
  ``time.time`` right after each ``bus.send``) gives the first 127250 with a valid heading.
  Repeated by unplugging/replugging the pty (the daemon restarts from WAITING each time).
* ``replay``: ``gyroservice replay`` of 1 h of 1 kHz KVH data (3.6 M frames), wall time of
  the whole process (interpreter start included). The per-frame path is timed on a
  6-minute prefix and reported as x real time.
* ``rss``: ``gyroservice run`` with a file transport reading a FIFO into which 2 h of 1 kHz
  data are written as fast as the daemon takes them; VmRSS / VmHWM sampled when the
  daemon's sample count passes the 10 min and the 2 h marks.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import platform
import re
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

from gyroservice.daemon.status import query_status
from gyroservice.drivers import make_driver
from gyroservice.earth import Site
from gyroservice.sim import ImuErrors, Pose, simulate_static
from gyroservice.sim.stream import emit
from tests.helpers.harness import PtyLink, write_config

FRAME = 36  # KVH 1750 Format A
CLK_TCK = os.sysconf("SC_CLK_TCK")
EXE = [sys.executable, "-m", "gyroservice"]
PERFRAME = [sys.executable, str(ROOT / "benchmarks" / "_perframe.py"), str(FRAME)]
PATHS = {"batch": EXE, "per-frame": PERFRAME}


# ---------------------------------------------------------------- helpers
def machine() -> dict:
    model = "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = "?"
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                mem = f"{int(line.split()[1]) / 1024 / 1024:.1f} GiB"
    except OSError:
        pass
    return {
        "nproc": os.cpu_count(),
        "cpu": model,
        "mem": mem,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "kernel": platform.release(),
        "date": time.strftime("%Y-%m-%d %H:%M"),
    }


def loadavg() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def cpu_s(pid: int) -> float:
    f = Path(f"/proc/{pid}/stat").read_text()
    rest = f[f.rindex(")") + 2 :].split()
    return (int(rest[11]) + int(rest[12])) / CLK_TCK  # utime, stime (fields 14, 15)


def vm(pid: int) -> dict:
    out = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(("VmRSS", "VmHWM")):
            k, v = line.split(":")
            out[k] = int(v.split()[0]) / 1024.0  # MiB
    return out


def pose():
    return Pose(Site.from_deg(45.0, 7.0, 100.0), *np.radians((0.5, -0.8, 77.0)))


def blocks(cfg_profile, rate, seconds, seed=1, block_s=1.0):
    return simulate_static(
        pose(), ImuErrors.from_profile(cfg_profile, None), rate, seconds, seed=seed, block_s=block_s
    )


def profile():
    from gyroservice.config import load_sensor_profile

    return load_sensor_profile("kvh1750")


def median(xs):
    return statistics.median(xs) if xs else float("nan")


def pctl(xs, q):
    return float(np.percentile(np.asarray(xs), q)) if xs else float("nan")


class Daemon:
    """``gyroservice run`` (or the per-frame variant) as a subprocess."""

    def __init__(self, cmd, cfg_path, sock, log_path):
        self.sock = sock
        self.log = open(log_path, "wb")
        self.p = subprocess.Popen(
            cmd + ["run", "--config", str(cfg_path), "--log-level", "WARNING"],
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )

    def status(self, timeout_s=2.0):
        return query_status(self.sock, timeout_s=timeout_s)

    def wait(self, pred, timeout_s=30.0):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.p.poll() is not None:
                raise RuntimeError(f"daemon exited with {self.p.returncode}")
            try:
                st = self.status()
                if pred(st):
                    return st
            except (OSError, ValueError):
                pass
            time.sleep(0.05)
        raise TimeoutError("daemon did not reach the expected state")

    def stop(self):
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGTERM)
            try:
                self.p.wait(10)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait()
        self.log.close()


class Port:
    """pyserial-like port for ``emit`` that writes to the pty master and can timestamp
    the write carrying byte number ``mark`` (just before it)."""

    def __init__(self, link, mark=None):
        self.link, self.mark = link, mark
        self.n = 0
        self.t_mark = None

    def write(self, data):
        # stamp BEFORE the write that carries byte ``mark``: a stamp taken after it can come
        # late when this thread is preempted on return from write (seen: a negative latency)
        if self.mark is not None and self.t_mark is None and self.n + len(data) >= self.mark:
            self.t_mark = time.time()
        self.link.write(data)
        self.n += len(data)
        return len(data)


def config(
    d,
    *,
    rate,
    url,
    channel,
    duration_s,
    transport="serial",
    n2k_log=None,
    method="differential",
    name="gyroservice.toml",
    extra_toml="",
):
    """``extra_toml``: appended to the [input.kvh1750] section (and may open others)."""
    extra = '[input.kvh1750]\nformat = "A"\n' + extra_toml
    p = write_config(
        d,
        driver="kvh1750",
        url=url,
        rate_hz=rate,
        channel=channel,
        duration_s=duration_s,
        sensor="kvh1750",
        transport=transport,
        level="WARNING",
        extra=extra,
    )
    if method != "differential":
        p.write_text(p.read_text().replace('method = "differential"', f'method = "{method}"', 1))
    if name != p.name:
        p = p.rename(p.with_name(name))
    if n2k_log:
        text = p.read_text().replace("bitrate = 250000\n", f'bitrate = 250000\nlog = "{n2k_log}"\n', 1)
        p.write_text(text)
    return p


# ---------------------------------------------------------------- live CPU
def live_once(
    path, rate, seconds, warmup_s, method="differential", extra_toml="", source=None, emit_options=None
):
    """``source(profile, rate, seconds)``: the blocks to stream (default: still data),
    encoded with driver options ``emit_options``."""
    d = Path(tempfile.mkdtemp(prefix="gsperf-", dir="/tmp"))
    link = PtyLink(str(d / "tty"))
    cfg = config(
        d,
        rate=rate,
        url=link.path,
        channel=f"perf-{os.getpid()}",
        duration_s=10.0,
        method=method,
        extra_toml=extra_toml,
    )
    source = source or blocks
    dm = Daemon(PATHS[path], cfg, str(d / "status.sock"), d / "daemon.log")
    stop = threading.Event()
    err = []
    try:
        dm.wait(lambda s: s["connected"])
        total = warmup_s + seconds + 5.0

        def writer():
            try:
                emit(
                    source(profile(), rate, total),
                    "kvh1750",
                    rate,
                    port=Port(link),
                    speed=1.0,
                    stop=stop,
                    options=emit_options,
                )
            except Exception as exc:  # pragma: no cover
                err.append(exc)

        th = threading.Thread(target=writer, daemon=True)
        th.start()
        time.sleep(warmup_s)
        s0, c0, w0 = dm.status()["samples"], cpu_s(dm.p.pid), time.monotonic()
        l0 = loadavg()
        time.sleep(seconds)
        s1, c1, w1 = dm.status()["samples"], cpu_s(dm.p.pid), time.monotonic()
        st = dm.status()
        stop.set()
        th.join(5)
        if err:
            raise err[0]
        data_s = (s1 - s0) / rate
        return {
            "path": path,
            "rate": rate,
            "cpu_s": c1 - c0,
            "data_s": data_s,
            "wall_s": w1 - w0,
            "frac": (c1 - c0) / data_s,
            "state": st["state"],
            "rejects": st["rejects"],
            "load": l0 + " / " + loadavg(),
        }
    finally:
        stop.set()
        dm.stop()
        link.close()
        shutil.rmtree(d, ignore_errors=True)


def bench_live(reps, seconds, warmup_s, rates=(1000.0, 5000.0), paths=("batch", "per-frame")):
    res = []
    for r in range(reps):
        for rate in rates:
            for path in paths:
                x = live_once(path, rate, seconds, warmup_s)
                print(
                    f"live rep {r} {path:9s} {rate:6.0f} Hz: {100 * x['frac']:.2f} % of a core "
                    f"({x['cpu_s']:.2f} CPU-s / {x['data_s']:.1f} s data, state {x['state']}, load "
                    f"{x['load']})",
                    flush=True,
                )
                res.append(x)
    return res


# ---------------------------------------------------------------- latency
def _first_heading_after(log_path, t_after):
    """time.time of the first 127250 with a valid heading logged after ``t_after``."""
    rx = re.compile(r"\((\d+\.\d+)\) \S+ ([0-9A-F]{8})#([0-9A-F]*)")
    try:
        text = Path(log_path).read_text()
    except OSError:
        return None
    for m in rx.finditer(text):
        t = float(m.group(1))
        if t < t_after:
            continue
        can_id = int(m.group(2), 16)
        pgn = (can_id >> 8) & 0x3FFFF
        if pgn != 127250:
            continue
        data = bytes.fromhex(m.group(3))
        if int.from_bytes(data[1:3], "little") != 0xFFFF:
            return t
    return None


def bench_latency(reps, path="batch", rate=1000.0, duration_s=2.0, method="differential"):
    d = Path(tempfile.mkdtemp(prefix="gslat-", dir="/tmp"))
    link = PtyLink(str(d / "tty"))
    n2k_log = d / "n2k.log"
    cfg = config(
        d,
        rate=rate,
        url=link.path,
        channel=f"lat-{os.getpid()}",
        duration_s=duration_s,
        n2k_log=str(n2k_log),
        method=method,
    )
    from gyroservice.config import load_config

    c = load_config(cfg)
    wn = max(2, int(round(c.stationarity.window_s * rate)))
    needed = max(1, int(round(duration_s * rate)))
    k_samples = math.ceil(needed / wn) * wn  # the sample completing the alignment window (1-based)
    dm = Daemon(PATHS[path], cfg, str(d / "status.sock"), d / "daemon.log")
    lat = []
    try:
        for r in range(reps):
            dm.wait(
                lambda s, r=r: s["connected"] and s["reconnects"] == r and s["state"] == "WAITING_STATIONARY"
            )
            t_start = time.time()
            port = Port(link, mark=k_samples * FRAME)
            emit(
                blocks(profile(), rate, k_samples / rate + 0.3, seed=10 + r),
                "kvh1750",
                rate,
                port=port,
                speed=1.0,
            )
            t_h = None
            end = time.monotonic() + 3.0
            while time.monotonic() < end:
                t_h = _first_heading_after(n2k_log, t_start)
                if t_h is not None:
                    break
                time.sleep(0.05)
            if t_h is None or port.t_mark is None:
                print(f"latency rep {r}: no heading ({dm.status()})", flush=True)
            else:
                lat.append(t_h - port.t_mark)
                print(f"latency rep {r} {path} {method}: {1e3 * (t_h - port.t_mark):.2f} ms", flush=True)
            link.replug()
    finally:
        dm.stop()
        link.close()
        shutil.rmtree(d, ignore_errors=True)
    return {
        "path": path,
        "method": method,
        "rate": rate,
        "n": len(lat),
        "median_ms": 1e3 * median(lat),
        "p99_ms": 1e3 * pctl(lat, 99),
        "max_ms": 1e3 * max(lat) if lat else float("nan"),
        "min_ms": 1e3 * min(lat) if lat else float("nan"),
        "reps": reps,
        "load": loadavg(),
    }


# ---------------------------------------------------------------- replay / rss data
def gen_log(path, rate=1000.0, seconds=3600.0):
    enc = make_driver("kvh1750", rate, {"format": "A"})
    t0 = time.perf_counter()
    with open(path, "wb") as f:
        for b in blocks(profile(), rate, seconds, seed=3, block_s=60.0):
            f.write(enc.encode(b))
    return time.perf_counter() - t0


@contextlib.contextmanager
def generated_log(gen, name, prefix="gsperf-data-"):
    """(work directory, log path) with the log made by ``gen(path)`` (returns seconds);
    the directory is removed afterwards."""
    work = Path(tempfile.mkdtemp(prefix=prefix, dir="/tmp"))
    try:
        log = work / name
        g = gen(log)
        print(f"generated {log} ({os.path.getsize(log) / 1e6:.0f} MB) in {g:.1f} s", flush=True)
        yield work, log
    finally:
        shutil.rmtree(work, ignore_errors=True)


def timed(cmd):
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _, status, ru = os.wait4(p.pid, 0)
    dt = time.perf_counter() - t0
    out = p.stdout.read().decode()
    if os.waitstatus_to_exitcode(status) not in (0,):
        raise SystemExit(f"failed: {' '.join(cmd)}: {p.stderr.read().decode()[-2000:]}")
    return dt, ru.ru_maxrss / 1024.0, json.loads(out)


def bench_replay(reps, log, workdir, rate=1000.0, perframe_s=360.0, method="differential"):
    cfg = config(
        workdir,
        rate=rate,
        url=str(log),
        channel="unused",
        duration_s=60.0,
        transport="file",
        method=method,
        name=f"replay-{method}.toml",
    )
    out = workdir / "replay_n2k.log"
    res = {"method": method, "batch": [], "batch_nopub": [], "per-frame": []}
    small = workdir / "prefix.bin"
    with open(log, "rb") as f, open(small, "wb") as g:
        g.write(f.read(int(perframe_s * rate) * FRAME))
    for r in range(reps):
        if out.exists():
            out.unlink()
        dt, rss, j = timed(EXE + ["replay", str(log), "--config", str(cfg), "--out", str(out)])
        res["batch"].append(
            {
                "wall_s": dt,
                "rss_mib": rss,
                "samples": j["samples"],
                "frames_sent": j["nmea2000_frames_sent"],
                "state": j["state"],
                "heading_deg": (j["solution"] or {}).get("heading_deg"),
                "load": loadavg(),
            }
        )
        dt, rss, j = timed(EXE + ["replay", str(log), "--config", str(cfg), "--no-publish"])
        res["batch_nopub"].append({"wall_s": dt, "rss_mib": rss, "samples": j["samples"], "load": loadavg()})
        if r == 0:
            if out.exists():
                out.unlink()
            dt, rss, j = timed(PERFRAME + ["replay", str(small), "--config", str(cfg), "--out", str(out)])
            res["per-frame"].append(
                {
                    "wall_s": dt,
                    "rss_mib": rss,
                    "samples": j["samples"],
                    "frames_sent": j["nmea2000_frames_sent"],
                    "load": loadavg(),
                }
            )
        print(
            f"replay rep {r} {method}: batch {res['batch'][-1]['wall_s']:.2f} s "
            f"({res['batch'][-1]['samples']} samples, {res['batch'][-1]['frames_sent']} frames out), "
            f"no-publish {res['batch_nopub'][-1]['wall_s']:.2f} s, per-frame "
            f"{res['per-frame'][-1]['wall_s']:.2f} s for {res['per-frame'][-1]['samples']} samples; "
            f"load {loadavg()}",
            flush=True,
        )
    return res


def bench_rss(
    log, workdir, path="batch", rate=1000.0, copies=2, marks_s=(600.0,), method="differential", extra_toml=""
):
    fifo = workdir / f"feed-{path}.fifo"
    if fifo.exists():
        fifo.unlink()
    os.mkfifo(fifo)
    sock = f"/tmp/gsrss-{os.getpid()}-{path}.sock"
    d = workdir / f"rss-{path}"
    cfg = config(
        d,
        rate=rate,
        url=str(fifo),
        channel=f"rss-{os.getpid()}",
        duration_s=60.0,
        transport="file",
        method=method,
        extra_toml=extra_toml,
    )
    text = cfg.read_text().replace(str(d / "status.sock"), sock)
    cfg.write_text(text)
    total = int(os.path.getsize(log) // FRAME) * copies
    dm = Daemon(PATHS[path], cfg, sock, d / "daemon.log")
    stop = threading.Event()

    def feeder():
        with open(fifo, "wb") as f:
            for _ in range(copies):
                with open(log, "rb") as g:
                    while not stop.is_set():
                        b = g.read(1 << 20)
                        if not b:
                            break
                        f.write(b)

    th = threading.Thread(target=feeder, daemon=True)
    samples = []
    try:
        dm.wait(lambda s: True)
        t0 = time.perf_counter()
        th.start()
        pending = list(marks_s)
        end = time.monotonic() + 900
        while time.monotonic() < end:
            st = dm.status()
            n = st["samples"]
            if pending and n >= pending[0] * rate:
                samples.append({"mark_s": pending.pop(0), "samples": n, **vm(dm.p.pid)})
            if n >= total:
                samples.append({"mark_s": total / rate, "samples": n, **vm(dm.p.pid)})
                break
            time.sleep(0.05)
        wall = time.perf_counter() - t0
    finally:
        stop.set()
        dm.stop()
        th.join(5)
        fifo.unlink()
    res = {"path": path, "points": samples, "wall_s": wall, "state": st["state"], "load": loadavg()}
    print(f"rss {path}: {samples} in {wall:.1f} s (state {st['state']}); load {loadavg()}", flush=True)
    return res


# ---------------------------------------------------------------- report
def _yes(ok):
    return "yes" if ok else "**no**"


def write_report(m, live, lat, reps, rss, notes=""):
    L = ["# Daemon and replay performance\n"]
    L.append(
        f"Generated by `benchmarks/perf_daemon.py` on {m['date']} (UTC). Machine: {m['nproc']} cores, "
        f"{m['cpu']}, {m['mem']} RAM, Linux {m['kernel']}, Python {m['python']}, numpy {m['numpy']}. "
        "The machine is shared with other jobs (load averages beside each run below); figures are "
        "medians of the repeated runs. KVH 1750 Format A, sensor profile `kvh1750`, "
        '`[alignment] method = "differential"` (the shipped default) unless a row says otherwise.\n'
    )
    rows = []

    def live_med(path, rate):
        xs = [x["frac"] for x in live if x["path"] == path and x["rate"] == rate]
        return (100 * median(xs), len(xs)) if xs else None

    for rate, tgt in ((1000.0, 3.0), (5000.0, 10.0)):
        b, p = live_med("batch", rate), live_med("per-frame", rate)
        if b:
            rows.append(
                (
                    f"live CPU at {rate / 1000:.0f} kHz, % of one core",
                    f"<= {tgt:g} %",
                    f"{b[0]:.2f} % (n={b[1]})",
                    f"{p[0]:.2f} % (n={p[1]})" if p else "-",
                    _yes(b[0] <= tgt),
                )
            )
    for x in lat:
        if x["path"] != "batch":
            continue
        pf = next((y for y in lat if y["path"] == "per-frame" and y["method"] == x["method"]), None)
        rows.append(
            (
                f"latency to first 127250 with heading, median ({x['method']})",
                "<= 5 ms",
                f"{x['median_ms']:.1f} ms (n={x['n']})",
                f"{pf['median_ms']:.1f} ms (n={pf['n']})" if pf else "-",
                _yes(x["median_ms"] <= 5),
            )
        )
        rows.append(
            (
                f"latency, p99 ({x['method']})",
                "<= 20 ms",
                f"{x['p99_ms']:.1f} ms",
                f"{pf['p99_ms']:.1f} ms" if pf else "-",
                _yes(x["p99_ms"] <= 20),
            )
        )
    for rep in reps:
        b = median([x["wall_s"] for x in rep["batch"]])
        nb = median([x["wall_s"] for x in rep["batch_nopub"]])
        pf = rep["per-frame"]
        pf_x = median([x["samples"] / 1000.0 / x["wall_s"] for x in pf]) if pf else float("nan")
        pf_txt = f"{pf_x:.0f}x real time (~{3600 / pf_x:.0f} s for 1 h; timed on 6 min)" if pf else "-"
        rows.append(
            (
                f"`replay` 1 h at 1 kHz (3.6 M frames), NMEA 2000 to `--out` ({rep['method']})",
                "<= 5 s (>= 700x)",
                f"{b:.1f} s = {3600 / b:.0f}x (n={len(rep['batch'])})",
                pf_txt,
                _yes(b <= 5),
            )
        )
        rows.append(
            (
                f"`replay` 1 h, `--no-publish` ({rep['method']})",
                "<= 5 s",
                f"{nb:.1f} s = {3600 / nb:.0f}x (n={len(rep['batch_nopub'])})",
                "-",
                _yes(nb <= 5),
            )
        )
    for x in rss:
        pts = x["points"]
        if len(pts) >= 2:
            a, z = pts[0], pts[-1]
            ratio = z["VmRSS"] / a["VmRSS"]
            rows.append(
                (
                    "RSS after 2 h of 1 kHz input vs after 10 min",
                    "within 10 %",
                    f"{a['VmRSS']:.1f} -> {z['VmRSS']:.1f} MiB ({100 * (ratio - 1):+.1f} %); "
                    f"VmHWM {z['VmHWM']:.1f} MiB",
                    "-",
                    _yes(abs(ratio - 1) <= 0.10),
                )
            )
    L.append("## Results against the targets of R-PERF\n")
    L.append("| measurement | target | this code (batch path) | per-frame path, same run | target met |")
    L.append("|---|---|---|---|---|")
    L += ["| " + " | ".join(r) + " |" for r in rows]
    L.append("")
    L.append("## Raw runs\n")
    if live:
        L.append(
            "Live CPU (CPU-s of the daemon process per s of input = fraction of one core; "
            "load = 1/5/15-min load averages at start / end of the measured interval):\n"
        )
        L.append("| path | rate | CPU s | data s | % of a core | state | load |")
        L.append("|---|---|---|---|---|---|---|")
        for x in live:
            L.append(
                f"| {x['path']} | {x['rate']:.0f} Hz | {x['cpu_s']:.2f} | {x['data_s']:.1f} | "
                f"{100 * x['frac']:.2f} | {x['state']} | {x['load']} |"
            )
        L.append("")
    for x in lat:
        L.append(
            f"- latency, {x['path']} path, `{x['method']}`, {x['rate']:.0f} Hz, {x['n']}/{x['reps']} "
            f"alignments: median {x['median_ms']:.2f} ms, p99 {x['p99_ms']:.2f} ms, min {x['min_ms']:.2f} "
            f"ms, max {x['max_ms']:.2f} ms; load {x['load']}"
        )
    if lat:
        L.append("")
    for rep in reps:
        for k in ("batch", "batch_nopub", "per-frame"):
            xs = rep[k]
            if xs:
                L.append(
                    f"- replay `{rep['method']}` {k}: "
                    + "; ".join(f"{x['wall_s']:.2f} s ({x['samples']} samples, load {x['load']})" for x in xs)
                )
    if reps:
        L.append("")
    for x in rss:
        L.append(
            f"- RSS ({x['path']}, `gyroservice run`, file transport): "
            + "; ".join(
                f"{p['samples'] / 1000 / 60:.1f} min of data: VmRSS {p['VmRSS']:.1f} MiB, VmHWM "
                f"{p['VmHWM']:.1f} MiB"
                for p in x["points"]
            )
            + f"; 2 h of data fed in {x['wall_s']:.0f} s; load {x['load']}"
        )
    L.append("")
    L.append(notes)
    return "\n".join(L) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", nargs="*", default=["live", "latency", "replay", "rss"])
    ap.add_argument("--reps", type=int, default=3, help="live / replay repetitions")
    ap.add_argument("--seconds", type=float, default=40.0, help="live: measured seconds of input per run")
    ap.add_argument("--warmup", type=float, default=15.0, help="live: seconds of input before measuring")
    ap.add_argument("--replay-reps", type=int, default=2)
    ap.add_argument("--latency-reps", type=int, default=20)
    ap.add_argument("--perframe-latency-reps", type=int, default=10)
    ap.add_argument(
        "--methods", default="differential,coarse", help="alignment methods for latency and replay"
    )
    ap.add_argument("--paths", default="batch,per-frame")
    ap.add_argument("--no-write", action="store_true", help="do not write docs/reports/perf-daemon.md")
    ap.add_argument("--json", default=None, help="also dump the raw results here")
    ap.add_argument(
        "--notes",
        default=str(ROOT / "benchmarks" / "perf_notes.md"),
        help="markdown appended to docs/reports/perf-daemon.md (method and discussion)",
    )
    ap.add_argument(
        "--from-json", default=None, help="only rewrite docs/reports/perf-daemon.md from a --json dump"
    )
    a = ap.parse_args(argv)
    if a.from_json:
        r = json.loads(Path(a.from_json).read_text())
        notes = Path(a.notes).read_text() if a.notes and os.path.exists(a.notes) else ""
        text = write_report(r["machine"], r["live"], r["latency"], r["replay"], r["rss"], notes)
        (ROOT / "docs" / "reports" / "perf-daemon.md").write_text(text)
        print(text)
        return 0
    paths = tuple(a.paths.split(","))
    methods = tuple(a.methods.split(","))
    m = machine()
    print(f"machine: {m}; load {loadavg()}", flush=True)
    live, lat, reps, rss = [], [], [], []
    if "live" in a.what:
        live = bench_live(a.reps, a.seconds, a.warmup, paths=paths)
    if "latency" in a.what:
        for meth in methods:
            for p in paths:
                n = a.latency_reps if p == "batch" else a.perframe_latency_reps
                lat.append(bench_latency(n, path=p, method=meth))
                print(lat[-1], flush=True)
    if "replay" in a.what or "rss" in a.what:
        with generated_log(gen_log, "kvh_1h_1khz.bin") as (work, log):
            if "replay" in a.what:
                for meth in methods:
                    reps.append(bench_replay(a.replay_reps, log, work, method=meth))
            if "rss" in a.what:
                rss.append(bench_rss(log, work))
    res = {"machine": m, "live": live, "latency": lat, "replay": reps, "rss": rss}
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1, default=str))
    notes = Path(a.notes).read_text() if a.notes and os.path.exists(a.notes) else ""
    text = write_report(m, live, lat, reps, rss, notes)
    if not a.no_write:
        (ROOT / "docs" / "reports" / "perf-daemon.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
