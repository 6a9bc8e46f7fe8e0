"""WPCA (Kieu et al. 2022, Eq. 1-6): the paper's global method, kept as the faithful reference."""

import numpy as np
import pytest

from markerfill import fill
from markerfill.methods import get_method
from markerfill.synthetic import low_rank_trial, make_trial, punch_gaps


def _err(filled, truth, mask):
    return np.linalg.norm(filled.positions - truth.positions, axis=2)[mask]


def test_single_gap_of_low_rank_motion_recovered_exactly():
    # one gap: Eq. 6 with a single map, no blending with other gaps' maps
    truth = low_rank_trial(n_frames=400, n_markers=15, rank=3, seed=2)
    other = low_rank_trial(n_frames=400, n_markers=15, rank=3, seed=2)
    gappy = truth.copy()
    gappy.positions[30:330, 4] = np.nan
    mask = gappy.missing
    filled, report = fill(gappy, "wpca", [other], energy=1.0, self_train=False)
    assert report.n_filled == 1
    assert _err(filled, truth, mask).max() < 1e-6


def test_observed_unchanged_deterministic_and_finite():
    truth = make_trial(n_frames=400, seed=5, noise_mm=0.3)
    other = make_trial(n_frames=400, seed=6, noise_mm=0.3)
    gappy, mask = punch_gaps(truth, 4, 100, 300, rng=5)
    a, _ = fill(gappy, "wpca", [other])
    b, _ = fill(gappy, "wpca", [other])
    obs = ~gappy.missing
    assert np.array_equal(a.positions[obs], gappy.positions[obs])
    assert np.array_equal(a.positions, b.positions, equal_nan=True)
    assert np.isfinite(a.positions[mask]).all()


def test_parameters():
    with pytest.raises(ValueError, match="energy"):
        get_method("wpca", energy=1.5)
    with pytest.raises(ValueError, match="no parameter"):
        get_method("wpca", sigma_t=10.0)
    assert get_method("wpca").uses_training
