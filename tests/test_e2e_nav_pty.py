"""End to end under way (R-NAV): a ship's run made by PyPI ``python-ins``
(tests/helpers/voyage.py: still at the quay, then 5 m/s with turns of +90 and -60 deg) ->
KVH 1750 frames at 1 kHz -> pty -> GyroService (navigation mode) -> CAN (python-can
virtual), with 129026 COG/SOG aiding frames sent on the same bus -> the independent
``nmea2000`` decoder (canboat's).

The sender writes the capture in lockstep with the daemon (1 s of data, then it waits
until the daemon has counted it) and after each second sends the truth's SOG/COG (the
daemon stamps it with its latest sample) and asks for 127250 with an ISO Request, so each
decoded heading is known to be the heading after that sample. Every heading is within 3
of the sigma the daemon reports (status) of the truth, plus the wire's resolution, through
the turns; and no 127250 after the first valid one is "not available".
"""

from __future__ import annotations

import math
import time
import uuid

import numpy as np
import pytest

pytest.importorskip("nmea2000.decoder")

from gyroservice.config import load_config
from gyroservice.config.profiles import save_sensor_profile
from gyroservice.drivers import make_driver
from gyroservice.samples import ImuBlock
from tests.helpers.harness import DaemonThread, PtyLink, write_config
from tests.helpers.voyage import draw_errors, fog_class_profile, noisy_blocks, ship_truth
from tests.test_e2e_sway_pty import Listener, _feed_to

RATE = 1000.0
FRAME = 36  # KVH 1750 Format A
T_END = 130.0
ALIGN_S = 30.0
TURNS = ((90.0, 60.0), (-60.0, 100.0))  # (deg, start s), 6 deg/s peak: 30 s and 20 s
LSB_RAD = 1e-4


def cog_sog_frame(cog_rad: float, sog_mps: float, sid: int):
    """129026 COG & SOG rapid update, true reference, from source 0x23 (canboat's layout:
    SID, reference 2 bits + 6 reserved, COG uint16 1e-4 rad, SOG uint16 0.01 m/s, 2 reserved)."""
    import can

    cog = int(round((cog_rad % (2 * math.pi)) / 1e-4))
    sog = int(round(sog_mps / 0.01))
    data = bytes([sid & 0xFF, 0xFC]) + cog.to_bytes(2, "little") + sog.to_bytes(2, "little") + b"\xff\xff"
    return can.Message(arbitration_id=(2 << 26) | (129026 << 8) | 0x23, data=data, is_extended_id=True)


def nav_rig(
    d,
    *,
    interface: str = "virtual",
    channel: str | None = None,
    t_end_s: float = T_END,
    truth=None,
    start: int = 0,
    stop: int | None = None,
    extra: str = "",
    seed: int = 5,
    align_s: float = ALIGN_S,
):
    """Context: (truth, frames, pty, listener, daemon) for a run of ``t_end_s`` on
    ``interface`` / ``channel`` (default: a fresh python-can virtual bus). ``truth``: another
    ship (default: this module's), its samples ``start`` to ``stop`` sent; ``extra``: more
    config; ``seed``: the unit's errors and noise; ``align_s``: ``[alignment] duration_s``."""
    import contextlib

    @contextlib.contextmanager
    def rig():
        tr = (
            truth
            if truth is not None
            else ship_truth(
                RATE,
                t_end_s,
                start_s=40.0,
                speed_up_s=15.0,
                turns=TURNS,
                turn_rate_dps=6.0,
                roll_deg=0.0,
                pitch_deg=0.0,
            )
        )
        prof = fog_class_profile(RATE)
        save_sensor_profile(prof, d / "fogclass.toml")
        errors = draw_errors(prof, np.random.default_rng(seed))
        b = ImuBlock.concat(list(noisy_blocks(tr, errors, seed, block_s=5.0, start=start, stop=stop)))
        data = make_driver("kvh1750", RATE, {}).encode(b)
        link = PtyLink(str(d / "ttyKVH"))
        ch = channel or f"e2e-nav-{uuid.uuid4().hex[:8]}"
        cfg_extra = (
            '[input.kvh1750]\nformat = "A"\n\n[aiding]\nlost_after_s = 5.0\n[aiding.nmea2000]\nenabled '
            "= true\n" + extra
        )
        cfg_path = write_config(
            d,
            driver="kvh1750",
            url=link.path,
            rate_hz=RATE,
            channel=ch,
            duration_s=align_s,
            sensor=str(d / "fogclass.toml"),
            level="WARNING",
            extra=cfg_extra,
        )
        cfg_path.write_text(
            cfg_path.read_text()
            .replace("longitude_deg = 7.0", "longitude_deg = 10.0")
            .replace("height_m = 100.0", "height_m = 0.0")
            .replace('interface = "virtual"', f'interface = "{interface}"')
        )
        cfg = load_config(cfg_path)
        listener = Listener(ch, interface)
        daemon = DaemonThread(cfg)
        try:
            end = time.monotonic() + 10.0
            while not daemon.service.status_dict()["connected"] and time.monotonic() < end:
                time.sleep(0.02)
            assert daemon.service.status_dict()["connected"], "the daemon never opened the pty"
            yield tr, data, link, listener, daemon
        finally:
            assert daemon.stop() == 0
            listener.close()
            link.close()

    return rig()


def run_under_way(tr, data, link, listener, daemon, t_end_s: float = T_END):
    """Feed, aid and check (the module docstring)."""
    sent, rows, states = 0, [], set()
    for sec in range(1, int(t_end_s)):
        n = int(round(sec * RATE))
        sent = _feed_to(link, daemon, data, sent, n)
        if sec > ALIGN_S:  # the aid of this second (stamped by the daemon with sample n)
            v = tr.v_ned_mps[n]
            listener.bus.send(cog_sog_frame(math.atan2(v[1], v[0]), math.hypot(v[0], v[1]), sec))
        time.sleep(0.02)
        st = daemon.service.status_dict()
        states.add(st["state"])
        if st["heading_sigma_deg"] is None:
            continue
        hdg = listener.request(127250)["heading"]
        rows.append((n, hdg, math.radians(st["heading_sigma_deg"]), st["state"]))
    st = daemon.service.status_dict()
    # every heading from the first one on, the periodic ones included: never "not available"
    headings = [f["heading"] for _, p, f in listener.got if p == 127250]
    first = next(i for i, h in enumerate(headings) if h is not None)
    assert all(h is not None for h in headings[first:]), "127250 not available after the first heading"
    assert len(headings) - first >= len(rows)  # the requested ones and the periodic ones (10 Hz, wall clock)
    assert rows and rows[0][0] <= (ALIGN_S + 2) * RATE
    n = np.array([r[0] for r in rows])
    err = (np.array([r[1] for r in rows]) - tr.rph_rad[n, 2] + math.pi) % (2 * math.pi) - math.pi
    sig = np.array([r[2] for r in rows])
    print(
        "e2e nav: max |err|/sigma", (np.abs(err) / sig).max(), "max |err| deg", np.degrees(np.abs(err)).max()
    )
    assert np.all(np.abs(err) <= 3 * sig + LSB_RAD), (np.abs(err) / sig).max()
    in_turns = np.abs(tr.heading_rate_rad_s[n]) > math.radians(1.0)
    assert in_turns.sum() >= 15  # the turns were checked (36 checkpoints above 1 deg/s in 130 s, 22 in 95 s)
    assert {"ALIGNED", "NAVIGATING"} <= states and "MOTION" not in states and "DEGRADED" not in states, states
    sc = st["navigation"]["measurements"]["speed_course"]
    assert sc["used"] >= 0.9 * (t_end_s - ALIGN_S - 2) and sc["rejected"] <= 2, sc
    assert st["aiding"]["pipeline_received"]["n2k:129026"] >= t_end_s - ALIGN_S - 2
    assert st["navigation"]["speed_mps"] == pytest.approx(5.0, abs=0.2)


def test_under_way_over_pty_with_cog_sog_aiding_on_the_bus(short_dir):
    with nav_rig(short_dir) as rig:
        run_under_way(*rig)
