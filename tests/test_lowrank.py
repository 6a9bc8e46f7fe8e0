"""lowrank (iterative low-rank SVD imputation): convergence, local windows, determinism."""

import numpy as np
import pytest

import markerfill
from markerfill.methods import get_method
from markerfill.methods.lowrank import LowRank
from markerfill.synthetic import low_rank_trial, make_trial, punch_gaps


def _err(filled, truth, mask):
    return np.linalg.norm(filled.positions[mask] - truth.positions[mask], axis=1)


def test_converges_to_the_truth_on_low_rank_data():
    truth = low_rank_trial(n_frames=300, n_markers=20, rank=3, seed=1)
    gappy, mask = punch_gaps(truth, 3, 30, 60, rng=2)
    filled, report = markerfill.fill(gappy, method=LowRank(tol=1e-10, max_iter=5000))
    assert _err(filled, truth, mask).max() < 1e-4  # mm
    iterations = int(report.notes[0].rsplit("at most ", 1)[1].split()[0])
    assert iterations < 5000  # stopped by the tolerance, not the cap
    default, _ = markerfill.fill(gappy, method="lowrank")
    assert _err(default, truth, mask).mean() < 1.0  # mm, default tolerance


def test_long_trial_is_split_into_local_windows():
    truth = make_trial(n_frames=6000, seed=3)
    gappy = truth.copy()
    a, b = truth.index("LKNE"), truth.index("RELB")
    gappy.positions[1000:1040, a] = np.nan
    gappy.positions[5000:5030, b] = np.nan
    filled, report = markerfill.fill(gappy, method="lowrank")
    assert any("2 window(s)" in n for n in report.notes)
    # the second gap's fill depends only on its own window: cropping the trial changes nothing
    crop = gappy.select_frames(4000, 6000)
    filled_crop, _ = markerfill.fill(crop, method="lowrank")
    np.testing.assert_allclose(filled_crop.positions[1000:1030, b], filled.positions[5000:5030, b], atol=1e-9)
    assert not filled.missing.any()


def test_whole_frames_are_filled():
    truth = make_trial(n_frames=400, seed=4)
    gappy = truth.copy()
    gappy.positions[200:206] = np.nan
    filled, _ = markerfill.fill(gappy, method="lowrank")
    mask = truth.missing.copy()
    mask[200:206] = True
    assert not filled.missing.any()
    assert _err(filled, truth, mask).mean() < 20.0  # mm over six frames


def test_bad_parameters_are_named():
    with pytest.raises(ValueError, match="max_iter"):
        get_method("lowrank", max_iter=0)
    with pytest.raises(ValueError, match="energy"):
        get_method("lowrank", energy=0.0)
