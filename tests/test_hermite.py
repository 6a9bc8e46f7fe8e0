"""markerfill.hermite.pchip_at: scipy's PCHIP, bit for bit, without an interpolator per call."""

import numpy as np
import pytest
from scipy.interpolate import PchipInterpolator

from markerfill.hermite import pchip_at


@pytest.mark.parametrize("kind", ["normal", "integers", "walk", "plateaus"])
def test_pchip_at_is_scipys_pchip_bit_for_bit(kind):
    rng = np.random.default_rng({"normal": 1, "integers": 2, "walk": 3, "plateaus": 4}[kind])
    for _ in range(300):
        k = int(rng.integers(2, 12))
        x = np.sort(rng.choice(200, size=k, replace=False)).astype(float)
        c = int(rng.integers(1, 7))
        y = {"normal": lambda: rng.normal(size=(k, c)) * 100,
             "integers": lambda: np.round(rng.normal(size=(k, c)) * 3),  # zero slopes, sign changes
             "walk": lambda: np.cumsum(rng.normal(size=(k, c)), axis=0) * 1e3,
             "plateaus": lambda: rng.choice([0.0, 1.0, -1.0, 2.5], size=(k, c))}[kind]()
        # inside, at every knot and outside the knots (NaN: no extrapolation)
        q = np.concatenate([rng.integers(int(x[0]) - 5, int(x[-1]) + 6, size=15), x.astype(int)])
        want = PchipInterpolator(x, y, axis=0, extrapolate=False)(q)
        got = pchip_at(x, y, q)
        np.testing.assert_array_equal(got, want)
        assert np.array_equal(np.signbit(got), np.signbit(want))


def test_pchip_at_two_knots_is_the_chord_and_nan_outside():
    got = pchip_at(np.array([0.0, 4.0]), np.array([[0.0, 10.0], [8.0, 2.0]]), np.array([-1, 0, 1, 4, 5]))
    np.testing.assert_array_equal(got[1:4], [[0.0, 10.0], [2.0, 8.0], [8.0, 2.0]])
    assert np.isnan(got[[0, 4]]).all()
