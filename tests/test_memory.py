"""Peak memory of the trial-wide passes and of whole fills (issue 15: <= 3x the positions array).

tracemalloc counts numpy's buffers, so a peak is a deterministic property of the code path on a
fixed (seeded) trial; each function runs once before it is measured, so lazy imports and
first-use caches are not counted.  The bounds are ratios to ``positions.nbytes``.
"""

import tracemalloc
import warnings

import numpy as np
import pytest

import markerfill
from markerfill import acceptance, constraints
from markerfill.acceptance import Piece
from markerfill.bench import speed
from markerfill.gaps import find_gaps
from markerfill.methods import get_method
from markerfill.synthetic import punch_gaps


def _peak(fn, *args, **kwargs):
    """(result, peak bytes) of one call, after a warm-up call."""
    fn(*args, **kwargs)
    tracemalloc.start()
    try:
        out = fn(*args, **kwargs)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return out, peak


@pytest.fixture(scope="module")
def short():
    """2 000 frames x 41 markers, 8 gaps of 100 frames (bench.speed's ``markers`` 41)."""
    return speed.make_case("markers", 41)[0]


def test_observed_ranges_stays_a_fraction_of_the_positions(short):
    pos = short.positions
    _, peak = _peak(constraints.observed_ranges, pos, short.fillable, markers=[0, 5, 9])
    assert peak < 1.0 * pos.nbytes  # blocks of at most an eighth of the trial; was 7.4x


def test_grounded_ranges_and_distances_without_3d_temporaries(short):
    pos = short.positions
    _, peak = _peak(lambda: constraints.GroundedRanges(pos, short.fillable)._of(3))
    assert peak < 1.5 * pos.nbytes  # was 3.4x
    d, peak = _peak(constraints.distances_to, pos, 7)
    assert d.tobytes() == np.linalg.norm(pos - pos[:, 7:8], axis=2).tobytes()  # the same bits
    assert peak < 0.8 * pos.nbytes  # the result and one scratch array of (frames, markers)


@pytest.mark.parametrize("method, bound", [("pchip", 3.0), ("pca-r2", 3.0), ("lwpca", 3.0)])
def test_fill_peak(short, method, bound):
    """The whole fill, output copy included (lwpca on a trial this short: its pieces train on
    every row of the trial; 4.8x before issue 15's memory work, 3.4x before its members' frames
    were fitted one at a time and its Gram taken from the rows scaled in place: ~2.7x)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, peak = _peak(markerfill.fill, short, method)
    assert peak < bound * short.positions.nbytes


@pytest.fixture(scope="module")
def heavy():
    """26 markers, 1 500 frames, 60 gaps of 10-240 frames: markers observed in < 75 % of the
    frames, so the acceptance step's fewer-predictors re-run has predictors to drop."""
    trial = punch_gaps(speed._bodies(26, 1500, 5), 60, 10, 240, rng=5)[0]
    seen = (~trial.missing).mean(axis=0)
    assert (seen < acceptance.WELL_OBSERVED).any() and (seen >= acceptance.WELL_OBSERVED).any()
    return trial


@pytest.mark.parametrize("case, method", [("heavy", "lwpca"), ("heavy", "pca-r2"), ("whole_frames", "lwpca")])
def test_fewer_predictors_reads_the_context_in_place(case, method, request):
    """The re-run on the checks' context gives the values of the re-run on a copy, leaves the
    context as it was (lwpca writes its whole frames' estimates into it as its scratch, and they
    are taken out again), and costs most of a positions array less."""
    meth = get_method(method)
    trial = request.getfixturevalue(case)
    if case == "whole_frames":  # (a marker seen in 40 % of the frames: one the re-run drops)
        pos = trial.positions.copy()
        pos[200:1400, 0] = np.nan
        trial = markerfill.Trial.from_array(pos, trial.labels, rate=trial.rate)
    trial = trial.mm_view()
    seen = (~trial.missing).mean(axis=0)
    gaps = [g for g in find_gaps(trial) if seen[g.marker] >= acceptance.WELL_OBSERVED][:3]
    assert gaps
    pieces = [(g, Piece(g.first, g.last, method)) for g in gaps]
    rng = np.random.default_rng(0)
    ctx = np.where(trial.missing[:, :, None], rng.normal(size=trial.positions.shape), trial.positions)
    before = ctx.copy()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        (copied, copied_err), peak_copy = _peak(acceptance._fewer_predictors, trial, pieces, meth, ())
        (inplace, inplace_err), peak_ctx = _peak(acceptance._fewer_predictors, trial, pieces, meth, (), ctx=ctx)
    assert ctx.tobytes() == before.tobytes()
    for g, p in pieces:
        rows = slice(p.first, p.last + 1)
        assert inplace[rows, g.marker].tobytes() == copied[rows, g.marker].tobytes()
        assert np.isfinite(inplace[rows, g.marker]).any()
        if copied_err is not None:
            assert inplace_err[rows, g.marker].tobytes() == copied_err[rows, g.marker].tobytes()
    # the copy (1x) saved, less the samples kept aside (the missing ones: 19 % here)
    assert peak_ctx < peak_copy - 0.6 * trial.positions.nbytes


@pytest.mark.parametrize("method", ["lwpca", "pca-r2"])
def test_fill_pieces_is_the_fill(heavy, method):
    meth = get_method(method)
    trial = heavy.mm_view()
    gaps = list(find_gaps(trial))[::7]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        full = meth.fill(trial, gaps)
        values, errors = meth.fill_pieces(trial, gaps)
    assert (errors is None) == (full.confidence is None)
    for i, (g, v) in enumerate(zip(gaps, values)):
        assert v.tobytes() == full.positions[g.first: g.stop, g.marker].tobytes()
        if errors is not None:
            assert errors[i].tobytes() == full.confidence[g.first: g.stop, g.marker].tobytes()
    assert np.isfinite(np.concatenate(values)).any()


@pytest.fixture(scope="module")
def whole_frames(short):
    """The short trial with three runs of 40 frames where no marker is observed, besides its gaps."""
    pos = short.positions.copy()
    for a in (300, 900, 1500):
        pos[a: a + 40] = np.nan
    return markerfill.Trial.from_array(pos, short.labels, rate=short.rate)


def test_whole_frame_regressor_peak(whole_frames):
    """The frame regressor (Eq. 11-14) reads the trial's columns in place and sums its windows'
    Gram block by block: 10.3x before issue 15's memory work, ~2.4x after, ~1.37x once its
    blocks are blocks of columns and lags too (its output, 1x, included)."""
    from markerfill.methods.frames import fill_whole_frames

    est, peak = _peak(fill_whole_frames, whole_frames, [(300, 339), (900, 939), (1500, 1539)])
    assert np.isfinite(est[300:340]).all() and np.isnan(est[:300]).all()
    assert peak < 2.0 * whole_frames.positions.nbytes


def test_lwpca_peak_with_whole_frame_gaps(whole_frames):
    """lwpca with whole frames missing writes the regressor's estimates straight into its
    predictors' copy, which then becomes the output (12.8x before, ~3.9x after, ~2.59x with the
    regressor's blocks and that copy as the output)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, peak = _peak(markerfill.fill, whole_frames, "lwpca")
    assert peak < 3.0 * whole_frames.positions.nbytes


# -- the tiny c3d-org trials (77-580 KB of positions): arrays that do not scale with the frames
TINY = ["c3d-org/sample09/PlugInC3D.c3d", "c3d-org/sample10/TYPE-2.C3D", "c3d-org/sample02/pc_real.c3d"]
#: ... and those whose lwpca peak was above 3x until the frame regressor's and the re-run's
#: (docs/speed.md, "Ninth stop"): 114 markers, 52 % missing, unlabelled points; whole frames
#: (60-70 % missing, a 188-frame window with no complete column); 35 % missing
TINY_MORE = ["c3d-org/sample04/sub_labels.c3d", "c3d-org/sample06/MACsample.c3d",
             "c3d-org/sample10/type-2a.c3d", "c3d-org/sample28/dynamic.C3D"]


def _tiny(relative: str):
    from conftest import conformance_file

    return speed.make_case("file", str(conformance_file(relative)))[0]


@pytest.mark.parametrize("relative", TINY)
@pytest.mark.parametrize("method", ["pca-r2", "pchip"])
def test_tiny_trial_fill_peak(relative, method):
    """pca-r2 and pchip <= 3x on the c3d-org trials, the output included (pca-r2 was 3.3-3.7x on
    TYPE-2 and pc_real: the rigid fallback's nanstd copy, its gathers, R copied for the second
    SVD, per-marker tables with int64 counts and orders, numpy's buffers for broadcast operands)."""
    trial = _tiny(relative)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, peak = _peak(markerfill.fill, trial, method)
    assert peak < 3.0 * trial.positions.nbytes


@pytest.mark.parametrize("relative", TINY + TINY_MORE)
def test_tiny_trial_lwpca_peak(relative):
    """lwpca <= 3x on the c3d-org trials, the output included: ~2.72x, ~2.74x, ~2.95x (was 3.6x,
    4.1x, 4.4x before issue 15's memory work; 2.75x, 2.97x, 3.86x before the re-run's).  On
    pc_real (89 frames x 36 markers) the peak is the acceptance step's re-run with fewer
    predictors, beside the checks' context (1x) and its confidence (0.33x): the checks' tables
    are dropped for it, its skeleton's (markers, markers) tables freed as read, and a piece's
    members gather its rows again instead of holding them (docs/speed.md, "Tiny trials' peak
    memory")."""
    trial = _tiny(relative)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, peak = _peak(markerfill.fill, trial, "lwpca")
    assert peak < 3.0 * trial.positions.nbytes


@pytest.mark.parametrize("relative", TINY[1:])
def test_lwpca_short_trial_paths_are_the_plain_ones(relative, monkeypatch):
    """The re-run's pieces on a short trial (fill_pieces), gathered again per member
    and marker by marker (plan._SHORT_GATHER_SHARE): the fill,
    outcomes and pieces' values of the paths that hold and fancy-index their rows, bit for bit."""
    from markerfill.methods.lwpca import plan

    trial = _tiny(relative).mm_view()
    gaps = list(find_gaps(trial))
    meth = get_method("lwpca")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        got = markerfill.fill(trial, "lwpca")
        got_pieces = meth.fill_pieces(trial, gaps[::2])
        monkeypatch.setattr(plan, "_SHORT_GATHER_SHARE", 0)
        want = markerfill.fill(trial, "lwpca")
        want_pieces = meth.fill_pieces(trial, gaps[::2])
    assert got[0].positions.tobytes() == want[0].positions.tobytes()
    assert [(o.status, o.filled, [(p.first, p.last, p.model, p.reason) for p in o.pieces or []])
            for o in got[1].outcomes] == [(o.status, o.filled, [(p.first, p.last, p.model, p.reason)
                                                                 for p in o.pieces or []]) for o in want[1].outcomes]
    for a, b in zip(got_pieces[0] + got_pieces[1], want_pieces[0] + want_pieces[1]):
        assert a.tobytes() == b.tobytes()
    assert np.isfinite(np.concatenate(got_pieces[0])).any()


def test_gather_by_marker_is_the_fancy_index(monkeypatch):
    """``_StackedRows.gather`` marker by marker: the values and layout of the single fancy index."""
    from markerfill.methods.lwpca import plan

    rng = np.random.default_rng(6)
    pos = rng.normal(size=(60, 9, 3))
    window = pos[20:50]
    chunks = plan._Chunks([(pos[0:20], np.arange(20) - 20)])
    chunks.own_starts = [0]
    rows = plan._StackedRows(chunks, window, trial_rows=(pos, 20))
    rows.lean = True
    at, cols = np.array([3, 7, 21, 22, 40, 49]), np.array([1, 4, 8])
    monkeypatch.setattr(plan, "_SHORT_GATHER_SHARE", 10**9)
    by_marker = rows.gather(at, cols)
    monkeypatch.setattr(plan, "_SHORT_GATHER_SHARE", 0)
    fancy = rows.gather(at, cols)
    assert by_marker.strides == fancy.strides and by_marker.tobytes() == fancy.tobytes()
    assert fancy.tobytes() == rows.whole()[np.ix_(at, cols)].tobytes()


def test_distance_rows_read_as_the_table():
    from markerfill.methods.lwpca.method import _DistanceRows

    table = np.random.default_rng(7).random((12, 12))
    rows = _DistanceRows(table, [2, 5, 11])
    cols = np.array([0, 3, 5])
    mask = np.arange(12) % 3 == 0
    for j in (2, 5, 11):
        assert rows[j].tobytes() == table[j].tobytes()
        assert rows[j, cols].tobytes() == table[j, cols].tobytes()
        assert rows[np.int64(j), mask].tobytes() == table[j, mask].tobytes()


def test_grounded_ranges_release_rebuilds_the_same(short):
    """GroundedRanges.release drops its tables and observed mask; asked again, the same values."""
    grounded = constraints.GroundedRanges(short.positions, short.fillable)
    obs = grounded.obs.copy()
    before = [tuple(a.tobytes() for a in grounded._of(m)) for m in (0, 7, 40)]
    ranked = [grounded.ranked(m, 30).tobytes() for m in (0, 7, 40)]
    reach = grounded.reach(7, np.array([1, 5, 40]), other=3).tobytes()
    grounded.release()
    assert grounded._obs is None and not grounded._cache
    assert [tuple(a.tobytes() for a in grounded._of(m)) for m in (0, 7, 40)] == before
    assert [grounded.ranked(m, 30).tobytes() for m in (0, 7, 40)] == ranked
    assert grounded.reach(7, np.array([1, 5, 40]), other=3).tobytes() == reach
    assert np.array_equal(grounded.obs, obs)


def test_masked_spread_is_nanstd():
    """The rigid fallback's spreads worked out in place: the bits of np.nanstd over the rows
    where both markers are seen, for every column seen at least once."""
    rng = np.random.default_rng(3)
    for n_rows, n_cols in [(7, 1), (33, 2), (199, 13), (2000, 41)]:
        d = rng.normal(size=(n_rows, n_cols)) * 10.0 ** rng.uniform(-2, 3, size=n_cols)
        seen = rng.random((n_rows, n_cols)) < rng.uniform(0.05, 1.0, size=n_cols)
        count = seen.sum(axis=0)
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore")
            want = np.nanstd(np.where(seen, d, np.nan), axis=0)
            got = constraints.spread_in_place(d.copy(), ~seen, count)
        assert got[count > 0].tobytes() == want[count > 0].tobytes()


def test_rows_of_is_the_double_gather():
    """``_rows_of(pos, rows, cols)``: the values and the memory layout of ``pos[rows][:, cols]``
    (what the rotations computed from it round by), without the (rows, markers, 3) gather."""
    rng = np.random.default_rng(4)
    pos = rng.normal(size=(300, 86, 3))
    for rows in (np.arange(300), np.array([299]), np.flatnonzero(rng.random(300) < 0.4)):
        cols = rng.choice(86, size=3, replace=False)
        want = pos[rows][:, cols]
        got = acceptance._rows_of(pos, rows, cols)
        assert got.shape == want.shape and got.strides == want.strides and got.tobytes() == want.tobytes()


def test_column_counts_and_blocked_distances(short):
    pos = short.positions
    mask = short.missing
    assert np.array_equal(constraints.column_counts(mask), np.count_nonzero(mask, axis=0))
    big = np.zeros((4000, 41), bool)  # above 2**17 entries: numpy's own count
    big[::3, 5] = True
    assert np.array_equal(constraints.column_counts(big), np.count_nonzero(big, axis=0))
    tiny = pos[:40]  # blocks of 16 frames: the same bits as the norm
    assert constraints.distances_to(tiny, 2).tobytes() == np.linalg.norm(tiny - tiny[:, 2:3], axis=2).tobytes()


def _grounded_reference(pos, obs, marker):
    """GroundedRanges' statistics of one marker as they were computed before its tables were
    made compact (two (rows, markers) arrays, numpy's own counts and masked copies)."""
    rows = np.flatnonzero(obs[:, marker])
    both = obs[rows]
    both[:, marker] = False
    at = pos[rows]
    d = np.linalg.norm(at - at[:, marker: marker + 1], axis=2)
    apart = ~both
    np.copyto(d, 0.0, where=apart)
    count = np.count_nonzero(both, axis=0)
    mean = d.sum(axis=0) / np.maximum(count, 1)
    tmp = d - mean
    np.copyto(tmp, 0.0, where=apart)
    tmp *= tmp
    spread = np.where(count >= 2, np.sqrt(tmp.sum(axis=0) / np.maximum(count, 1)), np.inf)
    hi = np.where(count > 0, d.max(axis=0, initial=-np.inf), -np.inf)
    lo = np.where(apart, np.inf, d).min(axis=0, initial=np.inf)
    return spread, lo, hi, count, np.argsort(spread, kind="stable")


def test_grounded_ranges_compact_tables_keep_their_bits(short):
    gappy = speed.make_case("session", 800)[0].select_frames(0, 3000)
    for trial in (short, gappy):
        grounded = constraints.GroundedRanges(trial.positions, trial.fillable)
        for m in range(0, trial.n_markers, 3):
            spread, lo, hi, count, order = _grounded_reference(trial.positions, grounded.obs, m)
            got = grounded._of(m)
            for a, b in zip(got[:3], (spread, lo, hi)):
                assert a.tobytes() == b.tobytes()
            assert np.array_equal(got[3], count)
            assert np.array_equal(grounded.ranked(m, 1), order[(count[order] >= 1) & np.isfinite(spread[order])])


class _WholeArrays:
    """Stands in for lwpca's ``_GapRows``: trial-sized arrays written directly, as the fill
    wrote them before its run buffers (the reference the buffers must reproduce bit for bit)."""

    shape = (0, 0)  # (frames, markers) of the trial, set by the test

    def __init__(self, layout, tail):
        self.arr = np.full((*self.shape, *tail), np.nan)

    layout = staticmethod(lambda gaps, miss: None)

    def rows(self, p0, p1):
        return self.arr[p0:p1]

    def write_into(self, out, keep=None):
        if keep is None:
            out[...] = self.arr
        else:  # (where ``out`` keeps its own values: the whole frames' fills)
            np.copyto(out, self.arr, where=~keep.reshape(*keep.shape, *([1] * (self.arr.ndim - 2))))

    def put_into(self, gaps, arrays):
        for g, v in zip(gaps, arrays):
            src = self.arr[g.first: g.stop, g.marker]
            np.copyto(v, src, where=~np.isnan(src))


@pytest.mark.parametrize("case", ["heavy", "whole_frames", "tiny"])
def test_lwpca_run_buffers_are_the_direct_fill(case, heavy, whole_frames, monkeypatch):
    """lwpca's refined windows write into buffers of the runs of missing samples that hold the
    gaps, the output made after the pieces: the same fill, confidence and pieces' values as
    writing into trial-sized arrays throughout."""
    from markerfill.methods.lwpca import method as lw

    trial = {"heavy": heavy, "whole_frames": whole_frames}.get(case)
    if trial is None:
        trial = _tiny(TINY[1])
    trial = trial.mm_view()
    gaps = list(find_gaps(trial))
    meth = get_method("lwpca")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        got = meth.fill(trial, gaps)
        got_pieces = meth.fill_pieces(trial, gaps[::3])
        _WholeArrays.shape = trial.positions.shape[:2]
        monkeypatch.setattr(lw, "_GapRows", _WholeArrays)
        want = meth.fill(trial, gaps)
        want_pieces = meth.fill_pieces(trial, gaps[::3])
    assert got.positions.tobytes() == want.positions.tobytes()
    assert got.confidence.tobytes() == want.confidence.tobytes()
    assert np.isfinite(got.positions).any()
    for a, b in zip(got_pieces[0] + got_pieces[1], want_pieces[0] + want_pieces[1]):
        assert a.tobytes() == b.tobytes()
