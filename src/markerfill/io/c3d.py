"""C3D files, read through ezc3d.

Reading
    Positions come out in the file's own unit (``POINT:UNITS``), rate from ``POINT:RATE`` (Hz),
    labels from ``POINT:LABELS`` (+ ``LABELS2``, ...; subject prefix kept), ``first_frame`` is the
    file's 1-based header frame number of row 0 (ezc3d reports it 0-based; we add 1).  A sample
    is missing (NaN) when it is NaN in the file, when its residual is negative (the C3D flag), or,
    with ``zero_is_missing=True`` (default), when all three of its coordinates are exactly 0.0
    (a single zero coordinate is a marker crossing an axis, not a gap).  Residuals are kept
    (NaN where missing).  Label lists longer than the points stored (derived points without
    data) give one marker per stored point; the extra labels stay in the file's parameters.

    Everything else (parameters, analogs, events, camera masks) stays in the original file's
    bytes, kept in ``trial.extras["c3d"]``; bytes are immutable, so ``Trial.copy()`` shares
    them for free.

Writing
    See :func:`write`: a trial read from a C3D is written by patching the point block of the
    original bytes, so that everything else survives byte for byte; any other trial becomes a
    fresh C3D (float format, POINT:LABELS/RATE/UNITS, residual -1 at missing samples).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from ..trial import MM_PER_UNIT, Trial

__all__ = ["read", "write", "EXTRAS_KEY"]

#: key of ``trial.extras`` holding the original file's bytes
EXTRAS_KEY = "c3d"


def _ezc3d():
    import ezc3d

    return ezc3d


def _param(params, group: str, name: str, default=None):
    try:
        return params[group][name]["value"]
    except KeyError:
        return default


def _point_labels(params) -> list[str]:
    """POINT:LABELS followed by LABELS2, LABELS3, ... (the C3D way past 255 labels)."""
    labels = list(_param(params, "POINT", "LABELS", []) or [])
    i = 2
    while f"LABELS{i}" in params["POINT"]:
        labels.extend(params["POINT"][f"LABELS{i}"]["value"])
        i += 1
    return [str(x).strip() for x in labels]


def _normalise_unit(raw: str, path: Path) -> str:
    unit = raw.strip()
    if unit in MM_PER_UNIT:
        return unit
    if unit.lower() in MM_PER_UNIT:
        return unit.lower()
    shown = repr(unit) if unit else "empty"
    raise ValueError(f"POINT:UNITS is {shown}, not a known length unit; pass unit='mm' (or 'm', ...) to read it")


def read(path: Path, *, zero_is_missing: bool = True, unit: str | None = None) -> Trial:
    """Read a C3D file into a :class:`Trial` (positions in the file's unit, NaN = missing).

    Parameters
    ----------
    zero_is_missing : bool
        Treat a sample whose three coordinates are all exactly 0.0 as missing (many systems
        write gaps that way).  Single zero coordinates are always observed values.
    unit : str, optional
        Length unit to use when ``POINT:UNITS`` is absent or not a known unit.
    """
    ezc3d = _ezc3d()
    path = Path(path)
    raw = path.read_bytes()
    try:
        c = ezc3d.c3d(str(path))
    except (OSError, RuntimeError, ValueError) as exc:
        raise ValueError(f"not a readable C3D file ({' '.join(str(exc).split())})") from exc
    header = c["header"]["points"]
    params = c["parameters"]
    points = np.asarray(c["data"]["points"], dtype=np.float64)  # (4, markers, frames)
    residuals = np.asarray(c["data"]["meta_points"]["residuals"], dtype=np.float64)  # (1, markers, frames)

    n_markers = points.shape[1]
    n_expected = int(header["last_frame"]) - int(header["first_frame"]) + 1
    if n_markers and points.shape[2] != n_expected:
        raise ValueError(
            f"truncated or corrupt C3D: header says {n_expected} frames, data holds {points.shape[2]}"
        )

    labels = _point_labels(params)
    if len(labels) < n_markers:
        raise ValueError(f"{n_markers} points stored but only {len(labels)} POINT:LABELS")
    labels = labels[:n_markers]  # extra labels (derived points without data) stay in the parameters

    rate_value = _param(params, "POINT", "RATE")
    rate = float(rate_value[0]) if rate_value is not None and len(rate_value) else float(header["frame_rate"])
    units = _param(params, "POINT", "UNITS")
    file_unit = str(units[0]) if units is not None and len(units) else ""
    if unit is not None and file_unit.strip().lower() not in MM_PER_UNIT:
        file_unit = unit
    the_unit = _normalise_unit(file_unit, path)

    positions = np.ascontiguousarray(points[:3].transpose(2, 1, 0))  # (frames, markers, 3)
    res = np.ascontiguousarray(residuals[0].T)  # (frames, markers)
    missing = np.isnan(positions).any(axis=2) | np.isnan(res) | (res < 0)
    if zero_is_missing:
        missing |= (positions == 0.0).all(axis=2)
    positions[missing] = np.nan
    res[missing] = np.nan

    return Trial(
        positions=positions,
        labels=labels,
        rate=rate,
        unit=the_unit,
        first_frame=int(header["first_frame"]) + 1,
        residuals=res,
        extras={EXTRAS_KEY: raw},
    )


def write(trial: Trial, path: Path) -> None:
    """Write ``trial`` as a C3D file."""
    raise NotImplementedError("C3D writing is not implemented yet")
