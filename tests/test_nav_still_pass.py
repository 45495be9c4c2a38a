"""Navigator.update_still (docs/design/navigation.md, "Still passes"): 10 s of a still base in one
mechanisation pass with the 1 s filter epochs run open loop on the pass's stored states
gives what 1 s updates give: the same ZUPTs, the same sigma, the same attitude (truth:
PyPI python-ins, tests/helpers/voyage.py)."""

from __future__ import annotations

import math

import numpy as np

from gyroservice.attitude import attitude_error_ned
from gyroservice.earth import Site
from gyroservice.nav import Navigator, NavigatorOptions
from gyroservice.samples import ImuBlock
from gyroservice.state import BaseMotion
from tests.helpers.voyage import aligned_solution, draw_errors, fog_class_profile, noisy_blocks, ship_truth

RATE_HZ = 50.0
DURATION_S = 120.0


def _run(still_pass_s: float):
    """The navigator after DURATION_S of a still base, fed per 1 s (0) or in passes of
    ``still_pass_s``; the truth."""
    truth = ship_truth(RATE_HZ, DURATION_S, start_s=10 * DURATION_S, roll_deg=0.0, pitch_deg=0.0)
    prof = fog_class_profile(RATE_HZ)
    rng = np.random.default_rng(7)
    err = draw_errors(prof, rng)
    sol = aligned_solution(truth, err, prof, rng)
    nav = Navigator(Site(*truth.lla[0]), sol, prof, RATE_HZ, NavigatorOptions(batch_s=0.0))
    nav.set_motion(BaseMotion.STILL)
    blocks = list(noisy_blocks(truth, err, 3, block_s=1.0))
    if not still_pass_s:
        for b in blocks:
            nav.update(b)
        return nav, truth
    nav.update(blocks[0])  # the pass starts at an epoch
    n = int(still_pass_s)
    for i in range(1, len(blocks), n):
        assert nav.update_still(ImuBlock.concat(blocks[i : i + n]))
    return nav, truth


def test_still_passes_give_what_1s_updates_give():
    ref, truth = _run(0.0)
    got, _ = _run(10.0)
    a, b = ref.state(), got.state()
    assert a.counters["zupt"]["used"] == b.counters["zupt"]["used"] == int(DURATION_S)
    assert b.t_s == a.t_s
    # the sigma: the same ZUPTs, the same information
    assert abs(b.heading_sigma_rad / a.heading_sigma_rad - 1.0) < 1e-3, (
        a.heading_sigma_rad,
        b.heading_sigma_rad,
    )
    assert abs(b.tilt_sigma_rad / a.tilt_sigma_rad - 1.0) < 1e-3
    # the attitude and velocity: open and closed loop differ only by the linearisation
    # over a pass (measured ~1e-5 sigma; an update that ignored the pending error state
    # is 3e-3 sigma and 0.5 mm/s off), and both are within the sigma of the truth
    k = int(round(a.t_s * RATE_HZ))
    d = attitude_error_ned(b.C_bn, a.C_bn)
    assert abs(d[2]) < 1e-4 * a.heading_sigma_rad and np.hypot(d[0], d[1]) < 1e-4 * a.tilt_sigma_rad, d
    assert np.abs(b.velocity_ned_mps - a.velocity_ned_mps).max() < 2e-5
    for s in (a, b):
        e = attitude_error_ned(s.C_bn, truth.C_bn(k))
        assert abs(e[2]) < 3.0 * s.heading_sigma_rad, (math.degrees(e[2]), math.degrees(s.heading_sigma_rad))
    assert np.linalg.norm(b.velocity_ned_mps) < 3.0 * b.velocity_sigma_mps


def test_update_still_refuses_what_it_cannot_do():
    """Not still, or not at an epoch: nothing taken (the caller uses update)."""
    truth = ship_truth(RATE_HZ, 20.0, start_s=200.0, roll_deg=0.0, pitch_deg=0.0)
    prof = fog_class_profile(RATE_HZ)
    rng = np.random.default_rng(1)
    err = draw_errors(prof, rng)
    nav = Navigator(
        Site(*truth.lla[0]),
        aligned_solution(truth, err, prof, rng),
        prof,
        RATE_HZ,
        NavigatorOptions(batch_s=0.0),
    )
    b = ImuBlock.concat(list(noisy_blocks(truth, err, 3, block_s=1.0)))
    nav.set_motion(BaseMotion.MOVING)
    assert not nav.update_still(b.select(slice(0, 500)))
    nav.set_motion(BaseMotion.STILL)
    nav.update(b.select(slice(0, 25)))  # half an epoch
    assert not nav.update_still(b.select(slice(25, 525)))
    assert nav.mech.samples == 25
