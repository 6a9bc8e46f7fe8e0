"""markerfill: recover missing markers in optical motion-capture data.

The Python API::

    import markerfill
    trial = markerfill.load("walk.c3d")
    gaps = markerfill.find_gaps(trial)
    filled, report = markerfill.fill(trial, method="lwpca")
    markerfill.save(filled, "walk_filled.c3d")
"""

from importlib.metadata import PackageNotFoundError, version as _version

from .filling import FillReport, fill
from .gaps import Gap, GapReport, find_gaps
from .io import load, save
from .methods import available_methods, get_method
from .trial import Trial, TrialError

try:
    __version__ = _version("markerfill")
except PackageNotFoundError:  # running from a source tree without install
    __version__ = "0.0.0+unknown"

__all__ = [
    "Trial",
    "TrialError",
    "Gap",
    "GapReport",
    "FillReport",
    "load",
    "save",
    "fill",
    "find_gaps",
    "available_methods",
    "get_method",
    "__version__",
]
