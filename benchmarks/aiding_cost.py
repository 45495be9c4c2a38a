"""Cost of one aiding record, by stage (numbers for the aiding and perf docs).

    python -m benchmarks.aiding_cost [--reps 7] [--n 2000]

Prints CPU microseconds per record (median of ``--reps`` runs of ``--n`` records each, with
the spread; the process's CPU time, so other jobs on a shared machine count less) for:

- ``dropped``: a 129026 frame the rate limit drops (``AidingFeed.frame``: the stamp, the
  limiter's dict lookup and time compare); not measured on a tree without the limit;
- ``decoded``: a 129026 frame admitted and decoded (cantools), handed to a pipeline that
  keeps nothing: the decoder's share;
- ``filter speed_course`` / ``filter position`` / ``filter water_speed``: one record
  applied by the navigator (``Navigator.aid`` at the current epoch: the measurement, the
  gate, the update, the feedback), on a navigator aligned on a still KVH 1750-class base;
  ``... 0.3 s old`` (each kind): one stamped before the epoch (a record from the queue,
  met with the state at its own time from the mechanisation's ring);
- ``pipeline 129026``: a frame through the whole live path (stamp, limit, decode,
  ``Pipeline.aid``, the navigator) at 250 Hz against the IMU data (what the flood costs per
  arrival once the limit drops most of them).

For an A/B against another tree, run it from a copy of that tree (``python -m`` puts the
current directory first, so its ``gyroservice`` is the one imported; the limiter's row is
left out where there is none), alternating the two. The machine is usually shared: read
the spread.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable

from gyroservice.aiding import inputs
from gyroservice.aiding.records import Position, SpeedCourse, WaterSpeed
from gyroservice.config import load_config
from gyroservice.daemon.service import GyroService
from gyroservice.earth import Site
from gyroservice.sim import ImuErrors, Pose, simulate_static
from tests.helpers.aiding import FakePipe
from tests.helpers.harness import write_config
from tests.test_e2e_nav_pty import cog_sog_frame

SITE = Site.from_deg(45.0, 7.0, 100.0)
RATE_HZ = 200.0


class _Sink(FakePipe):
    def aid(self, record) -> None:  # keeps nothing
        pass


def _time(fn: Callable[[int], None], n: int, reps: int) -> tuple[float, float, float]:
    """(median, min, max) CPU microseconds of this process per call of ``fn(i)`` over
    ``reps`` runs of ``n`` (CPU time, not wall: on a shared machine the wall time of a
    run is mostly other jobs' time slices)."""
    per = []
    for _ in range(reps):
        t0 = time.process_time()
        for i in range(n):
            fn(i)
        per.append((time.process_time() - t0) / n * 1e6)
    return statistics.median(per), min(per), max(per)


def aligned_service(aiding: bool = True) -> GyroService:
    d = tempfile.mkdtemp(prefix="gsaidcost-")
    extra = '[input.kvh1750]\nformat = "A"\n' + ("[aiding.nmea2000]\nenabled = true\n" if aiding else "")
    cfg = load_config(
        write_config(
            d,
            driver="kvh1750",
            url="/nonexistent",
            rate_hz=RATE_HZ,
            channel="aidcost",
            duration_s=5.0,
            sensor="kvh1750",
            n2k_enabled=False,
            level="WARNING",
            extra=extra,
        )
    )
    svc = GyroService(cfg, status_socket=False, install_signals=False)
    svc.build_outputs()
    pose = Pose(SITE, 0.0, 0.0, 1.0)
    errors = ImuErrors.from_profile(cfg.sensor_profile, None)
    for b in simulate_static(pose, errors, RATE_HZ, 8.0, block_s=0.5):
        svc.pipeline.process(b)
    if svc.pipeline.nav is None:
        raise SystemExit("not navigating after the alignment")
    return svc


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--n", type=int, default=2000, help="records per run")
    a = ap.parse_args(argv)
    rows: list[tuple[str, tuple[float, float, float], str]] = []
    msgs = [cog_sog_frame(0.0, 0.0, i) for i in range(256)]

    # -- the feed alone (a pipeline that keeps nothing)
    sink = _Sink(1.0)
    feed = inputs.AidingFeed(lambda: sink)

    def one(src: inputs.AidingSource, i: int, dt_s: float) -> None:
        feed.frame(src, msgs[i & 255], "can0", t_s=1.0 + i * dt_s)

    if hasattr(inputs, "RateLimiter"):
        src = inputs.n2k_source(max_rate_hz=10.0)
        for i in range(4):
            feed.frame(src, msgs[i], "can0", t_s=1.0)  # the bucket is empty now: all later ones drop
        rows.append(("dropped", _time(lambda i: one(src, i, 0.0), a.n, a.reps), ""))
        src = inputs.AidingSource("nmea2000", inputs.N2kAidingDecoder(), inputs.RateLimiter(1e12))
    else:
        src = inputs.n2k_source()
    rows.append(("decoded", _time(lambda i: one(src, i, 1.0), a.n, a.reps), ""))

    # -- the navigator's update per kind
    svc = aligned_service()
    nav = svc.pipeline.nav.nav
    m = nav.mech
    lat, lon = SITE.latitude_rad, SITE.longitude_rad

    def kind_cost(kind: str, make: Callable[[float], object], age_s: float = 0.0) -> None:
        c0 = dict(nav.counters[kind].as_dict())
        t = m.t_epoch_s - age_s
        res = _time(lambda i: nav.aid(make(t)), a.n, a.reps)
        c1 = nav.counters[kind].as_dict()
        used = c1["used"] - c0["used"]
        name = f"filter {kind}" + (f" {age_s:g} s old" if age_s else "")
        rows.append((name, res, f"{used:.0f} of {c1['received'] - c0['received']:.0f} used"))
        if used == 0:
            raise SystemExit(f"{name}: no record used (the row would time a rejection)")

    kind_cost("speed_course", lambda t: SpeedCourse(t, 0.0, 0.0, "bench"))
    kind_cost("position", lambda t: Position(t, lat, lon, None, 5.0, "bench"))
    kind_cost("water_speed", lambda t: WaterSpeed(t, 0.0, "bench"))
    # a record from the queue (applied after the window that passed its time): met with the
    # state at its own time from the mechanisation's ring
    kind_cost("speed_course", lambda t: SpeedCourse(t, 0.0, 0.0, "bench"), age_s=0.3)
    kind_cost("position", lambda t: Position(t, lat, lon, None, 5.0, "bench"), age_s=0.3)
    kind_cost("water_speed", lambda t: WaterSpeed(t, 0.0, "bench"), age_s=0.3)

    # -- the whole live path: 250 Hz of 129026 against the IMU data, per arrival
    per, used = [], 0
    for r in range(a.reps):
        svc = aligned_service()
        pfeed = inputs.AidingFeed(lambda svc=svc: svc.pipeline)
        psrc = svc.aiding.sources["nmea2000"]
        blocks = list(
            simulate_static(
                Pose(SITE, 0.0, 0.0, 1.0),
                ImuErrors.from_profile(svc.cfg.sensor_profile, None),
                RATE_HZ,
                10.0,
                block_s=0.02,
                t0_s=8.0,
                seed=r + 5,
            )
        )
        spent, k = 0.0, 0
        for b in blocks:
            svc.pipeline.process(b)
            t0 = time.process_time()
            for _ in range(5):
                pfeed.frame(psrc, msgs[k & 255], "can0")
                k += 1
            spent += time.process_time() - t0
        per.append(spent / k * 1e6)
        used = svc.pipeline.nav.counters()["speed_course"]["used"]
    rows.append(("pipeline 129026", (statistics.median(per), min(per), max(per)), f"last run: {used} used"))

    print(f"aiding cost, CPU us per record (median of {a.reps} x {a.n}; min..max); numpy {_np_version()}")
    for name, (med, lo, hi), note in rows:
        print(f"  {name:28s} {med:8.1f}   ({lo:.1f}..{hi:.1f})  {note}")
    return 0


def _np_version() -> str:
    import numpy as np

    return str(np.__version__)


if __name__ == "__main__":
    raise SystemExit(main())
