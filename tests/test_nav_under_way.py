"""Once navigating, the navigator's own velocity and displacement decide whether the unit is
in place (gyroservice.engine.navigation, "In place or under way"), through the daemon's
pipeline, on voyages made by PyPI ``python-ins`` (tests/helpers/voyage.py): a ship aligns at
the quay (still in a calm harbour, or moored in a narrow-band random swell), leaves, makes
three turns and steams 10 min straight on a southerly or northerly course in the random
swell, unaided, FOG class (the ``fog100`` profile), 45 and 60 deg N.

The classifier calls much of the straight leg swaying (the IMU cannot feel a constant
velocity); an aligner's solution there carries the gyrocompass speed error
v_N / (R W cos L) (1.23 deg at 5 m/s, 60 N). Checked: no ZUPT, no zero mean displacement,
no refinement and no restart of the navigator once it is under way; the error added under
way at most 0.03 deg; no heading jump at any refinement; the published sigma covers the
error at every step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyroservice.state import DaemonState
from tests.helpers.voyage import daemon_voyage

RATE_HZ = 100.0
STEP_S = 0.5  # one process() call
#: (quay swell, course deg, latitude deg): each level of each factor at least twice
CASES = [(0.0, 180.0, 60.0), (1.0, 180.0, 45.0), (1.0, 0.0, 60.0), (0.0, 0.0, 45.0)]
QUAY_S = 240.0
ALIGN_S = 120.0


def voyage(
    d,
    quay_swell: float,
    course_deg: float,
    lat_deg: float,
    quay_s: float = QUAY_S,
    align_s: float = ALIGN_S,
    seed: int = 3,
) -> dict:
    """The voyage through the pipeline (tests.helpers.voyage.daemon_voyage, 0.5 s steps)."""
    return daemon_voyage(
        d,
        quay_swell,
        course_deg,
        lat_deg,
        quay_s=quay_s,
        align_s=align_s,
        seed=seed,
        rate_hz=RATE_HZ,
        step_s=STEP_S,
    )


@pytest.fixture(scope="module", params=CASES, ids=lambda c: f"swell{c[0]:g}-course{c[1]:g}-lat{c[2]:g}")
def run(request, tmp_path_factory):
    return voyage(tmp_path_factory.mktemp("uw"), *request.param)


def _used(status: dict, kind: str) -> int:
    return int(status["measurements"][kind]["used"])


def test_under_way_nothing_takes_the_unit_for_standing(run):
    """From departure on: no ZUPT or zero mean displacement used, no refinement or restart
    of the navigator; the unit is under way (NAVIGATING) over the whole straight leg though
    the classifier calls much of it swaying."""
    tr, pipe, rows, dep, end = run["truth"], run["pipe"], run["rows"], run["departure"], run["end"]
    leg_n = int(round(tr.leg_s * RATE_HZ))
    leg = [r for r in rows if r[0] > leg_n]
    assert len(leg) >= 0.99 * (len(tr.t_s) - 1 - leg_n) / (STEP_S * RATE_HZ)  # published throughout
    assert not any(r[4] for r in leg) and all(r[5] is DaemonState.NAVIGATING for r in leg)
    # the departure's first ~10 s (below UNDER_WAY_MPS) are still in place: one ZUPT or displacement a second
    assert _used(end, "zupt") - _used(dep, "zupt") <= 15
    assert _used(end, "sway_displacement") - _used(dep, "sway_displacement") <= 15
    late = [
        r for i, r in enumerate(rows) if i and r[3] > rows[i - 1][3] and r[0] > (tr.depart_s + 10.0) * RATE_HZ
    ]
    assert not late and end["realignments"] == 0 and pipe.alignments == 1


def test_error_added_under_way_and_sigma_cover(run):
    """Error at the end minus error at departure within 0.03 deg; |err| <= 3 sigma at every
    published step; the sigma FOG-sized (the navigator's, not inflated)."""
    tr, rows = run["truth"], run["rows"]
    k = np.array([r[0] for r in rows])
    e = np.array([r[1] for r in rows])
    s = np.array([r[2] for r in rows])
    dep = np.searchsorted(k, int(round(tr.depart_s * RATE_HZ)))
    added = e[-1] - e[dep]
    assert abs(added) <= 0.03, (e[dep], e[-1])
    assert np.all(np.abs(e) <= 3.0 * s), float(np.max(np.abs(e) / s))
    assert s[-1] < 0.5


def test_no_heading_jump_at_any_refinement(run):
    """At each refinement the published heading's step (against the truth's) stays within
    3 of the combined sigma before and after, and comes while the unit is in place."""
    rows = run["rows"]
    jumps = [
        (rows[i][1] - rows[i - 1][1], math.hypot(rows[i][2], rows[i - 1][2]), rows[i - 1][4])
        for i in range(1, len(rows))
        if rows[i][3] > rows[i - 1][3]
    ]
    assert (
        jumps or run["quay_swell"] == 0.0
    )  # on a swaying base the standing refinement did refine at the quay
    for step, combined, in_place in jumps:
        assert abs(step) <= 3.0 * combined and in_place, (step, combined, in_place)


def test_a_short_stay_at_the_quay_is_not_refined_under_way(tmp_path):
    """The defect's case: 60 s moored in half the swell (a first heading from 45 s of
    ``sway``, sigma ~1.1 deg), then the voyage south at 60 N. Before, the standing
    refinement adopted the swaying-base solutions of the straight leg (carrying the 1.23 deg
    speed error): the heading ended 1.38 deg off at a sigma of 0.21 deg (6.4 sigma). Now
    none is adopted under way and the sigma covers the error at the end."""
    out = voyage(tmp_path, 0.5, 180.0, 60.0, quay_s=60.0, align_s=45.0)
    rows, end = out["rows"], out["end"]
    assert end["refinements"] == out["departure"]["refinements"] and end["realignments"] == 0
    e, s = rows[-1][1], rows[-1][2]
    assert abs(e) <= 3.0 * s, (e, s)


def test_a_refinement_that_would_jump_is_refused(tmp_path):
    """On a still base an aligner whose solutions are 3 deg off the navigator with a tiny
    sigma (a solution that is wrong, not better): every such refinement is refused (logged,
    counted), the navigator goes on and its heading stays within 3 sigma of the truth. The
    same aligner with the offset removed refines (the gate lets a consistent one through)."""
    import dataclasses

    from gyroservice.attitude import attitude_error_ned
    from gyroservice.earth import Site
    from gyroservice.engine.options import EngineOptions
    from gyroservice.engine.pipeline import Pipeline
    from gyroservice.quat import exp_so3
    from gyroservice.sim import ImuErrors, Pose, simulate_static
    from tests.helpers.voyage import daemon_config

    def run(offset_deg: float):
        cfg = daemon_config(tmp_path, 45.0, 30.0)
        pipe = Pipeline(EngineOptions.from_config(cfg))
        pose = Pose(Site.from_deg(45.0, 10.0, 0.0), 0.01, -0.02, math.radians(30.0))
        solve = pipe.aligner.solution

        def shifted():
            sol = solve()
            if pipe.nav is None:
                return sol
            C_nb = exp_so3(np.array([0.0, 0.0, math.radians(offset_deg)])) @ np.asarray(sol.C_bn).T
            return dataclasses.replace(sol, C_bn=C_nb.T, heading_sigma_deg=0.5 * sol.heading_sigma_deg)

        pipe.aligner.solution = shifted
        for b in simulate_static(
            pose,
            ImuErrors.from_profile(cfg.sensor_profile, np.random.default_rng(1)),
            RATE_HZ,
            150.0,
            seed=3,
            block_s=1.0,
        ):
            pipe.process(b)
        err = math.degrees(float(attitude_error_ned(pipe._C_nb.T, pose.C_bn)[2]))
        return pipe.navigation_status(), err, math.degrees(pipe.snapshot.sigma_rad)

    st, err, sigma = run(3.0)
    assert st["refinements_refused"] >= 1 and st["refinements"] == 0, st
    assert abs(err) <= 3.0 * sigma, (err, sigma)
    st, err, sigma = run(0.0)
    assert st["refinements"] >= 1 and st["refinements_refused"] == 0, st
