"""The navigator's lookup of the state at an aiding record's time
(gyroservice.nav.navigator.history_at) gives what the mechanisation's ring gives
(History.at: a sort and an interpolation per component), bit for bit, inside the ring, at
its stored epochs and its ends, and None outside it, for rings not yet full and wrapped."""

from __future__ import annotations

import numpy as np
import pytest

from gyroservice.nav.mechanisation import History
from gyroservice.nav.navigator import history_at


@pytest.mark.parametrize("size", [2, 3, 7, 251])
def test_history_lookup_equals_the_ring(size):
    rng = np.random.default_rng(size)
    h = History(size)
    assert history_at(h, 0.0) is None and h.at(0.0) is None  # nothing written yet
    t_last = 100.0
    compared = outside = 0
    for _ in range(3 * size + 5):  # fills the ring, then wraps it several times
        k = int(rng.integers(1, 4))
        t = t_last + np.cumsum(rng.uniform(0.005, 0.02, k))
        t_last = float(t[-1])
        h.add(t, rng.normal(size=(k, 3)), rng.normal(size=(k, 3)) * [1e-3, 1e-3, 10.0])
        written = h.t_s[np.isfinite(h.t_s)]
        # the epochs just written, the ring's ends and 20 other stored ones each write (all of
        # them each write made the big ring's case quadratic: half a minute)
        stored = rng.choice(written, min(20, len(written)), replace=False)
        ends = [written.min(), written.max()]
        queries = [*rng.uniform(written.min() - 0.05, written.max() + 0.05, 20), *t, *ends, *stored]
        for q in queries:
            want, got = h.at(float(q)), history_at(h, float(q))
            assert (want is None) == (got is None), q
            if want is None:
                outside += 1
                continue
            compared += 1
            np.testing.assert_array_equal(got[0], want[0])
            np.testing.assert_array_equal(got[1], want[1])
    assert compared > 20 * size and outside > 0


@pytest.mark.parametrize("size", [2, 5, 64])
def test_corrections_reach_every_stored_epoch_and_no_later_one(size):
    """Filter corrections (History.shift) between and after writes: every epoch stored
    before a correction takes it, epochs written after it do not, as if each had been
    subtracted from the ring at once (to rounding); the lookup and History.at agree to the bit."""
    rng = np.random.default_rng(100 + size)
    h = History(size)
    t_ref: list[float] = []
    v_ref: list[np.ndarray] = []
    p_ref: list[np.ndarray] = []
    t_last, compared = 10.0, 0
    for _ in range(3 * size + 4):
        k = int(rng.integers(1, 4))
        t = t_last + np.cumsum(rng.uniform(0.005, 0.02, k))
        t_last = float(t[-1])
        v, p = rng.normal(size=(k, 3)), rng.normal(size=(k, 3)) * [1e-3, 1e-3, 10.0]
        h.add(t, v, p)
        t_ref += t.tolist()
        v_ref += list(v)
        p_ref += list(p)
        for _ in range(int(rng.integers(0, 3))):  # none, one or several corrections per write
            dv, dp = rng.normal(size=3) * 1e-2, rng.normal(size=3) * [1e-8, 1e-8, 1e-2]
            h.shift(dv, dp)
            v_ref = [x - dv for x in v_ref]
            p_ref = [x - dp for x in p_ref]
        if len(t_ref) < 2:  # one epoch: nothing to interpolate between (None, as History.at)
            assert history_at(h, t_ref[0]) is None and h.at(t_ref[0]) is None
            continue
        kept = slice(max(0, len(t_ref) - size), None)
        for tq, vq, pq in zip(t_ref[kept], v_ref[kept], p_ref[kept], strict=True):
            got = history_at(h, tq)
            assert got is not None
            np.testing.assert_allclose(got[0], vq, rtol=1e-13, atol=1e-15)
            np.testing.assert_allclose(got[1], pq, rtol=1e-13, atol=1e-15)
            compared += 1
        q = float(rng.uniform(t_ref[kept][0], t_ref[-1]))
        want, got = h.at(q), history_at(h, q)
        assert want is not None and got is not None
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
    assert compared > 3 * size
