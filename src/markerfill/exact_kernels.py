"""numba kernels that give NumPy's bits: where they run changes no result, only its time.

The acceptance step's per-marker tables and observed ranges (:mod:`.constraints`), the
skeleton's distance sums (:mod:`.skeleton`) and a trial's (frames, markers) masks and masked
copies (:mod:`.trial`, the hard guard) pass over every frame of a trial in a few or a few dozen
NumPy calls each; compiled (:mod:`._exact_compiled`) they take one pass and a fraction of the time.
They are used wherever numba's kernels are loaded in the process already
(:mod:`markerfill.methods.lwpca.kernels`: a heavy lwpca fill, or a batch's workers, whose fork
server loads them once), never loaded for themselves: importing numba costs ~0.5 s, more than
they save on one trial.  ``MARKERFILL_KERNELS=numpy`` keeps the NumPy code everywhere.
"""

from __future__ import annotations

import sys

import numpy as np


def get():
    """The exact kernels (the module :mod:`._exact_compiled`) where numba's kernels are loaded
    in this process already; else None (the NumPy code).  Imports nothing else."""
    kernels = sys.modules.get(f"{__package__}.methods.lwpca.kernels")  # (never imported here: a
    # fill of another method pays nothing; where that module is not imported, numba is not loaded)
    if kernels is None or not kernels.loaded():
        return None
    from . import _exact_compiled

    return _exact_compiled


def for_samples(values: np.ndarray):
    """:func:`get` for a (frames, markers, 3) float64 array of samples (the layout the sample
    kernels take); None for any other array, or where numba is not loaded."""
    if values.ndim != 3 or values.shape[-1] != 3 or values.dtype != np.float64:
        return None
    return get()


#: the tests :func:`sample_mask` can make of each sample (see :func:`._exact_compiled.sample_test`)
SAMPLE_TESTS = ("any_nan", "all_nan", "all_finite", "within")


def sample_mask(values: np.ndarray, test: str, limit: float = 0.0) -> np.ndarray | None:
    """The (frames, markers) bool mask of one of :data:`SAMPLE_TESTS` over the samples of
    ``values`` (frames, markers, 3) in one compiled pass ("within": every coordinate in
    [-limit, limit]); None where :func:`for_samples` gives no kernels (the caller's NumPy code,
    the same values)."""
    kern = for_samples(values)
    if kern is None:
        return None
    out = np.empty(values.shape[:-1], bool)
    kern.sample_test(values, SAMPLE_TESTS.index(test), limit, out)
    return out


def warm() -> None:
    """Run every exact kernel once on tiny arrays (where :func:`get` gives them), so that numba's
    machinery and their machine code are loaded before the first trial (a batch's fork server:
    ~0.35 s for the first call in a process, shared by every worker forked from it)."""
    kern = get()
    if kern is None:
        return
    pos, obs = np.zeros((2, 2, 3)), np.ones((2, 2), dtype=bool)
    tables, count = np.empty((3, 2)), np.empty(2, dtype=np.int64)
    kern.grounded_columns(pos, obs, 0, np.arange(2), np.empty((2, 2)), count, tables[1], tables[2], tables[0])
    kern.extent_and_steps(pos, obs, tables[0], tables[1], tables[2, :2])
    kern.neighbour_ranges(pos, obs, np.arange(1), np.zeros((1, 1), dtype=np.intp), np.ones((1, 1), dtype=bool),
                          tables[:1, :1], tables[1:2, :1], np.zeros((1, 1), dtype=np.int64))
    pair = np.zeros(1, dtype=np.intp)
    kern.pair_sums(pos, np.arange(2), pair, pair + 1, np.zeros((3, 2)), np.zeros(2, dtype=np.int64))
    for kind in range(len(SAMPLE_TESTS)):
        kern.sample_test(pos, kind, 1.0, obs)
    kern.copy_where(pos, pos.copy(), obs)
    kern.fill_where(pos, 0.0, obs)
