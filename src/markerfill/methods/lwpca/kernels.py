"""When lwpca uses compiled kernels: the optional ``fast`` extra (numba, :mod:`._compiled`).

A piece's members each express its rows in a frame fitted to three reference markers, row by
row (:mod:`.local_frames`), then are de-meaned, weighed, mapped and turned back.  In NumPy
that is ~20 passes over each row and ~100 small calls a piece; the kernels do the frame fit
and the change of frame in one pass per row, and the rest in a few, which is most of what
separated a piece from its linear-algebra floor (issue 15, per-gap cost).  The Grams and
``eigh`` stay with BLAS / LAPACK.

The NumPy code stays the reference, and the path taken without numba.  The kernels follow its
formulas operation by operation; sums and products run in another order, so their values
agree with it to rounding (~1e-9 mm on a fill), not bit for bit, and every discrete choice
(neighbours, ranks, rows) is made by the same code on the same bits.  A fill uses them when it
has :data:`MIN_GAPS` gaps or more on a trial of :data:`MIN_FRAMES` frames or more (below, loading
numba, ~0.5 s a process, costs more than they save: a short trial's pieces have few rows), decided
from the fill alone; ``MARKERFILL_KERNELS=numpy`` / ``numba`` overrides.  numba is imported on
the first fill that uses them, never at start-up.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import warnings

#: environment variable: "numpy" never uses the kernels, "numba" uses them on every fill,
#: unset (or "auto") on heavy fills (:data:`MIN_GAPS`, :data:`MIN_FRAMES`)
ENV = "MARKERFILL_KERNELS"

#: fills of fewer gaps keep the NumPy path: loading numba costs ~0.5 s once per process (~5 s the
#: first time it compiles the kernels on a machine), the kernels save ~3 ms per gap of a long trial
MIN_GAPS = 64
#: ... on trials of fewer frames too (~1.5 us saved per training row of a piece; a piece of a
#: short trial has few): PlugInC3D (281 frames, 104 gaps) took 0.72 s, 1.26 s with the kernels
MIN_FRAMES = 2000

_loaded: object = None  # None: not tried yet; False: unavailable; else the namespace
_active: contextvars.ContextVar = contextvars.ContextVar("markerfill_lwpca_kernels", default=None)


def _mode() -> str:
    return os.environ.get(ENV, "").strip().lower() or "auto"


def load():
    """The compiled kernels (the module :mod:`._compiled`), imported on the first call;
    None where numba is absent, fails to compile, or ``MARKERFILL_KERNELS=numpy``."""
    global _loaded
    if _mode() == "numpy":
        return None
    if _loaded is None:
        try:
            _loaded = _compile()
        except ImportError:
            _loaded = False
        except Exception as exc:  # a numba that cannot compile here: the reference path
            warnings.warn(f"markerfill: numba kernels unavailable ({exc}); using the NumPy path",
                          RuntimeWarning, stacklevel=2)
            _loaded = False
    return _loaded or None


def loaded() -> bool:
    """Whether numba's kernels are loaded in this process already (imports nothing): where they
    are, the kernels that give NumPy's bits (:mod:`markerfill.exact_kernels`)
    are used on every fill, at no cost of loading."""
    return bool(_loaded) and _mode() != "numpy"


def enabled() -> bool:
    """Whether numba's kernels can be used here (installed, compiled, not switched off)."""
    return load() is not None


@contextlib.contextmanager
def for_fill(n_gaps: int, n_frames: int):
    """Within: :func:`get` gives the kernels where this fill (of ``n_gaps`` gaps on a trial of
    ``n_frames`` frames) uses them (:data:`ENV`, :data:`MIN_GAPS`, :data:`MIN_FRAMES`), else
    None.  Decided per fill, from the fill alone, so that the same fill always takes the same
    path whatever the process filled before."""
    mode = _mode()
    use = mode == "numba" or (mode != "numpy" and n_gaps >= MIN_GAPS and n_frames >= MIN_FRAMES)
    token = _active.set(load() if use else None)
    try:
        yield _active.get()
    finally:
        _active.reset(token)


def get():
    """The kernels the current fill uses (:func:`for_fill`), or None: the NumPy path."""
    return _active.get()


def describe() -> str:
    """Which path lwpca's local frames take here, in words (for benchmark reports); imports
    nothing."""
    from importlib import metadata

    mode = _mode()
    try:
        version = metadata.version("numba")
    except metadata.PackageNotFoundError:
        return "lwpca kernels: NumPy (numba not installed)"
    if mode == "numpy":
        return f"lwpca kernels: NumPy ({ENV}=numpy; numba {version} installed)"
    when = "every fill" if mode == "numba" else f"fills of {MIN_GAPS} gaps or more on {MIN_FRAMES} frames or more"
    return f"lwpca kernels: numba {version} on {when}"


def _compile():
    from . import _compiled  # (numba imported here; the kernels compiled or read from its cache when first called)

    return _compiled
