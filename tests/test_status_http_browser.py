"""The status page in a real headless browser (Playwright driving Debian's Chromium): the
heading text and the compass card's rotation read from the rendered page, once on a fake
snapshot source (every field known, heave shown only when present) and once through a real
daemon replaying simulated FOG100 data (the page against the status socket); a screenshot
of each. Skips where Chromium or playwright is missing; fails there when CI=true (the
Makefile's system-deps installs chromium, the test extra playwright)."""

from __future__ import annotations

import math
import os
import re
import shutil
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.helpers.daemon_cycle import missing_tool
from tests.helpers.daemon_proc import DaemonProc, FogFeeder, fog_config, wait_status
from tests.helpers.harness import PtyLink
from tests.helpers.status_page import ServerThread

CHROMIUM = os.environ.get("GYRO_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
#: s from navigation to the first data drawn, in any one load here: a gross-regression guard.
#: The 1 s target is for the median of warm loads, measured by benchmarks/status_page.py (a
#: browser's first page, its renderer cold, on a shared 2-core machine under load takes ~1.5 s)
LOAD_BUDGET_S = 3.0


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        missing_tool("playwright is not installed (pip install '.[test]')")
    if not Path(CHROMIUM).exists():
        missing_tool(f"chromium is not installed ({CHROMIUM}; apt-get install chromium)")
    with sync_playwright() as p:
        # --no-sandbox: Chromium's sandbox refuses to run as root (CI containers)
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:
            yield b
        finally:
            b.close()


def open_page(browser: Any, port: int) -> tuple[Any, list[str]]:
    """The page at ``port`` once it has drawn its first data; the browser's errors."""
    page = browser.new_page(viewport={"width": 1000, "height": 1100})
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.goto(f"http://127.0.0.1:{port}/")
    # generous: a bound for a loaded CI machine (two suites side by side), not a speed claim
    page.wait_for_selector("body[data-ready='1']", timeout=30_000)
    return page, errors


def wait_until(page: Any, what: str, pred: Any, timeout_s: float = 30.0) -> None:
    """Poll ``pred(page)`` from here (the page's policy forbids the eval that
    ``page.wait_for_function`` uses, which is the point of the policy)."""
    end = time.monotonic() + timeout_s
    while not pred(page):
        if time.monotonic() > end:
            raise AssertionError(f"the page did not show {what} within {timeout_s} s")
        time.sleep(0.1)


def card_rotation_deg(page: Any) -> float:
    m = re.fullmatch(r"rotate\((-?[\d.]+) 110 110\)", page.get_attribute("#card", "transform") or "")
    assert m is not None, page.get_attribute("#card", "transform")
    return float(m.group(1))


def top_label(page: Any) -> str:
    """The card label nearest the lubber line, as the browser lays it out (its bounding box,
    not the transform the page wrote)."""
    return page.evaluate(
        """() => {
        const lub = document.querySelector('.lubber').getBoundingClientRect();
        const cx = lub.x + lub.width / 2, cy = lub.y + lub.height;
        let best = null, bestD = 1e9;
        for (const t of document.querySelectorAll('#card text')) {
          const b = t.getBoundingClientRect();
          const d = Math.hypot(b.x + b.width / 2 - cx, b.y + b.height / 2 - cy);
          if (d < bestD) { bestD = d; best = t.textContent; }
        }
        return best;
    }"""
    )


def snapshot(heading_deg: float, **extra: Any) -> dict[str, Any]:
    return {
        "state": "ALIGNED",
        "state_reason": "aligned",
        "heading_deg": heading_deg,
        "heading_sigma_deg": 0.123,
        "roll_deg": 2.5,
        "pitch_deg": -1.25,
        "rate_of_turn_dps": 0.0,
        "ths_mode": "E",
        "ths_mode_reason": "sigma above the limit",
        "base_motion": "swaying",
        "method_used": "sway",
        "connected": True,
        "input_rate_hz": 100.0,
        "samples": 5000,
        "uptime_s": 50.0,
        "aiding": {
            "enabled": True,
            "lost": False,
            "records": {"sog_cog": {"received": 7, "used": 6, "rejected": 1, "dropped_rate": 0}},
        },
        **extra,
    }


@pytest.mark.parametrize(("heading_deg", "label"), [(271.5, "W"), (2.0, "N"), (88.0, "E"), (118.0, "12")])
def test_page_shows_the_snapshot_and_turns_the_card(browser, tmp_path, heading_deg, label):
    s = ServerThread(lambda: snapshot(heading_deg))
    try:
        t0 = time.monotonic()
        page, errors = open_page(browser, s.port)
        wall_s = time.monotonic() - t0
        try:
            assert page.text_content("#heading") == f"{heading_deg:.2f}"
            assert page.text_content("#heading_sigma") == "0.123"
            assert page.text_content("#roll") == "2.50" and page.text_content("#pitch") == "-1.25"
            assert page.text_content("#integrity") == "estimated"
            assert page.text_content("#base_motion") == "swaying"
            assert page.text_content("#state") == "ALIGNED"
            # the card turns under the fixed lubber line: the heading's label comes to the top
            assert card_rotation_deg(page) == pytest.approx(-heading_deg, abs=0.01)
            assert top_label(page) == label
            # the aiding counters, one row per record source
            cells = page.locator("#aiding tbody td").all_text_contents()
            assert cells == ["sog_cog", "7", "6", "1", "0"]
            assert page.is_hidden("#heave-rows")  # no heave in this snapshot: no heave row
            ready_ms = float(page.get_attribute("body", "data-ready-ms") or "nan")
            assert ready_ms <= LOAD_BUDGET_S * 1000, f"first data drawn after {ready_ms:.0f} ms"
            shot = tmp_path / "status-page.png"
            page.screenshot(path=str(shot), full_page=True)
            assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 10_000
            assert errors == []
        finally:
            page.close()
    finally:
        s.close()
    assert wall_s < 10.0


def test_heave_rows_appear_only_when_the_snapshot_has_them(browser):
    s = ServerThread(lambda: snapshot(45.0, heave_m=0.125, heave_rate_mps=-0.25))
    try:
        page, errors = open_page(browser, s.port)
        try:
            assert page.is_visible("#heave-rows")
            rows = page.text_content("#heave-rows")
            assert "heave" in rows and "0.125 m" in rows and "-0.250 m/s" in rows
            assert errors == []
        finally:
            page.close()
    finally:
        s.close()


def test_alerts_listed_when_raised_and_hidden_when_the_status_has_none(browser):
    alerts = [
        {"id": 1, "name": "heading lost", "state": "normal", "since_s": None, "reason": None},
        {
            "id": 2,
            "name": "heading degraded",
            "state": "active_unacknowledged",
            "since_s": 12.0,
            "reason": "sigma 0.8 deg above 0.5 deg",
        },
        {
            "id": 3,
            "name": "aiding lost",
            "state": "rectified_unacknowledged",
            "since_s": 3.0,
            "reason": "back",
        },
    ]
    s = ServerThread(lambda: snapshot(45.0, alerts=alerts))
    try:
        page, errors = open_page(browser, s.port)
        try:
            assert page.is_visible("#alerts-section")
            assert page.text_content("#alerts_state") == "1 active"
            rows = [r.split("\t") for r in page.locator("#alerts tbody tr").all_inner_texts()]
            assert [r[:3] for r in rows] == [
                ["2", "heading degraded", "active unacknowledged"],
                ["3", "aiding lost", "rectified unacknowledged"],
            ]  # the normal one is not listed
            assert errors == []
        finally:
            page.close()
    finally:
        s.close()
    s = ServerThread(lambda: snapshot(45.0))  # a status without alerts: no section
    try:
        page, _ = open_page(browser, s.port)
        try:
            assert page.is_hidden("#alerts-section")
        finally:
            page.close()
    finally:
        s.close()


def test_page_follows_a_changing_heading_and_draws_the_history(browser):
    state = {"heading_deg": 10.0}
    s = ServerThread(lambda: snapshot(state["heading_deg"]))
    try:
        page, errors = open_page(browser, s.port)
        try:
            state["heading_deg"] = 185.0
            wait_until(page, "the new heading", lambda p: p.text_content("#heading") == "185.00")
            assert card_rotation_deg(page) == pytest.approx(-185.0, abs=0.01)
            assert top_label(page) == "S"
            wait_until(page, "a heading trace", lambda p: p.locator("#plot-heading path.trace").count() == 1)
            assert page.locator("#plot-sigma path.trace").count() == 1
            assert errors == []
        finally:
            page.close()
    finally:
        s.close()


def test_page_says_so_when_the_daemon_goes_away(browser):
    s = ServerThread(lambda: snapshot(45.0))
    page, _ = open_page(browser, s.port)
    try:
        s.close()
        wait_until(page, "the lost daemon", lambda p: "no answer" in p.text_content("#link"))
    finally:
        page.close()


def test_page_through_a_real_daemon_replaying_fog100(browser, short_dir, tmp_path):
    """The daemon on simulated FOG100 frames over a pty: the page's heading and card against
    the status socket's heading, once the daemon has aligned."""
    import socket

    with socket.socket() as probe:  # a free port (released for the daemon to bind)
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    link = PtyLink(str(short_dir / "tty"))
    cfg = fog_config(short_dir, link.path, channel=f"sp-{uuid.uuid4().hex[:8]}")
    cfg.write_text(cfg.read_text() + f'\n[status.http]\nlisten = "127.0.0.1:{port}"\n')
    sock = short_dir / "status.sock"
    daemon = DaemonProc(cfg, short_dir)
    feeder = None
    try:
        wait_status(sock, lambda st: True, proc=daemon)
        feeder = FogFeeder(link, speed=2.0, duration_s=120.0)
        st = wait_status(sock, lambda st: st["heading_deg"] is not None, timeout_s=60, proc=daemon)
        page, errors = open_page(browser, port)
        try:
            wait_until(page, "a heading", lambda p: p.text_content("#heading") != "---")
            shown = float(page.text_content("#heading"))
            st = wait_status(sock, lambda st: st["heading_deg"] is not None, proc=daemon)
            # still unit: the heading moves by its noise between the two reads (a second apart)
            assert abs((shown - st["heading_deg"] + 180) % 360 - 180) < max(0.5, 3 * st["heading_sigma_deg"])
            assert card_rotation_deg(page) == pytest.approx(-shown, abs=0.01)
            # the simulated unit points at yaw 1 rad (FogFeeder): the card's top label is 60
            assert math.degrees(1.0) == pytest.approx(shown, abs=5.0)
            assert top_label(page) == "6"
            assert page.text_content("#state") == st["state"]
            shot = tmp_path / "status-page-daemon.png"
            page.screenshot(path=str(shot), full_page=True)
            assert shot.stat().st_size > 10_000
            assert errors == []
        finally:
            page.close()
        daemon.proc.terminate()
        assert daemon.wait(10.0) == 0
    finally:
        if feeder is not None:
            feeder.halt()
        daemon.close()
        link.close()
