"""lwpca's compiled kernels (the ``fast`` extra, numba): each kernel against the NumPy code it
stands for, and whole fills with and without them (issue 15, per-gap cost)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import markerfill
from markerfill import fill
from markerfill.bodyframe import plane_frames, template_axes
from markerfill.methods.lwpca import kernels
from markerfill.methods.lwpca.local_frames import _to_local
from markerfill.methods.lwpca.refine import _pose_weights
from markerfill.synthetic import make_trial, punch_gaps

from conftest import shared_file

pytest.importorskip("numba", reason="numba (the fast extra) is not installed: the kernels are not used")


@pytest.fixture
def kern(monkeypatch):
    monkeypatch.delenv(kernels.ENV, raising=False)
    got = kernels.load()
    assert got is not None
    return got


def _triangles(rng, n_rows=300, n_markers=6):
    both = rng.normal(size=(n_rows, n_markers, 3)) * 80.0 + np.array([300.0, -200.0, 900.0])
    idx = np.array([[0, 1, 2], [0, 1, 3], [1, 2, 4]])
    return both, idx


def _numpy_frames(both, idx):
    tx, ty, onto = template_axes(both[0, idx])
    coords = np.ascontiguousarray(both[:, idx].transpose(2, 3, 1, 0))
    cc, rot = plane_frames(coords, None, axes=(tx, ty, onto))
    c = np.empty((idx.shape[0], both.shape[0], 1, 3))
    c[:, :, 0] = cc.transpose(1, 2, 0)
    return (tx, ty, onto), c, rot


def _kernel_frames(kern, both, idx, bad=0):
    c, rot = np.empty((idx.shape[0], both.shape[0], 1, 3)), np.empty((idx.shape[0], both.shape[0], 3, 3))
    local = np.empty((idx.shape[0],) + both.shape)
    assert kern.plane_fit(both, idx, 0, c, rot, local) == bad  # the degenerate rows counted (template: row 0)
    return c, rot, local


def test_plane_fit_and_change_of_frame_match_the_numpy_reference(kern):
    both, idx = _triangles(np.random.default_rng(0))
    axes, c_ref, rot_ref = _numpy_frames(both, idx)
    c, rot, fused = _kernel_frames(kern, both, idx)
    np.testing.assert_allclose(c, c_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rot, rot_ref, rtol=0, atol=1e-14)
    # proper rotations, row by row
    np.testing.assert_allclose(rot @ rot.transpose(0, 1, 3, 2), np.broadcast_to(np.eye(3), rot.shape), atol=1e-13)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-13)
    np.testing.assert_allclose(fused, _to_local(both[None], c_ref, rot_ref), rtol=0, atol=1e-9)  # mm
    c_test, rot_test = np.empty((3, 20, 1, 3)), np.empty((3, 20, 3, 3))
    assert kern.plane_fit(both, idx, both.shape[0] - 20, c_test, rot_test, np.empty_like(fused)) == 0
    np.testing.assert_array_equal(rot_test, rot[:, -20:])  # the frames of the last rows alone
    np.testing.assert_array_equal(c_test, c[:, -20:])


def test_degenerate_triangles_give_nan_not_an_error(kern):
    both, idx = _triangles(np.random.default_rng(1), n_rows=20)
    both[5, 1] = both[5, 0]  # two reference markers on one point: no plane
    with np.errstate(invalid="ignore", divide="ignore"):
        axes, _, rot_ref = _numpy_frames(both, idx)
    _, rot, _ = _kernel_frames(kern, both, idx, bad=2)  # row 5 of the first two members
    bad_ref = ~np.isfinite(rot_ref).all(axis=(2, 3))
    np.testing.assert_array_equal(~np.isfinite(rot).all(axis=(2, 3)), bad_ref)
    assert bad_ref[0, 5] and bad_ref[1, 5] and not bad_ref[2, 5]


def test_copies_and_weights_are_bit_identical(kern):
    rng = np.random.default_rng(2)
    src = rng.normal(size=(500, 30))
    rows, cols = rng.choice(500, 120), rng.choice(30, 12, replace=False)
    out = np.empty((120, 12))
    kern.take_rows(src, rows, cols, out)
    np.testing.assert_array_equal(out, src[rows[:, None], cols])
    xc = rng.normal(size=(3, 200, 24))
    use, t = np.sort(rng.choice(200, 150, replace=False)), rng.uniform(0.1, 1.0, 150)
    got = np.empty((3, 150, 24))
    shift = rng.normal(size=(3, 24))
    shift[0] = 0.0
    kern.weighted_rows(xc, use, t, shift, got)
    ref = xc - shift[:, None]
    np.testing.assert_array_equal(got, ref[:, use] * t[:, None])
    kern.weighted_rows(xc, use, t, shift, xc)  # in place
    np.testing.assert_array_equal(xc[:, :150], got)


def test_center_is_the_mean_of_the_training_rows(kern):
    local = np.random.default_rng(3).normal(size=(3, 260, 24)) * 50 + 400
    n_x = 200
    mu = np.empty((3, 24))
    ref_mu = local[:, :n_x].mean(axis=1)
    ref = local - ref_mu[:, None]
    raw = local.copy()
    kern.center(local, n_x, 1, mu)
    np.testing.assert_array_equal(mu, ref_mu)  # NumPy's sum over an outer axis: row after row
    np.testing.assert_array_equal(local[0], ref[0])
    np.testing.assert_array_equal(local[1:, n_x:], ref[1:, n_x:])  # every member's test rows
    np.testing.assert_array_equal(local[1:, :n_x], raw[1:, :n_x])  # the others' training rows: as they were


def test_pose_weights_match_the_numpy_reference(monkeypatch, kern):
    rng = np.random.default_rng(4)
    x, tt = rng.normal(size=(700, 24)) * 30, rng.normal(size=(40, 24)) * 30
    w = rng.uniform(0, 1, 24)
    w[6:9] = 0.0  # the gap marker's coordinates
    with kernels.for_fill(kernels.MIN_GAPS, kernels.MIN_FRAMES) as used:
        assert used is kern
        fast = _pose_weights(x, tt, w, 1.5, budget=4000)  # in blocks of rows
    assert kernels.get() is None  # (outside a fill: the NumPy path)
    ref = _pose_weights(x, tt, w, 1.5, budget=4000)
    np.testing.assert_allclose(fast, ref, rtol=1e-10, atol=1e-14)


def test_maps_and_predictions_match_the_numpy_reference(kern):
    from markerfill.methods.lwpca.refine import _KeptRows
    from markerfill.methods.lwpca.solve import _eigh_pairs, _mapping

    rng = np.random.default_rng(8)
    n_m, d, jp, n_t = 3, 21, 2, 40
    a = rng.normal(size=(n_m, 300, d)) @ rng.normal(size=(d, d))  # correlated columns
    a[:, :, -2:] *= 1e-7  # nearly no energy in two directions: the rank cut and the pseudo-inverse
    ga = np.einsum("mni,mnj->mij", a, a)
    keep = np.ones(d, dtype=bool)
    keep[3 * jp: 3 * jp + 3] = False
    tcw, mu = rng.normal(size=(n_m, n_t, d)), rng.normal(size=(n_m, d)) * 100
    gz = ga * (keep[:, None] * keep[None, :])
    for energy in (0.9, 0.99999, 1.0):
        maps = _mapping(ga, gz, _KeptRows(ga, keep), energy)
        c3 = slice(3 * jp, 3 * jp + 3)
        ref_rj = np.stack([ut @ (tmat @ u[c3].T) for u, ut, tmat in maps])
        ref_pred = np.stack([tcw[k] @ ref_rj[k] + mu[k, c3] for k in range(n_m)])
        vals, vecs = _eigh_pairs(ga, gz)
        rj, pred = np.empty((n_m, d, 3)), np.empty((n_m, n_t, 3))
        kern.regress(vals, vecs, ga, keep, 3 * jp, energy, tcw, mu, rj, pred)
        np.testing.assert_allclose(rj, ref_rj, rtol=1e-9, atol=1e-9 * np.abs(ref_rj).max())
        np.testing.assert_allclose(pred, ref_pred, rtol=1e-9, atol=1e-9 * np.abs(ref_pred).max())


@pytest.mark.parametrize("n_b, n_a, inner_b, inner_a", [(3, 4, False, False), (0, 5, True, False),
                                                         (0, 5, False, False), (2, 0, False, True), (0, 0, True, True)])
def test_ramp_and_frames_back_match_the_numpy_reference(kern, n_b, n_a, inner_b, inner_a):
    from markerfill.constraints import ramp_weights
    from markerfill.methods.lwpca.refine import _ramp_members

    rng = np.random.default_rng(9)
    n_m, nt = 3, 25
    pred = rng.normal(size=(n_m, nt + n_b + n_a, 3)) * 20
    t_edge = pred[:, nt:] + rng.normal(size=(n_m, n_b + n_a, 3))
    q, _ = np.linalg.qr(rng.normal(size=(n_m * (nt + 5), 3, 3)))
    rot = q.reshape(n_m, nt + 5, 3, 3)
    c = rng.normal(size=(n_m, nt + 5, 1, 3)) * 500
    offs = []
    for i0, n, inner in ((0, n_b, inner_b), (n_b, n_a, inner_a)):
        if n:
            offs.append((t_edge[:, i0: i0 + n] - pred[:, nt + i0: nt + i0 + n]).mean(axis=1))
        else:
            offs.append(np.zeros((n_m, 3)) if inner else None)
    stack = _ramp_members(pred[:, :nt], offs[0], offs[1], 30.0)
    stack = (np.matmul(stack[:, :, None, :], rot[:, :nt].transpose(0, 1, 3, 2)) + c[:, :nt])[:, :, 0]
    ref_mean = stack.mean(axis=0)
    ref_spread = np.sqrt(((stack - ref_mean) ** 2).sum(axis=2).mean(axis=0))
    use_b, use_a = offs[0] is not None, offs[1] is not None
    wb, wa = ramp_weights(nt, use_b, use_a, 30.0)
    mean, spread = np.empty((nt, 3)), np.empty(nt)
    kern.finish(pred, t_edge, nt, n_b, n_a, wb, wa, use_b, use_a, c, rot, mean, spread)
    np.testing.assert_allclose(mean, ref_mean, rtol=0, atol=1e-10)
    np.testing.assert_allclose(spread, ref_spread, rtol=1e-10, atol=1e-10)


def test_the_path_is_chosen_per_fill_from_its_gaps_and_the_environment(monkeypatch):
    monkeypatch.setenv(kernels.ENV, "numpy")
    assert not kernels.enabled()
    with kernels.for_fill(10 ** 6, 10 ** 6) as used:
        assert used is None and kernels.get() is None
    monkeypatch.setenv(kernels.ENV, "")
    assert kernels.enabled()
    with kernels.for_fill(kernels.MIN_GAPS - 1, 10 ** 6) as used:
        assert used is None  # a light fill: numba not worth loading for it
    with kernels.for_fill(10 ** 6, kernels.MIN_FRAMES - 1) as used:
        assert used is None  # a short trial: its pieces have few rows
    with kernels.for_fill(kernels.MIN_GAPS, kernels.MIN_FRAMES) as used:
        assert used is not None and kernels.get() is used
    assert kernels.get() is None
    monkeypatch.setenv(kernels.ENV, "numba")
    with kernels.for_fill(1, 1) as used:
        assert used is not None


def _both_ways(monkeypatch, gappy, **options):
    monkeypatch.setenv(kernels.ENV, "numpy")
    ref, _ = fill(gappy, "lwpca", **options)
    monkeypatch.setenv(kernels.ENV, "numba")  # (on every fill, whatever its number of gaps)
    got, _ = fill(gappy, "lwpca", **options)
    return ref.positions, got.positions


def test_fills_agree_with_the_numpy_path_and_keep_observed_samples(monkeypatch):
    truth = make_trial(n_frames=3000, seed=5)
    gappy, mask = punch_gaps(truth, 24, 20, 120, rng=5)
    ref, got = _both_ways(monkeypatch, gappy)
    observed = ~np.isnan(gappy.positions)
    assert np.array_equal(got[observed], gappy.positions[observed])  # bit for bit
    np.testing.assert_array_equal(np.isnan(got), np.isnan(ref))
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-6)  # mm


def test_real_trial_fills_agree_with_the_numpy_path(monkeypatch):
    trial = markerfill.load(shared_file("cmu/135_02.c3d"))
    gappy, mask = punch_gaps(trial, 16, 20, 120, rng=6)
    ref, got = _both_ways(monkeypatch, gappy)
    assert np.array_equal(np.isnan(got), np.isnan(ref))
    assert np.abs(got - ref)[mask[..., None].repeat(3, axis=2) & ~np.isnan(ref)].max() < 1e-6  # mm


def test_kernels_are_not_imported_at_start_up():
    code = "import sys, markerfill; markerfill.fill; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_reports_say_which_path_the_fills_take(monkeypatch):
    monkeypatch.setenv(kernels.ENV, "numpy")
    assert "NumPy" in kernels.describe()
    monkeypatch.delenv(kernels.ENV)
    assert f"{kernels.MIN_GAPS} gaps or more on {kernels.MIN_FRAMES} frames" in kernels.describe()
    monkeypatch.setenv(kernels.ENV, "numba")
    assert "every fill" in kernels.describe()


@pytest.mark.parametrize("degenerate", [False, True])
def test_piece_frames_match_the_numpy_path(kern, degenerate):
    """A piece's members through the compiled path and through NumPy (also where a reference
    triangle collapses: the NumPy path's general fit mends it in both)."""
    from markerfill.methods import get_method
    from markerfill.methods.lwpca.local_frames import _piece_frames

    rng = np.random.default_rng(10)
    x = rng.normal(size=(200, 6, 3)) * 100.0 + 400.0  # training rows: predictors, then the gap marker 5
    test = rng.normal(size=(12, 6, 3)) * 100.0 + 400.0
    for arr in (x, test):  # markers 0 and 1 move rigidly with the gap marker: the first two members' references
        arr[:, 0] = arr[:, 5] + [30.0, 0.0, 0.0] + rng.normal(size=(arr.shape[0], 3)) * 0.1
        arr[:, 1] = arr[:, 5] + [0.0, 40.0, 0.0] + rng.normal(size=(arr.shape[0], 3)) * 0.1
    if degenerate:
        x[30, 1] = x[30, 0]  # two markers on one point: every triangle with both has no plane
    p = get_method("lwpca")._params()
    with np.errstate(invalid="ignore", divide="ignore"):
        ref = _piece_frames(x, test, 10, 5, np.arange(6), p, {})
        with kernels.for_fill(kernels.MIN_GAPS, kernels.MIN_FRAMES):
            got = _piece_frames(x, test, 10, 5, np.arange(6), p, {})
    for a, b in zip(ref[:2], got[:2]):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-9)
    for a, b in zip(ref[2], got[2]):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
    assert np.isfinite(got[0]).all()
    both = np.concatenate([x, test])
    c, rot = np.empty((3, both.shape[0], 1, 3)), np.empty((3, both.shape[0], 3, 3))
    order = [0, 1, 2, 3]  # (sets (0,1,2), (0,1,3), (0,2,3) of the ranks: markers 0 and 1 first)
    idx = np.array([[0, 1, order[2]], [0, 1, order[3]], [0, order[2], order[3]]])
    with np.errstate(invalid="ignore", divide="ignore"):
        bad = kern.plane_fit(both, idx, 0, c, rot, np.empty((3,) + both.shape))
    assert (bad > 0) == degenerate


# -- the exact kernels (markerfill.exact_kernels): NumPy's bits wherever numba is loaded -------
def _grounded_both_ways(pos, usable):
    from markerfill import _exact_compiled
    from markerfill.constraints import GROUNDED_MAX_ROWS, GroundedRanges

    g = GroundedRanges(pos, usable)
    n = pos.shape[1]
    for marker in range(n):
        rows = np.flatnonzero(g.obs[:, marker])
        rows = rows[:: -(-rows.size // GROUNDED_MAX_ROWS)] if rows.size > GROUNDED_MAX_ROWS else rows
        want, want_count = g._tables(marker, rows)
        got, count = np.empty((3, n)), np.empty(n, dtype=np.int64)
        _exact_compiled.grounded_columns(g.pos, g.obs, marker, rows, np.empty((rows.size, n)), count,
                                          got[1], got[2], got[0])
        assert np.array_equal(got.view(np.int64), want.view(np.int64)), marker  # bit for bit, inf and NaN too
        assert np.array_equal(count, want_count)


def test_grounded_tables_compiled_are_numpys_bits(kern):
    rng = np.random.default_rng(7)
    pos = rng.normal(size=(5000, 9, 3)) * 40.0 + rng.normal(size=(1, 9, 3)) * 300.0
    pos[rng.random((5000, 9)) < 0.3] = np.nan  # gaps
    pos[:, 4] = np.nan  # a marker never seen
    pos[:40, 2] = np.nan  # a marker seen with the others in fewer frames
    pos[100, 3, 1] = np.inf  # an infinite coordinate (observed by the NaN rule: NaN distances)
    pos[200:, 6] = pos[200:, 5] + 25.0  # a rigid pair
    usable = np.ones(9, bool)
    usable[7] = False  # a marker that does not count
    _grounded_both_ways(pos, usable)
    _grounded_both_ways(pos[:3], usable)  # fewer rows than two together
    trial = markerfill.load(shared_file("gait/Eb015pr.c3d")).in_mm()
    _grounded_both_ways(trial.positions, trial.fillable)


def test_exact_kernels_only_where_numba_is_loaded(monkeypatch, kern):
    from markerfill import exact_kernels

    assert exact_kernels.get() is not None  # (loaded by the fixture)
    monkeypatch.setenv(kernels.ENV, "numpy")
    assert exact_kernels.get() is None  # the reference path asked for
    monkeypatch.delenv(kernels.ENV)
    monkeypatch.setattr(kernels, "_loaded", None)
    assert exact_kernels.get() is None  # not loaded yet: never loaded for these alone
    code = ("import sys, markerfill; from markerfill import exact_kernels; "
            "print(exact_kernels.get(), 'numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["None", "False"]


def _kernels_loaded_here():
    from markerfill import exact_kernels

    return kernels.loaded(), exact_kernels.get() is not None


def test_batch_workers_have_the_kernels_loaded(monkeypatch):
    monkeypatch.delenv(kernels.ENV, raising=False)
    from markerfill import batch

    with batch.LocalExecutor(1) as ex:
        assert ex.submit(_kernels_loaded_here).result() == (True, True)


def test_fills_are_the_same_with_the_exact_kernels(monkeypatch, kern):
    trial = markerfill.load(shared_file("cmu/85_02.c3d"))
    gappy, _ = punch_gaps(trial, 8, 10, 300, rng=8)
    got, rep = fill(gappy, "lwpca")
    monkeypatch.setattr(kernels, "_loaded", False)  # the NumPy checks
    ref, rep_ref = fill(gappy, "lwpca")
    assert np.array_equal(got.positions, ref.positions, equal_nan=True)
    assert [o.status for o in rep.outcomes] == [o.status for o in rep_ref.outcomes]


def _ranges_bits(r):
    import dataclasses

    out = []
    for f in dataclasses.fields(r):
        v = getattr(r, f.name)
        out.append(v.view(np.int64).tobytes() if isinstance(v, np.ndarray) and v.dtype.kind == "f"
                   else (v.tobytes() if isinstance(v, np.ndarray) else np.float64(v).tobytes()))
    return out


def test_observed_ranges_compiled_are_numpys_bits(monkeypatch, kern):
    from markerfill.constraints import observed_ranges

    rng = np.random.default_rng(9)
    pos = rng.normal(size=(3000, 8, 3)) * 40.0 + rng.normal(size=(1, 8, 3)) * 300.0
    pos[rng.random((3000, 8)) < 0.25] = np.nan
    pos[:, 5] = pos[:, 4] + 30.0  # a rigid pair
    pos[50, 2, 0] = np.inf  # an infinite coordinate: observed, its steps and distances not finite
    pos[:, 7] = np.nan  # never seen
    trial = markerfill.load(shared_file("cmu/85_02.c3d")).in_mm()
    usable = np.ones(8, bool)
    usable[3] = False
    for p, use, markers in ((pos, usable, [0, 2, 4]), (pos, None, None), (pos[:1], None, None),
                            (trial.positions, trial.fillable, [1, 5, 9])):
        got = _ranges_bits(observed_ranges(p, use, markers=markers))
        monkeypatch.setattr(kernels, "_loaded", False)  # the NumPy code
        want = _ranges_bits(observed_ranges(p, use, markers=markers))
        monkeypatch.setattr(kernels, "_loaded", kern)
        assert got == want


def test_distance_stats_compiled_are_numpys_bits(monkeypatch, kern):
    from markerfill.skeleton import distance_stats

    rng = np.random.default_rng(10)
    pos = rng.normal(size=(2000, 7, 3)) * 40.0 + rng.normal(size=(1, 7, 3)) * 300.0
    pos[rng.random((2000, 7)) < 0.2] = np.nan
    pos[30, 1, 2] = np.nan  # one coordinate missing: the sample is missing
    pos[:, 6] = np.nan  # never seen
    pos[70, 3, 0] = np.inf  # an infinite coordinate: its pairs' sums not finite, as in NumPy
    pairs = rng.random((7, 7)) < 0.4
    trial = markerfill.load(shared_file("gait/Eb015pr.c3d")).in_mm()
    cases = [(pos, {}), (pos, {"pairs": pairs}), (pos, {"rows": np.arange(0, 2000, 3)}), (pos, {"chunk": 5}),
             (trial.positions, {})]
    for p, options in cases:
        with np.errstate(invalid="ignore"):  # (inf - inf: NaN either way, NumPy's warning)
            got = distance_stats(p, **options)
            monkeypatch.setattr(kernels, "_loaded", False)  # the NumPy code
            want = distance_stats(p, **options)
        monkeypatch.setattr(kernels, "_loaded", kern)
        for g, w in zip(got, want):
            assert np.array_equal(g.view(np.int64), w.view(np.int64))


def test_sample_masks_and_copies_compiled_are_numpys_bits(monkeypatch, kern):
    from markerfill.constraints import HARD_LIMIT_MM, hard_guard
    from markerfill.trial import all_nan_mask, copy_samples, finite_mask, missing_mask

    rng = np.random.default_rng(11)
    v = rng.normal(size=(3001, 9, 3)) * 500.0
    v[rng.random(v.shape) < 0.05] = np.nan
    v[rng.random(v.shape[:2]) < 0.1] = np.nan
    v[5, 1, 2], v[6, 2, 0], v[7, 3, 1] = np.inf, -np.inf, 2 * HARD_LIMIT_MM
    v[8, 4] = [0.0, -0.0, 0.0]
    where = rng.random(v.shape[:2]) < 0.5
    src = rng.normal(size=v.shape)
    src[0, 0, 0] = -0.0

    def run():
        masks = [missing_mask(x) for x in (v, v[::2], v[:, ::-1])]
        masks += [finite_mask(v), hard_guard(v), all_nan_mask(v)]
        copies = []
        for value in (src, np.nan, 0.0):
            got = v.copy()
            copy_samples(got, value, where)
            copies.append(got.view(np.int64).copy())
        return masks, copies

    got = run()
    monkeypatch.setattr(kernels, "_loaded", False)  # the NumPy code
    want = run()
    for g, w in zip(got[0] + got[1], want[0] + want[1]):
        assert g.dtype == w.dtype and np.array_equal(g, w)
