"""Heave in the engine: a box mounted 3 / -2 / 10 deg off a rolling, pitching hull on a
random 5-20 s swell, the output reference point 5 m away (``[mounting]``), python-ins
truth (tests/helpers/heave_truth.py) through the pipeline as the daemon feeds it (0.1 s
reads) and as a replay does (one large block, ``process_stepped``): the snapshot's
motion is the reference point's heave within 5 cm or 5 % (RMS) once settled, and both
ways of feeding start and run the filter at the same samples."""

from __future__ import annotations

import numpy as np
import pytest

from gyroservice.config import load_config
from gyroservice.engine.options import EngineOptions
from gyroservice.engine.pipeline import Pipeline
from gyroservice.samples import ImuBlock
from tests.helpers.harness import write_config
from tests.helpers.heave_truth import ARM_V_M, hull, swell

RATE = 100.0
MOUNT_DEG = (3.0, -2.0, 10.0)
DURATION_S = 950.0
READ = 10  # samples a read: 0.1 s


def _config(d, heave: str = "[heave]\nenabled = true\n"):
    lever = ", ".join(str(c) for c in ARM_V_M)
    path = write_config(
        d,
        driver="csv",
        url=str(d / "x.csv"),
        transport="file",
        rate_hz=RATE,
        channel="vcan0",
        duration_s=60.0,
        n2k_enabled=False,
        level="WARNING",
        extra=(
            f"[mounting]\nroll_deg = {MOUNT_DEG[0]}\npitch_deg = {MOUNT_DEG[1]}\n"
            f"heading_deg = {MOUNT_DEG[2]}\nlever_arm_m = [{lever}]\n{heave}"
        ),
    )
    path.write_text(path.read_text().replace('method = "differential"', 'method = "auto"'))
    return load_config(path)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("heave_pipe")
    cfg = _config(d)
    rng = np.random.default_rng(5)
    t_grid = np.arange(int(DURATION_S * RATE) + 1) / RATE
    h = swell(rng, t_grid, 0.5, (5.0, 20.0))
    t, truth, g, a, _C = hull(
        DURATION_S,
        lambda tt: np.interp(tt, t_grid, h),
        seed=9,
        rate_hz=RATE,
        mount_deg=MOUNT_DEG,
        heading_deg=120.0,
        lat_deg=45.0,
        lon_deg=7.0,
        height_m=100.0,
    )
    block = ImuBlock.from_arrays(t, g, a)
    live = Pipeline(EngineOptions.from_config(cfg))
    got = []
    for k in range(0, len(block), READ):
        live.process(block.select(slice(k, k + READ)))
        got.append(live.snapshot.motion)
    replayed = Pipeline(EngineOptions.from_config(cfg))
    stepped: list = []
    replayed.process_stepped(block, READ, lambda _t, snap: stepped.append(snap.motion))
    return live, t, truth, got, stepped


def _rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


@pytest.mark.slow
def test_heave_at_the_reference_point_of_a_mounted_box_within_5_cm_or_5_percent(run):
    live, t, truth, got, _ = run
    assert live.heave is not None
    ends = np.arange(READ - 1, len(t), READ)
    settled = np.array([m is not None and m.settled for m in got])
    assert settled[-1] and not settled[: int(600 * RATE / READ)].any()  # minutes, as it says
    heave = np.array([m.heave_m for m, ok in zip(got, settled, strict=True) if ok])
    true = truth["heave_m"][ends][settled]
    assert len(heave) > 1000
    assert _rms(heave - true) < max(0.05, 0.05 * _rms(true)), (_rms(heave - true), _rms(true))
    st = live.heave_status()
    assert st is not None and st["settled"] and st["heave_m"] == pytest.approx(got[-1].heave_m, abs=5e-4)
    assert st["running_s"] > st["settle_s"] == pytest.approx(live.heave.settle_s, abs=0.05)


@pytest.mark.slow
def test_a_replays_large_block_gives_the_same_motion_as_the_daemons_reads(run):
    _, _t, _truth, got, stepped = run
    assert len(stepped) == len(got)
    started = [m is not None for m in got]
    assert started == [m is not None for m in stepped]  # the filter starts at the same sample
    assert any(started)
    pairs = [(a, b) for a, b in zip(got, stepped, strict=True) if a is not None and b is not None]
    diff = max(abs(a.heave_m - b.heave_m) for a, b in pairs)
    # the attitude carried by the engine's follower vs across one block, and the navigator's
    # velocity (the Coriolis term) taken once a block: a few mm/s here, at rest
    assert diff < 5e-3
    assert [a.settled for a, _ in pairs] == [b.settled for _, b in pairs]


def test_without_an_output_that_reads_it_the_filter_is_off(tmp_path):
    cfg = _config(tmp_path, heave="")
    pipe = Pipeline(EngineOptions.from_config(cfg))
    assert pipe.heave is None and pipe.snapshot.motion is None and pipe.heave_status() is None
