"""The navigator's lookup of the state at an aiding record's time
(gyroservice.nav.navigator.history_at) gives what the mechanisation's ring gives
(History.at: a sort and an interpolation per component), bit for bit, inside the ring, at
its stored epochs and its ends, and None outside it, for rings not yet full and wrapped."""

from __future__ import annotations

import numpy as np
import pytest

from gyroservice.nav.mechanisation import History
from gyroservice.nav.navigator import history_at


@pytest.mark.physics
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
        queries = [*rng.uniform(written.min() - 0.05, written.max() + 0.05, 20), *written]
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
