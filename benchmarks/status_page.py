"""What the status page costs: its load time in a browser and the daemon's CPU with 5 browsers open.

* Load: headless Chromium (Debian's, through playwright) opens the page ``--loads`` times, a
  new tab each time in a browser already running; the time is the page's own, from the
  navigation's start to the first data drawn (``body[data-ready-ms]``). Two servers: a real
  daemon (below) and the page's server alone with a full hour of history (3600 samples: the
  largest ``history.json`` the page fetches at load). The browser's first tab (its renderer
  cold) is given apart.
* CPU: ``gyroservice run`` on simulated FOG100 frames (a pty, real time, 100 Hz), aligned,
  then its CPU (user + system of the whole process, /proc/PID/stat) over ``--seconds``, in
  runs that alternate between ``[status.http]`` absent and present with 5 tabs polling it
  (1 s, each in a browser context of its own); each figure is the median of ``--runs``.
  The browsers run on the same 2 cores (they compete with the daemon), as they would not on
  a bridge PC: the difference is an upper bound of the page's own cost.
* The server alone: its event loop's thread (/proc/self/task/TID/stat) with the synthetic
  snapshot below, polled by ``--tabs`` plain HTTP clients as the page polls (``live.json``
  once a second, keep-alive), alternating with none: what the server itself costs, without
  the browsers' contention.

    .venv/bin/python -m benchmarks.status_page [--runs 5] [--seconds 15] [--loads 7]
        [--screenshots docs/guide]

Prints a markdown table (docs/guide/status-page.md quotes it); with ``--screenshots DIR``
writes ``status-page.png`` (the real daemon) and ``status-page-hour.png`` (an hour of
synthetic history) there.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import socket
import statistics
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

from tests.helpers.daemon_proc import DaemonProc, FogFeeder, fog_config, wait_status
from tests.helpers.harness import PtyLink
from tests.helpers.status_page import ServerThread

CHROMIUM = os.environ.get("GYRO_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` (all its threads)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) * TICK_S


def small_png(path: Path) -> None:
    """The screenshot as a 64-colour palette PNG (~30 kB instead of ~100: it goes into the
    repository; Pillow comes with matplotlib, the analysis extra)."""
    from PIL import Image

    with Image.open(path) as im:
        q = im.convert("RGB").quantize(colors=64, method=Image.Quantize.MEDIANCUT)
    q.save(path, optimize=True)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def load_ms(browser: Any, port: int) -> float:
    page = browser.new_page(viewport={"width": 1000, "height": 1100})
    try:
        page.goto(f"http://127.0.0.1:{port}/")
        page.wait_for_selector("body[data-ready='1']", timeout=20_000)
        return float(page.get_attribute("body", "data-ready-ms") or "nan")
    finally:
        page.close()


class Daemon:
    """A FOG100 daemon on a pty (real time), optionally with the page on ``port``."""

    def __init__(self, d: Path, port: int | None, data_s: float) -> None:
        self.link = PtyLink(str(d / "tty"))
        cfg = fog_config(d, self.link.path, channel=f"bench-{uuid.uuid4().hex[:8]}")
        if port is not None:
            cfg.write_text(cfg.read_text() + f'\n[status.http]\nlisten = "127.0.0.1:{port}"\n')
        self.sock = d / "status.sock"
        self.proc = DaemonProc(cfg, d)
        wait_status(self.sock, lambda s: True, proc=self.proc)
        self.feeder = FogFeeder(self.link, speed=1.0, duration_s=data_s)
        wait_status(self.sock, lambda s: s["heading_deg"] is not None, timeout_s=90, proc=self.proc)

    @property
    def pid(self) -> int:
        return int(self.proc.proc.pid)

    def close(self) -> None:
        self.feeder.halt()
        self.proc.proc.terminate()
        try:
            self.proc.wait(10.0)
        finally:
            self.proc.close()
            self.link.close()


def cpu_run(browser: Any | None, seconds: float, tabs: int) -> tuple[float, float]:
    """(% of a core of the daemon, requests per second the tabs made) over ``seconds``."""
    d = Path(tempfile.mkdtemp(prefix="gs-sp-", dir="/tmp"))
    port = free_port() if browser is not None else None
    daemon = Daemon(d, port, data_s=seconds + 60.0)
    contexts, requests = [], [0]
    try:
        if browser is not None:
            for _ in range(tabs):
                ctx = browser.new_context()
                page = ctx.new_page()
                page.on("request", lambda _r: requests.__setitem__(0, requests[0] + 1))
                page.goto(f"http://127.0.0.1:{port}/")
                page.wait_for_selector("body[data-ready='1']", timeout=20_000)
                contexts.append(ctx)
        # playwright's sync API hands over the request events only while it is called:
        # wait in it (the tabs poll on their own either way)
        wait = contexts[0].pages[0].wait_for_timeout if contexts else (lambda ms: time.sleep(ms / 1000))
        wait(2000)  # past the tabs' first loads
        n0, c0, t0 = requests[0], cpu_s(daemon.pid), time.monotonic()
        wait(seconds * 1000)
        c1, t1, n1 = cpu_s(daemon.pid), time.monotonic(), requests[0]
        return 100.0 * (c1 - c0) / (t1 - t0), (n1 - n0) / (t1 - t0)
    finally:
        for ctx in contexts:
            ctx.close()
        daemon.close()
        shutil.rmtree(d, ignore_errors=True)


def hour_snapshot(k: int) -> dict[str, Any]:
    """Sample ``k`` of a synthetic hour (for the screenshot and the largest history): still,
    then swaying, then under way with a turn; sigma shrinking as an alignment refines."""
    phase = "still" if k < 1200 else "swaying" if k < 2400 else "moving"
    heading_deg = 57.3 + (0.0 if k < 2700 else min(90.0, (k - 2700) * 0.5))
    return {
        "state": "NAVIGATING" if phase == "moving" else "ALIGNED",
        "state_reason": "synthetic history (benchmarks/status_page.py)",
        "heading_deg": heading_deg + 0.05 * math.sin(k / 30.0),
        "heading_sigma_deg": 0.05 + 0.5 * math.exp(-k / 300.0) + (0.02 if phase == "moving" else 0.0),
        "roll_deg": 2.0 * math.sin(k / 4.0) if phase != "still" else 0.1,
        "pitch_deg": 0.8 * math.sin(k / 5.0) if phase != "still" else -0.2,
        "rate_of_turn_dps": 0.5 if 2700 <= k < 2880 else 0.0,
        "ths_mode": "A",
        "ths_mode_reason": "",
        "base_motion": phase,
        "method_used": "sway" if phase == "swaying" else "differential",
        "connected": True,
        "input_rate_hz": 100.0,
        "samples": 100 * k,
        "uptime_s": float(k),
        "aiding": {"enabled": False},
    }


def hour_server() -> ServerThread:
    """The page's server alone, its history a full hour of :func:`hour_snapshot`."""
    k = [0]
    t_end = time.time()

    def snap() -> dict[str, Any]:
        k[0] += 1
        return hour_snapshot(min(k[0], 3599))

    s = ServerThread(snap, clock=lambda: t_end - 3600.0 + k[0])
    for _ in range(3600):
        s.call(s.srv.app.sample)
    return s


def thread_cpu_s(tid: int) -> float:
    fields = Path(f"/proc/self/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) * TICK_S


def server_cpu(seconds: float, clients: int) -> float:
    """% of a core of the server's loop thread over ``seconds`` with ``clients`` pollers."""
    import http.client
    import json
    import threading

    k = [0]

    def snap() -> dict[str, Any]:
        k[0] += 1
        return hour_snapshot(k[0] % 3600)

    s = ServerThread(snap)
    stop = threading.Event()

    def poller() -> None:
        c = http.client.HTTPConnection("127.0.0.1", s.port, timeout=10)
        seq = 0
        while not stop.is_set():
            c.request("GET", f"/live.json?since={seq}")
            seq = json.loads(c.getresponse().read())["history"]["seq"]
            stop.wait(1.0)
        c.close()

    try:
        tid = s.call(threading.get_native_id)
        threads = [threading.Thread(target=poller, daemon=True) for _ in range(clients)]
        for t in threads:
            t.start()
        time.sleep(2.0)
        c0, t0 = thread_cpu_s(tid), time.monotonic()
        time.sleep(seconds)
        c1, t1 = thread_cpu_s(tid), time.monotonic()
        stop.set()
        for t in threads:
            t.join(5)
        return 100.0 * (c1 - c0) / (t1 - t0)
    finally:
        s.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--loads", type=int, default=7)
    ap.add_argument("--tabs", type=int, default=5)
    ap.add_argument("--screenshots", type=Path, default=None)
    ap.add_argument("--screenshots-only", action="store_true", help="write the screenshots, measure nothing")
    args = ap.parse_args(argv)
    if args.screenshots_only:
        args.runs, args.loads, args.screenshots = 0, 1, args.screenshots or Path("docs/guide")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:
            # ---- load time: the full hour, then a real daemon
            hs = hour_server()
            try:
                cold_ms = load_ms(browser, hs.port)
                hour_ms = [load_ms(browser, hs.port) for _ in range(args.loads)]
                hour_bytes = len(hs.call(lambda: hs.srv.app.history_body(0)))
                if args.screenshots is not None:
                    page = browser.new_page(viewport={"width": 1000, "height": 1100})
                    page.goto(f"http://127.0.0.1:{hs.port}/")
                    page.wait_for_selector("body[data-ready='1']")
                    page.screenshot(path=str(args.screenshots / "status-page-hour.png"), full_page=True)
                    small_png(args.screenshots / "status-page-hour.png")
                    page.close()
            finally:
                hs.close()
            d = Path(tempfile.mkdtemp(prefix="gs-sp-", dir="/tmp"))
            port = free_port()
            daemon = Daemon(d, port, data_s=600.0)
            try:
                time.sleep(3.0)
                daemon_ms = [load_ms(browser, port) for _ in range(args.loads)]
                if args.screenshots is not None:
                    page = browser.new_page(viewport={"width": 1000, "height": 1100})
                    page.goto(f"http://127.0.0.1:{port}/")
                    page.wait_for_selector("body[data-ready='1']")
                    time.sleep(1.5)
                    page.screenshot(path=str(args.screenshots / "status-page.png"), full_page=True)
                    small_png(args.screenshots / "status-page.png")
                    page.close()
            finally:
                daemon.close()
                shutil.rmtree(d, ignore_errors=True)
            # ---- CPU: alternate page off / page on with the tabs polling
            off, on, rps = [], [], []
            for _ in range(args.runs):
                off.append(cpu_run(None, args.seconds, 0)[0])
                pct, r = cpu_run(browser, args.seconds, args.tabs)
                on.append(pct)
                rps.append(r)
        finally:
            browser.close()

    alone0, alone5 = [], []
    for _ in range(args.runs):
        alone0.append(server_cpu(args.seconds, 0))
        alone5.append(server_cpu(args.seconds, args.tabs))

    if args.screenshots_only:
        print(f"wrote {args.screenshots}/status-page.png and status-page-hour.png")
        return 0

    def ms(xs: list[float]) -> str:
        return f"{statistics.median(xs):.0f} (min {min(xs):.0f}, max {max(xs):.0f})"

    print(f"load average at the end: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores (shared)")
    print()
    print("| page load, navigation start to first data drawn | ms |")
    print("|---|---|")
    print(f"| real daemon, warm browser, median of {args.loads} | {ms(daemon_ms)} |")
    print(
        f"| a full hour of history ({hour_bytes / 1000:.0f} kB), warm browser, "
        f"median of {args.loads} | {ms(hour_ms)} |"
    )
    print(f"| the browser's first tab (renderer cold), full hour | {cold_ms:.0f} |")
    print()
    print(
        f"| daemon CPU, % of a core, median of {args.runs} x {args.seconds:g} s "
        f"| off | {args.tabs} tabs | difference |"
    )
    print("|---|---|---|---|")
    print(
        f"| FOG100 at 100 Hz, aligned | {statistics.median(off):.2f} | {statistics.median(on):.2f} "
        f"| {statistics.median(on) - statistics.median(off):+.2f} |"
    )
    print(
        f"| the server's loop thread alone, synthetic snapshot | {statistics.median(alone0):.2f} "
        f"| {statistics.median(alone5):.2f} | {statistics.median(alone5) - statistics.median(alone0):+.2f} |"
    )
    print()
    print(f"runs off: {', '.join(f'{x:.2f}' for x in off)}")
    print(f"runs on:  {', '.join(f'{x:.2f}' for x in on)}; requests/s {', '.join(f'{x:.1f}' for x in rps)}")
    print(f"server alone, 0 / {args.tabs} clients: {', '.join(f'{x:.2f}' for x in alone0)} / ")
    print(f"  {', '.join(f'{x:.2f}' for x in alone5)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
