"""pma (Tits et al. 2018): exact on a rigid body, each model on its own, constraints, the
presence rule, recursive filling, and a real trial."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import markerfill
from markerfill.bench import protocol
from markerfill.bench.runner import load_truth
from markerfill.methods import get_method
from markerfill.methods.pma import MODELS, PMA
from markerfill.synthetic import make_trial, punch_gaps
from markerfill.trial import Trial

from conftest import shared_file


def rigid_trial(n_frames=300, n_markers=8, seed=0) -> Trial:
    """Markers fixed on one rigid body (random shape, ~100-300 mm apart) turning and travelling."""
    rng = np.random.default_rng(seed)
    shape = rng.normal(0.0, 150.0, size=(n_markers, 3))
    t = np.arange(n_frames) / 120.0
    rotvec = np.column_stack([np.sin(1.3 * t), 0.7 * np.cos(0.9 * t), 2.0 * t])
    rot = Rotation.from_rotvec(rotvec).as_matrix()
    origin = np.column_stack([800 * t, 200 * np.sin(2 * t), 1000 + 50 * np.cos(3 * t)])
    pos = origin[:, None, :] + np.einsum("fij,mj->fmi", rot, shape)
    return Trial(pos, [f"M{i}" for i in range(n_markers)], 120.0, "mm")


@pytest.fixture(scope="module")
def rigid_case():
    truth = rigid_trial()
    gappy = truth.copy()
    gappy.positions[40:160, 0] = np.nan
    gappy.positions[100:230, 3] = np.nan  # overlaps the first: filled after it, may use it
    gappy.positions[250:300, 5] = np.nan  # touches the last frame
    return truth, gappy, gappy.missing


def _err(filled, truth, mask):
    return np.linalg.norm(filled.positions[mask] - truth.positions[mask], axis=1)


@pytest.mark.parametrize("name", ["pma", "pma-nc"])
def test_rigid_body_recovered_exactly(rigid_case, name):
    truth, gappy, mask = rigid_case
    filled, report = markerfill.fill(gappy, name)
    assert report.n_filled == report.n_gaps
    # the exact models win the average; PCA_R2 (not exact: weighted, truncated) keeps a weight
    # of ~1e-3 or less (densities interpolated on a quarter-bandwidth grid): 1e-4 mm here
    assert _err(filled, truth, mask).max() < 1e-4  # mm, on a body moving ~2 m


@pytest.mark.parametrize("model", [m for m in MODELS if m != "pca-r2"])
def test_each_rigid_model_alone_is_exact(rigid_case, model):
    # local frame models: the marker's local coordinates are constant on a rigid body;
    # the regression: a point is an affine combination of four non-coplanar body points
    truth, gappy, mask = rigid_case
    filled, _ = markerfill.fill(gappy, PMA(models=(model,)))
    assert not filled.missing[mask].any()
    assert _err(filled, truth, mask).max() < 1e-6


def test_observed_samples_never_change_and_runs_repeat():
    truth = make_trial(n_frames=500, seed=5, noise_mm=0.5)
    gappy, mask = punch_gaps(truth, 6, 20, 150, rng=6)
    a, _ = markerfill.fill(gappy, "pma")
    b, _ = markerfill.fill(gappy, "pma")
    assert np.array_equal(a.positions[~mask], gappy.positions[~mask])
    assert np.array_equal(a.positions, b.positions, equal_nan=True)
    assert np.isfinite(a.positions[mask]).all()


def test_pma_nc_is_pma_without_constraints_and_constraints_matter():
    truth = make_trial(n_frames=500, seed=7, noise_mm=0.5)
    gappy, mask = punch_gaps(truth, 6, 20, 150, rng=8)
    off, _ = markerfill.fill(gappy, PMA(constraints=False))
    nc, _ = markerfill.fill(gappy, "pma-nc")
    on, _ = markerfill.fill(gappy, "pma")
    assert np.array_equal(off.positions, nc.positions, equal_nan=True)
    assert not np.allclose(on.positions[mask], off.positions[mask])
    # the time constraint: the fill meets the observed samples, no jump at interior gap edges
    for g in markerfill.find_gaps(gappy):
        if g.first > 0 and g.last < gappy.n_frames - 1:
            step_in = np.linalg.norm(on.positions[g.first, g.marker] - gappy.positions[g.first - 1, g.marker])
            typical = np.nanmedian(np.linalg.norm(np.diff(truth.positions[:, g.marker], axis=0), axis=1))
            assert step_in < 10 * typical + 1.0


def test_space_constraint_keeps_fills_in_the_observed_distance_shell():
    truth = make_trial(n_frames=600, seed=9, noise_mm=0.3)
    gappy, mask = punch_gaps(truth, 5, 40, 200, rng=10)
    method = PMA()
    filled, _ = markerfill.fill(gappy, method)
    # the nearest rigid neighbour's shell holds wherever that neighbour is seen: check the
    # neighbour with the lowest distance spread among those present through each gap
    from markerfill.skeleton import distance_stats

    _, std, _ = distance_stats(gappy.positions)
    np.fill_diagonal(std, np.inf)
    checked = 0
    for g in markerfill.find_gaps(gappy):
        seen = ~gappy.missing[max(g.first - 1, 0) : g.stop + 1]
        order = [j for j in np.argsort(std[g.marker]) if seen[:, j].all()]
        p1 = order[0]
        both = ~gappy.missing[:, g.marker] & ~gappy.missing[:, p1]
        d_obs = np.linalg.norm(gappy.positions[both, g.marker] - gappy.positions[both, p1], axis=1)
        lo, hi = np.quantile(d_obs, method.quantiles)
        d = np.linalg.norm(filled.positions[g.first : g.stop, g.marker] - gappy.positions[g.first : g.stop, p1], axis=1)
        assert (d >= lo - 1e-6).all() and (d <= hi + 1e-6).all()
        checked += 1
    assert checked == 5


def test_presence_rule_drops_rarely_seen_markers():
    truth = rigid_trial(n_frames=200)
    gappy = truth.copy()
    gappy.positions[:150, 2] = np.nan  # present 25 % of the frames
    gappy.positions[50:80, 4] = np.nan
    filled, report = markerfill.fill(gappy, PMA(presence_min=0.3))
    assert filled.missing[:150, 2].all()  # dropped, as the article does
    assert not filled.missing[50:80, 4].any()
    assert any("present in <" in n for n in report.notes)
    filled, _ = markerfill.fill(gappy, "pma")  # the default here fills it
    assert not filled.missing.any()


def test_only_missing_markers_that_cannot_be_filled_are_left():
    # one marker missing throughout: no model can fill it (no training), the rest is filled
    truth = rigid_trial(n_frames=200)
    gappy = truth.copy()
    gappy.positions[:, 1] = np.nan
    gappy.positions[60:120, 6] = np.nan
    filled, _ = markerfill.fill(gappy, "pma")
    assert filled.missing[:, 1].all()
    assert np.abs(filled.positions[60:120, 6] - truth.positions[60:120, 6]).max() < 1e-6


def test_parameters_are_checked():
    with pytest.raises(ValueError, match="models"):
        get_method("pma", models=("no-such-model",))
    with pytest.raises(ValueError, match="presence_min"):
        get_method("pma", presence_min=1.5)
    get_method("pma", models=["grnn", "interpolation"])  # a list is accepted


def test_real_window_below_pca_r2():
    path = shared_file("hdm05/HDM_mm_01-02_03_120.c3d")
    truth = load_truth(path)
    errs = {"pma": [], "pca-r2": []}
    for i in range(2):
        seed = protocol.trial_seed(123, "hdm05/HDM_mm_01-02_03_120.c3d", "M3", "self", i)
        case = protocol.make_case(truth, "hdm05/HDM_mm_01-02_03_120.c3d", "M3", "self", i, seed)
        for name in errs:
            filled, _ = markerfill.fill(case.gappy, name)
            e = np.linalg.norm(filled.positions[case.mask] - case.truth[case.mask], axis=1)
            if name == "pma":  # (pca-r2's implausible pieces are left: compared where it fills)
                assert np.isfinite(e).mean() > 0.8
            errs[name].append(np.nanmean(e))
    assert np.mean(errs["pma"]) < np.mean(errs["pca-r2"])


def test_tits_gap_pattern():
    from markerfill.bench.paper import TITS, tits_case

    truth = make_trial(n_frames=2000, rate=120.0, seed=1)
    mask = tits_case(truth, np.random.default_rng(3))
    assert mask.any(axis=0).sum() == TITS["markers"]
    length = round(TITS["seconds"] * truth.rate) + 1
    runs = markerfill.gaps.runs(mask.T)  # (marker, first, last); merged gaps are longer
    assert ((runs[:, 2] - runs[:, 1] + 1) >= length).all()
    assert runs[:, 1].max() <= round(truth.n_frames * TITS["start_fraction"])


def test_paper_tables_layout_keeps_printed_figures_and_marks_what_is_not_filled():
    from markerfill.bench import paper

    def r(e3d=5.0, unfilled=0, missing=10):
        return {"e3d": e3d, "mse": e3d**2, "seconds": 0.1, "unfilled": unfilled, "missing": missing}

    res = {"trials": 1, "tits_trials": 1, "seed": 0,
           "t1": {(9, "CMU"): {"label": "LSHO", **{m: r() for m in ("pma", "pca-r2", "wpca", "lwpca")}}},
           "t2": {("M3", "HDM"): {m: r() for m in ("pca-r2", "pma", "wpca", "lwpca")}},
           "t3": {"135_02": {m: r(unfilled=4) for m in ("pma-nc", "pma", "pma-30%", "lwpca", "pca-r2")}},
           "t4": {("F3", "CMU"): {"pma": r(unfilled=10), "pchip": r(), "lwpca": r()}}}
    text = paper.markdown(res)
    assert "| 9 (LSHO) | CMU | 4.0622 |" in text  # the printed figures, as printed
    assert "| 3 | HDM | 0.4045 | 1.2494 |" in text
    assert "5.0 (25.0)" in text and "[40% unfilled]" in text and "n/a (fills none)" in text
    assert "HDM_mm_02-02_02 | 4.8 | 4.4 | 0.46 | 0.7 | not in the shared data" in text
