"""lwpca's stacked training rows (issue 15, memory): the trial's own rows are gathered from its
positions instead of copied, and every gather gives what the stacked copy would."""

import numpy as np

from markerfill import fill
from markerfill.methods.lwpca.plan import _chunks_for, _StackedRows
from markerfill.synthetic import make_trial, punch_gaps


def _case(with_training: bool, order: str = "C"):
    rng = np.random.default_rng(11)
    pos = np.asarray(rng.normal(size=(400, 6, 3)) * 100.0, order=order)
    pos[rng.random((400, 6)) < 0.1] = np.nan
    train = [rng.normal(size=(120, 6, 3))] if with_training else []
    w0, w1 = 150, 190
    chunks = _chunks_for(w1 - w0, w0, w1, train, pos, np.array([0, 2]), 3, True, step=4)
    return pos, w0, w1, chunks


def test_gather_equals_the_stacked_copy_with_and_without_training_chunks():
    for with_training in (False, True):
        for order in ("C", "F"):  # F: not gatherable in place, the stack is built instead
            pos, w0, w1, chunks = _case(with_training, order)
            window = pos[w0:w1]
            rows = _StackedRows(chunks, window, (pos, w0))
            whole = np.concatenate([arr for arr, _ in chunks] + [window])
            assert rows.shape == whole.shape
            assert np.array_equal(rows.observed(), ~np.isnan(whole).any(axis=2))
            # the trial's observed mask handed over: the own rows read from it, the same mask
            seen = _StackedRows(chunks, window, (pos, w0), seen=~np.isnan(pos).any(axis=2))
            assert np.array_equal(seen.observed(), ~np.isnan(whole).any(axis=2))
            rng = np.random.default_rng(3)
            at = np.concatenate([np.sort(rng.choice(whole.shape[0], 60, replace=False)),
                                 np.arange(whole.shape[0] - 5, whole.shape[0])])
            cols = np.array([0, 3, 5])
            got = rows.gather(at, cols)
            assert got.flags.c_contiguous
            assert np.array_equal(got, whole[np.ix_(at, cols)], equal_nan=True)
            assert np.array_equal(rows[at[:7]], whole[at[:7]], equal_nan=True)  # free indexing: the stack


def test_fill_unchanged_by_the_positions_memory_layout():
    """A Fortran-ordered trial goes through the stacked copy, a C-ordered one through gathers:
    the same fill to the bit."""
    trial = make_trial(n_frames=900, seed=4)
    gappy, _ = punch_gaps(trial, 4, 30, 90, rng=2)
    a, _ = fill(gappy, "lwpca")
    f = gappy.copy()
    f.positions = np.asfortranarray(f.positions)
    b, _ = fill(f, "lwpca")
    assert np.array_equal(a.positions, b.positions, equal_nan=True)
