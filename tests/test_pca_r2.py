"""pca-r2 (Gløersen & Federolf 2016): recovery on low-rank data, invariances, limits, real data."""

import numpy as np
import pytest

import markerfill
from markerfill.methods import get_method
from markerfill.methods.pca_r2 import PCAR2
from markerfill.synthetic import low_rank_trial, make_trial, punch_gaps

from conftest import shared_file


@pytest.fixture(scope="module")
def low_rank_case():
    truth = low_rank_trial(n_frames=300, n_markers=20, rank=3, seed=1)
    gappy, mask = punch_gaps(truth, 3, 30, 60, rng=2)
    return truth, gappy, mask


def _err(filled, truth, mask):
    return np.linalg.norm(filled.positions[mask] - truth.positions[mask], axis=1)


def test_exact_recovery_on_low_rank_data_as_own_weight_vanishes(low_rank_case):
    truth, gappy, mask = low_rank_case
    filled, report = markerfill.fill(gappy, method=PCAR2(own_weight=1e-4, energy=1 - 1e-9))
    assert report.n_filled == report.n_gaps
    assert _err(filled, truth, mask).max() < 0.01  # mm, on motions of ~370 mm range


def test_published_defaults_close_on_low_rank_data(low_rank_case):
    # the own-marker weight 0.02 lets the marker's own columns shape the components a little,
    # so the defaults are close but not exact on this data (markers far apart, weights small)
    truth, gappy, mask = low_rank_case
    filled, _ = markerfill.fill(gappy, method="pca-r2")
    amplitude = np.ptp(truth.positions, axis=0).mean()
    assert _err(filled, truth, mask).mean() < 0.05 * amplitude


def test_defaults_are_the_published_ones():
    m = get_method("pca-r2")
    assert (m.width, m.own_weight, m.distal, m.energy, m.origin) == (200.0, 0.02, 0.5, 0.99, True)
    assert not m.uses_training


def test_moving_origin_makes_fill_translation_equivariant():
    truth = make_trial(n_frames=400, seed=5)
    gappy, mask = punch_gaps(truth, 4, 20, 80, rng=6)
    shift = np.cumsum(np.random.default_rng(7).normal(0, 5, size=(400, 1, 3)), axis=0)  # mm per frame
    moved = gappy.copy()
    moved.positions = gappy.positions + shift
    a, _ = markerfill.fill(gappy, method="pca-r2")
    b, _ = markerfill.fill(moved, method="pca-r2")
    np.testing.assert_allclose(b.positions[mask], (a.positions + shift)[mask], atol=1e-6)
    assert _err(a, truth, mask).mean() < 10  # mm: a rigid-ish body model is easy for it


def test_whole_frames_cannot_be_predicted_and_are_left_missing():
    truth = make_trial(n_frames=300, seed=8)
    gappy = truth.copy()
    gappy.positions[100:106] = np.nan
    filled, report = markerfill.fill(gappy, method="pca-r2")
    assert filled.missing[100:106].all()
    assert any("no predictor" in n for n in report.notes)


def test_bad_parameters_are_named():
    with pytest.raises(ValueError, match="width"):
        get_method("pca-r2", width=-1.0)
    with pytest.raises(ValueError, match="energy"):
        get_method("pca-r2", energy=1.5)


def test_real_trial_scenario_r_error_of_the_published_order():
    from markerfill.bench import load_truth, make_case

    truth = load_truth(shared_file("pig/tennis_serve.c3d"))  # metres on file: errors in mm
    errs = []
    for i in range(3):
        case = make_case(truth, "pig/tennis_serve.c3d", "R", "self", i, 100 + i)
        filled, _ = markerfill.fill(case.gappy, method="pca-r2")
        errs.append(markerfill.bench.errors(filled.positions, case.truth, case.mask)["e3d"])
    assert 1.0 < np.mean(errs) < 40.0  # mm; the public port measured 12.5 mm over 50 trials
