"""The trial-sized masks and masked copies, coordinate plane by coordinate plane: the same
values as the numpy expressions they replace (issue 15, batch speed)."""

import numpy as np
import pytest

from markerfill.trial import all_nan_mask, copy_samples, finite_mask, zeros_to_missing


def _samples(shape, seed):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=shape) * 500
    a[rng.random(shape) < 0.1] = np.nan
    a[rng.random(shape) < 0.01] = np.inf
    a[rng.random(shape[:-1]) < 0.1] = np.nan  # whole samples missing
    return a


@pytest.mark.parametrize("shape", [(1, 1, 3), (40, 4, 3), (3001, 41, 3)])
def test_finite_mask_is_isfinite_all(shape):
    a = _samples(shape, 0)
    for view in (a, a[::2], a[:, ::-1]):
        got = finite_mask(view)
        assert got.shape == view.shape[:2] and np.array_equal(got, np.isfinite(view).all(axis=2))
        assert np.array_equal(all_nan_mask(view), np.isnan(view).all(axis=2))


@pytest.mark.parametrize("shape", [(1, 1, 3), (40, 4, 3), (3001, 41, 3)])
def test_copy_samples_is_copyto_with_the_mask_broadcast(shape):
    rng = np.random.default_rng(1)
    src, base = _samples(shape, 2), _samples(shape, 3)
    where = rng.random(shape[:2]) < 0.6
    for value in (src, np.nan, 0.0):
        want, got = base.copy(), base.copy()
        np.copyto(want, value, where=where[:, :, None])
        assert copy_samples(got, value, where) is got
        assert np.array_equal(got, want, equal_nan=True)
        # the bits too (NaN payloads and signed zeros are copied, not recomputed)
        assert np.array_equal(got.view(np.int64), want.view(np.int64))


def test_zeros_to_missing_needs_all_three_coordinates_zero():
    pos = _samples((500, 6, 3), 4)
    pos[10, 2] = 0.0
    pos[11, 3, 1] = 0.0  # one zero coordinate: a marker crossing an axis plane, still observed
    pos[12, 4] = [0.0, -0.0, 0.0]
    want = (pos == 0.0).all(axis=-1)
    res = np.ones(pos.shape[:2])
    got = pos.copy()
    assert zeros_to_missing(got, res) == int(want.sum()) == 2
    assert np.isnan(got[want]).all() and np.isnan(res[want]).all()
    assert np.array_equal(got[~want], pos[~want], equal_nan=True) and not np.isnan(res[~want]).any()
