"""Hot start through the daemon (``gyroservice run`` as a process on a pty, FOG100 frames):
the first run writes the state file at stop, the second restores it at once (RESTORED, THS E)
and its alignment confirms it (ALIGNED, THS A); the status names the start."""

from __future__ import annotations

import json
import signal
import uuid

from gyroservice.state_file import state_path
from tests.helpers.daemon_proc import DaemonProc, FogFeeder, fog_config, wait_status
from tests.helpers.harness import PtyLink


def _run_until(cfg, d, link_path, seed, name, pred, then=None):
    link = PtyLink(link_path)
    p = DaemonProc(cfg, d, name=name)
    feeder = None
    try:
        wait_status(d / "status.sock", lambda s: True, proc=p)
        feeder = FogFeeder(link, seed=seed)
        first = wait_status(d / "status.sock", pred, timeout_s=60.0, proc=p)
        last = wait_status(d / "status.sock", then, timeout_s=60.0, proc=p) if then is not None else first
        p.proc.send_signal(signal.SIGTERM)
        assert p.wait(10.0) == 0, p.stderr
    finally:
        if feeder is not None:
            feeder.halt()
        p.close()
        link.close()
    return first, last, p.stderr


def test_daemon_writes_the_state_at_stop_and_restores_it_at_start(short_dir):
    state = short_dir / "state"
    state.mkdir()
    cfg = fog_config(
        short_dir,
        str(short_dir / "tty"),
        channel=f"hs-{uuid.uuid4().hex[:8]}",
        duration_s=5.0,
        extra=f'\n[state]\ndirectory = "{state}"\n',
    )
    first, _, _ = _run_until(
        cfg,
        short_dir,
        str(short_dir / "tty"),
        1,
        "n1",
        lambda s: s["state"] == "ALIGNED" and s["samples"] > 800,
    )
    assert first["start"] == "cold" and first["state_file"]["enabled"]
    saved = json.load(open(state_path(state)))
    assert saved["kind"] == "gyroservice-state" and saved["payload"]["wall_utc_s"] is not None

    restored, aligned, err = _run_until(
        cfg,
        short_dir,
        str(short_dir / "tty"),
        2,
        "n2",
        lambda s: s["state"] in ("RESTORED", "ALIGNED") and s["samples"] > 0,
        lambda s: s["state"] == "ALIGNED",
    )
    assert restored["state"] == "RESTORED", (restored, err)
    assert restored["start"] == "restored" and restored["first_heading_t_s"] <= 2.0
    assert restored["ths_mode"] == "E" and restored["heading_deg"] is not None
    assert aligned["ths_mode"] == "A" and aligned["hot_start"]["outcome"] == "confirmed"
    assert aligned["start"] == "restored"
