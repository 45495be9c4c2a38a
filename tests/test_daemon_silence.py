"""Truthful status during an input silence: the status socket, sd_notify STATUS= and the
outputs (NMEA 2000 127250, NMEA 0183 THS) withdraw the heading together (INPUT_SILENT_S, the publishers' own
staleness limit), the state says since when; after INPUT_SILENCE_RESTART_S the alignment
restarts; data again brings the heading back."""

from __future__ import annotations

import os
import select
import threading
import time
import uuid

import pytest

pytest.importorskip("nmea2000.decoder")

from gyroservice.config import load_config
from gyroservice.daemon.input import INPUT_SILENCE_RESTART_S, INPUT_SILENT_S
from gyroservice.daemon.status import query_status
from tests.helpers.daemon_proc import FogFeeder, Notifications, fog_config, wait_status
from tests.helpers.harness import DaemonThread, HeadingListener, PtyLink


class ThsReader:
    """(monotonic s, 'A'|'V') of every THS sentence the daemon writes into a pty."""

    def __init__(self, link: PtyLink) -> None:
        self.link, self.ths, self._buf = link, [], b""
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            r, _, _ = select.select([self.link.master], [], [], 0.05)
            if not r:
                continue
            try:
                self._buf += os.read(self.link.master, 4096)
            except OSError:
                return
            *lines, self._buf = self._buf.split(b"\r\n")
            for ln in lines:
                if ln[3:6] == b"THS":
                    self.ths.append((time.monotonic(), ln.split(b",")[2][:1].decode()))

    def close(self) -> None:
        self._stop.set()
        self._t.join(1.0)


def test_silence_withdraws_the_heading_from_status_notify_and_outputs(short_dir, monkeypatch):
    notes = Notifications(short_dir / "notify.sock")
    monkeypatch.setenv("NOTIFY_SOCKET", notes.path)
    link = PtyLink(str(short_dir / "tty"))
    out0183 = PtyLink(str(short_dir / "tty0183"))
    reader = ThsReader(out0183)
    channel = f"si-{uuid.uuid4().hex[:8]}"
    extra = f'[output.nmea0183]\nenabled = true\nurl = "{out0183.path}"\nbaudrate = 38400\nrate_hz = 5\n'
    cfg = load_config(fog_config(short_dir, link.path, channel=channel, duration_s=5.0, extra=extra))
    sock = str(cfg.status.socket)
    listener = HeadingListener(channel)
    daemon = DaemonThread(cfg)
    feeder = FogFeeder(link)
    try:
        st = wait_status(sock, lambda s: s["state"] == "ALIGNED")
        assert st["heading_deg"] is not None and st["input_silent_s"] is None
        assert listener.wait_heading(timeout_s=5.0) is not None
        time.sleep(0.5)
        feeder.halt()
        t_stop = time.monotonic()
        # poll the status through the socket across the silence
        seen = []
        while time.monotonic() < t_stop + INPUT_SILENCE_RESTART_S + 0.5:
            seen.append((time.monotonic(), query_status(sock)))
            time.sleep(0.02)
        silent = [(t, s) for t, s in seen if s["input_silent_s"] is not None]
        assert silent, seen[-1]
        t_silent = silent[0][0]
        assert INPUT_SILENT_S - 0.1 <= t_silent - t_stop <= INPUT_SILENT_S + 0.6, t_silent - t_stop
        # from the moment the silence shows, no heading in the status, and the reason says why
        for t, s in seen:
            if t >= t_silent:
                assert s["input_silent_s"] is not None and s["heading_deg"] is None, s
                assert s["state_reason"].startswith("input silent since "), s
        # 127250 still goes out, heading "not available" (0xFFFF), from the same moment (one
        # fix period of slack: the listener's clock is not the daemon's)
        heads = list(listener.headings)
        after = [h for t, h in heads if t > t_silent + 0.15]
        assert len(after) >= 5 and all(h is None for h in after), after
        before = [h for t, h in heads if t_stop - 0.5 < t < t_silent - 0.15]
        assert before and all(h is not None for h in before), before
        # NMEA 0183: THS status V (no heading) from the same moment, A before (one 5 Hz period of slack)
        ths = list(reader.ths)
        assert [a for t, a in ths if t > t_silent + 0.25] and all(
            a == "V" for t, a in ths if t > t_silent + 0.25
        ), ths
        before_ths = [a for t, a in ths if t_stop - 0.5 < t < t_silent - 0.25]
        assert before_ths and all(a == "A" for a in before_ths), ths
        # after INPUT_SILENCE_RESTART_S: the alignment restarted, the reason kept
        last = seen[-1][1]
        assert (
            last["state"] == "WAITING_STATIONARY" and "input silent since" in last["last_restart_reason"]
        ), last
        # sd_notify STATUS= said so, and no "aligned: heading" after it
        status_lines = [(t, m) for t, m in list(notes.messages) if "STATUS=" in m and t > t_stop]
        i = next(
            k for k, (_, m) in enumerate(status_lines) if "input silent since" in m and "no heading" in m
        )
        assert not any("aligned: heading" in m for _, m in status_lines[i:]), status_lines
        # data again: the silence ends, a new alignment brings the heading back
        feeder = FogFeeder(link, seed=2)
        t_back = time.monotonic()
        st = wait_status(sock, lambda s: s["state"] == "ALIGNED")
        assert st["input_silent_s"] is None and st["heading_deg"] is not None
        assert listener.wait_heading(timeout_s=5.0, after_s=t_back) is not None
    finally:
        feeder.halt()
        assert daemon.stop() == 0
        listener.close()
        reader.close()
        out0183.close()
        link.close()
        notes.close()
