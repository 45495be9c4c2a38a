"""The published attitude follows the hull in a random sea with navigation off.

``sway`` solves for the attitude at its last sample, every 10 s; in between the daemon
carries that solution forward with the gyro (gyroservice.engine.follow), so heading, roll
and pitch follow the hull. ``auto`` answering with ``sway`` on a swaying base must be
carried the same way: held between its solves, the published heading swung with the hull's
yaw by up to 1.5 deg against a sigma of 0.25 deg.

Independent truth (PyPI ``python-ins``): a ship at rest in the open sea's narrow-band random
swell (tests/helpers/straight_leg.py, FOG class, low-passed and quantised sensor noise), and
the moored hull in a random swell of tests/helpers/bases.py. The pipeline is fed 0.1 s reads;
the published attitude (``Pipeline.snapshot``, what the outputs read) is compared with the
truth at the last sample read, as a rotation vector in NED.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from gyroservice.samples import ImuBlock

RATE_HZ = 100.0
READ_N = 10  # samples per read (0.1 s)


def _published_errors(
    d: Path,
    method: str,
    lat_deg: float,
    profile: str | None,
    align_s: float,
    blocks: Iterator[ImuBlock],
    C_bn: Callable[[int], np.ndarray],
) -> list[tuple[float, float, float, float, int]]:
    """Run the pipeline (``method``, navigation off, ``[alignment] duration_s = align_s``; the
    FOG class profile for ``profile=None``, else the named one) on ``blocks`` in reads of
    READ_N samples. Returns one row per read with a published heading: (data time s, heading
    error rad (down component of the NED rotation vector), heading sigma rad, roll rad, the
    number of solves so far)."""
    from gyroservice.attitude import attitude_error_ned, dcm_bn_from_euler
    from gyroservice.config.profiles import load_sensor_profile
    from gyroservice.engine.options import EngineOptions
    from gyroservice.engine.pipeline import Pipeline
    from tests.helpers import voyage as vy

    cfg = vy.daemon_config(d, lat_deg, align_s, RATE_HZ)
    prof = vy.fog_class_profile(RATE_HZ) if profile is None else load_sensor_profile(profile)
    opts = EngineOptions.from_config(cfg)  # method auto: its [alignment.auto] options
    if method != opts.method:
        opts = dataclasses.replace(opts, method=method, aligner_options=None)
    opts = dataclasses.replace(opts, profile=prof, navigation=False)
    pipe = Pipeline(opts)
    rows: list[tuple[float, float, float, float, int]] = []
    solves, last = 0, None
    for blk in blocks:
        for k in range(0, len(blk), READ_N):
            pipe.process(blk.select(slice(k, k + READ_N)))
            if not pipe.state.publishes_heading:
                continue
            assert pipe.nav is None
            if pipe.solution is not last:
                last, solves = pipe.solution, solves + 1
            p = pipe.snapshot
            assert p.roll_rad is not None and p.pitch_rad is not None and p.yaw_rad is not None
            assert p.sigma_rad is not None
            C_bn_published = dcm_bn_from_euler(p.roll_rad, p.pitch_rad, p.yaw_rad)
            err = attitude_error_ned(C_bn_published, C_bn(pipe.samples_in))
            rows.append((pipe.samples_in / RATE_HZ, float(err[2]), p.sigma_rad, p.roll_rad, solves))
    assert pipe.method_used == "sway"  # auto: its sway part answered on the swaying base
    return rows


def _swell_at_rest(d: Path, method: str):
    """The open sea's random swell at rest, 60 N, heading south, 120 s alignment, 200 s."""
    from tests.helpers import voyage as vy
    from tests.helpers.straight_leg import straight_leg

    truth = straight_leg(60.0, 180.0, 0.0, 1.0, duration_s=200.0)
    errors = vy.draw_errors(vy.fog_class_profile(RATE_HZ), np.random.default_rng(3))
    blocks = vy.noisy_blocks(truth, errors, 3, block_s=1.0, noise="lowpassed")
    return _published_errors(d, method, 60.0, None, 120.0, blocks, truth.C_bn)


def _moored_random(d: Path, method: str):
    """The moored hull in a narrow-band random swell (roll 5 deg / 10 s, pitch 3 / 7 s, yaw
    1 / 12 s, surge and heave), 45 N, fog100 sensor and profile, 120 s alignment, 200 s."""
    from tests.helpers import make_base

    t, g, a, truth = make_base("moored-random", duration_s=200.0, rate_hz=RATE_HZ, seed=1)
    blocks = iter([ImuBlock(t, g, a, np.ones(len(t), dtype=bool))])
    return _published_errors(d, method, 45.0, "fog100", 120.0, blocks, truth.C_bn)


SEAS = {"swell-at-rest": _swell_at_rest, "moored-random": _moored_random}


@pytest.mark.parametrize("sea", sorted(SEAS))
@pytest.mark.parametrize("method", ["auto", "sway"])
def test_the_published_heading_stays_within_three_sigma_between_solves(tmp_path, method, sea):
    """After the first solve, at every read, the published heading's error is within 3 of
    its sigma; the published roll follows the swell (degrees) between solves, so the
    attitude is carried, not held. Held (as ``auto`` was), the heading error swung with the
    hull's yaw to 8 sigma. Between two solves the error may change only by what the gyro's
    errors add over 10 s (FOG class: ~1e-4 deg), not by the yaw swell (a degree)."""
    rows = SEAS[sea](tmp_path, method)
    t_s, err_rad, sigma_rad, roll_rad, solve = (np.array(c) for c in zip(*rows, strict=True))
    assert solve[-1] >= 6 and len(rows) > 700  # 120 s to 200 s: a solve every 10 s
    ratio = np.abs(err_rad) / sigma_rad
    worst = int(np.argmax(ratio))
    assert ratio[worst] <= 3.0, (
        f"{method} on {sea}: heading error {math.degrees(err_rad[worst]):.3f} deg at t={t_s[worst]:.1f} s, "
        f"sigma {math.degrees(sigma_rad[worst]):.3f} deg"
    )
    swing_rad = max(np.ptp(err_rad[solve == s]) for s in np.unique(solve))
    assert swing_rad < math.radians(0.02), f"{method} on {sea}: swings {math.degrees(swing_rad):.3f} deg"
    assert np.ptp(roll_rad[t_s < t_s[0] + 9.5]) > math.radians(1.0)  # the roll moves before the next solve


def test_replay_steps_publish_what_the_reads_publish_for_auto_in_a_random_sea(tmp_path):
    """Replay's ``process_stepped`` (large chunks, a snapshot per 0.1 s step) gives, step for
    step, the attitude the daemon's 0.1 s reads publish, now that ``auto``'s sway solutions
    are followed too (the follower cuts its increments on global sample counts)."""
    from gyroservice.engine.options import EngineOptions
    from gyroservice.engine.pipeline import Pipeline
    from tests.helpers import voyage as vy
    from tests.helpers.straight_leg import straight_leg

    truth = straight_leg(60.0, 180.0, 0.0, 1.0, duration_s=200.0)
    errors = vy.draw_errors(vy.fog_class_profile(RATE_HZ), np.random.default_rng(3))
    whole = ImuBlock.concat(list(vy.noisy_blocks(truth, errors, 3, block_s=50.0, noise="lowpassed")))
    opts = dataclasses.replace(
        EngineOptions.from_config(vy.daemon_config(tmp_path, 60.0, 120.0, RATE_HZ)),
        profile=vy.fog_class_profile(RATE_HZ),
        navigation=False,
    )

    def angles(p):
        return (p.state, p.heading_rad, p.roll_rad, p.pitch_rad, p.sigma_rad)

    reads, stepped = Pipeline(opts), Pipeline(opts)
    want = []
    for k in range(0, len(whole), READ_N):
        reads.process(whole.select(slice(k, k + READ_N)))
        want.append(angles(reads.snapshot))
    got: list[tuple] = []
    chunk = 1230  # steps are cut at chunk ends too: a multiple of the step, not of the window
    for k in range(0, len(whole), chunk):
        piece = whole.select(slice(k, k + chunk))
        stepped.process_stepped(piece, READ_N, lambda _t, p: got.append(angles(p)))
    assert reads.method_used == "sway" and reads.solution is not None
    assert sum(w[0] == "ALIGNED" for w in want) > 700
    assert got == want
