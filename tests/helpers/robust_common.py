"""Shared helpers of the tests/test_robust_*.py files: run an aligner on a generated case."""

from __future__ import annotations

import numpy as np

from gyroservice.aligners.base import make_aligner
from gyroservice.earth import Site

STATIC_METHODS = ["coarse", "coarse-direct", "differential", "fine"]


def site_of(lat_deg: float = 45.0) -> Site:
    return Site.from_deg(lat_deg)


def run(method: str, case, lat_deg: float = 45.0, profile=None, segment_s: float | None = None, **opts):
    """(heading error rad, heading sigma rad, solution) of ``method`` on ``case``."""
    al = make_aligner(method, site_of(lat_deg), profile, **opts)
    b = case.block
    if segment_s:
        n = max(1, int(round(segment_s / float(b.t_s[1] - b.t_s[0]))))
        for i in range(0, len(b), n):
            al.update(b.select(slice(i, i + n)))
    else:
        al.update(b)
    sol = al.solution()
    return float(sol.error_ned_rad(case.C_bn_true)[2]), float(np.radians(sol.heading_sigma_deg)), sol


def coverage(ratios) -> tuple[float, float]:
    """(fraction with abs(error/sigma) < 2, RMS of error/sigma)."""
    r = np.asarray(ratios)
    return float(np.mean(np.abs(r) < 2.0)), float(np.sqrt(np.mean(r**2)))
