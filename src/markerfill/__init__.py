"""markerfill: recover missing markers in optical motion-capture data.

The Python API::

    import markerfill
    trial = markerfill.load("walk.c3d")
    gaps = markerfill.find_gaps(trial)
    filled, report = markerfill.fill(trial, method="lwpca")
    markerfill.save(filled, "walk_filled.c3d")

    filled_array, report = markerfill.fill(positions)   # a (frames, markers, 3) array in mm
    filler = markerfill.MarkerFiller("lwpca").fit(training_trials)   # many trials, one training set

The names below are imported when first used (PEP 562), so that ``import markerfill`` and a
command that needs little (``markerfill fill`` on a trial without gaps) start quickly; a
submodule (``markerfill.io``, ``markerfill.batch``, ...) is imported when first named.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: public name -> the module that defines it (imported on first use)
_WHERE = {
    "Trial": "trial",
    "TrialError": "trial",
    "Gap": "gaps",
    "GapReport": "gaps",
    "find_gaps": "gaps",
    "FillReport": "filling",
    "fill": "filling",
    "load": "io",
    "save": "io",
    "available_methods": "methods",
    "get_method": "methods",
    "MarkerFiller": "estimator",
    "to_trial": "interop",
}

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
    "MarkerFiller",
    "to_trial",
    "__version__",
]

if TYPE_CHECKING:  # what static checkers see; at run time these come from __getattr__
    from .estimator import MarkerFiller
    from .filling import FillReport, fill
    from .gaps import Gap, GapReport, find_gaps
    from .interop import to_trial
    from .io import load, save
    from .methods import available_methods, get_method
    from .trial import Trial, TrialError

    __version__: str


def _version() -> str:
    """The installed distribution's version (importlib.metadata costs ~15 ms: read when asked)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("markerfill")
    except PackageNotFoundError:  # running from a source tree without install
        return "0.0.0+unknown"


def __getattr__(name: str) -> Any:
    if name == "__version__":
        value = _version()
    elif name in _WHERE:
        value = getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    elif not name.startswith("__"):
        try:
            return importlib.import_module(f"{__name__}.{name}")  # a submodule, e.g. markerfill.io
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{name}":
                raise
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
