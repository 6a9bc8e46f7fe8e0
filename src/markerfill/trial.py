"""The Trial: marker positions of one capture, with everything a file carries beside them.

Positions are a float64 array of shape (frames, markers, 3) in the trial's own ``unit``
(what the file said: "mm", "m", ...); NaN marks a missing sample.  Readers translate every
file convention for "missing" into NaN; writers translate back.  Methods work in millimetres:
:func:`markerfill.fill` converts with :meth:`Trial.in_mm` and writes the filled samples back in
the trial's unit, so observed samples are never touched.
"""

from __future__ import annotations

import copy
import functools
import re
import warnings
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from . import exact_kernels

__all__ = ["Trial", "TrialError", "strip_prefix", "is_unlabelled", "unique_labels", "zeros_to_missing", "missing_mask",
           "MM_PER_UNIT"]

#: Millimetres per unit for the length units found in C3D and TRC files.
MM_PER_UNIT = {"mm": 1.0, "cm": 10.0, "dm": 100.0, "m": 1000.0, "in": 25.4}

_UNLABELLED = re.compile(r"^(\*\d+|Unlabeled \d+)$")  # Vicon/HDM05 "*12", Motive "Unlabeled 1002"
#: suffix of a duplicate label renamed on load: "RANK~2" is the second "RANK" of the file
_RENAMED = re.compile(r"~\d+$")


class TrialError(ValueError):
    """A trial (or the file it came from) is not usable: the message says why."""


def strip_prefix(label: str) -> str:
    """Label without its subject prefix: ``"meinard:LFHD"`` -> ``"LFHD"``."""
    return label.rsplit(":", 1)[-1].strip()


@functools.lru_cache(maxsize=4096)  # a pure function of the label, asked per column per fill
def is_unlabelled(label: str) -> bool:
    """True for points a system could not label: empty names, ``*N`` (Vicon, HDM05) and
    ``Unlabeled N`` (OptiTrack Motive).

    A rename suffix (``*3~2``, the second ``*3`` of a file) does not make a point labelled.
    """
    name = strip_prefix(label)
    if name == "" or _UNLABELLED.match(name):
        return True
    base = _RENAMED.sub("", name)
    return base != name and (base == "" or bool(_UNLABELLED.match(base)))


def unique_labels(labels: Iterable[str]) -> tuple[list[str], dict[str, str]]:
    """Labels made unique, and ``{new label: label in the file}`` for the renamed ones.

    The first of several equal labels keeps its name; the later ones, in column order, get
    ``~2``, ``~3``, ... (skipping any name the list already holds), so the rename is stable:
    the same file always loads with the same labels.  Only exact duplicates are renamed:
    ``A:Marker2`` and ``B:Marker2`` are two different markers.
    """
    labels = [str(x) for x in labels]
    taken = set(labels)
    if len(taken) == len(labels):
        return labels, {}
    seen: dict[str, int] = {}
    out, renamed = [], {}
    for label in labels:
        count = seen.get(label, 0) + 1
        seen[label] = count
        if count == 1:
            out.append(label)
            continue
        k = count
        while f"{label}~{k}" in taken:
            k += 1
        new = f"{label}~{k}"
        taken.add(new)
        out.append(new)
        renamed[new] = label
    return out, renamed


#: frames per block in :func:`missing_mask`: bounds its (frames, markers, 3) bool temporary
_MASK_ROWS = 8192


def missing_mask(positions: np.ndarray) -> np.ndarray:
    """Boolean (frames, markers) of ``positions`` (frames, markers, 3): True where a sample is
    missing (any coordinate NaN); the values of ``isnan(positions).any(axis=2)``.

    ``isnan`` over each block of :data:`_MASK_ROWS` frames in one contiguous pass (one read of
    the float64 words), then the three coordinates' flags or-ed into the (frames, markers)
    result: 1.5-2x faster than three strided ``isnan`` passes on long trials, and the bool
    temporary stays an eighth of a block's positions."""
    positions = np.asarray(positions)
    if positions.ndim < 2:  # one sample: a bool
        return np.isnan(positions).any(axis=-1)
    compiled = exact_kernels.sample_mask(positions, "any_nan")  # (where numba is loaded: one pass)
    if compiled is not None:
        return compiled
    if positions.shape[0] <= _MASK_ROWS:
        return _missing_block(positions)
    out = np.empty(positions.shape[:-1], bool)
    for start in range(0, positions.shape[0], _MASK_ROWS):
        _missing_block(positions[start:start + _MASK_ROWS], out=out[start:start + _MASK_ROWS])
    return out


def _missing_block(positions: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    nan = np.isnan(positions)
    out = np.logical_or(nan[..., 0], nan[..., 1], out=out)
    return np.logical_or(out, nan[..., 2], out=out)


def finite_mask(values: np.ndarray) -> np.ndarray:
    """Boolean (frames, markers) of ``values`` (frames, markers, 3): True where all three
    coordinates are finite; the values of ``isfinite(values).all(axis=2)`` one coordinate plane
    at a time, without its (frames, markers, 3) temporary and its slow reduction over a last axis
    of three."""
    return _every_coordinate(values, np.isfinite, "all_finite")


def all_nan_mask(values: np.ndarray) -> np.ndarray:
    """Boolean (frames, markers) of ``values`` (frames, markers, 3): True where every coordinate
    is NaN (a sample not given at all); the values of ``isnan(values).all(axis=2)`` one coordinate
    plane at a time."""
    return _every_coordinate(values, np.isnan, "all_nan")


def _every_coordinate(values: np.ndarray, ufunc: np.ufunc, test: str) -> np.ndarray:
    """(frames, markers) bool: ``ufunc`` true of every coordinate of each sample of ``values``
    (frames, markers, 3), one plane at a time; or the exact kernels' ``test`` (the same values,
    one pass, where numba is loaded)."""
    compiled = exact_kernels.sample_mask(values, test)
    if compiled is not None:
        return compiled
    out = ufunc(values[..., 0])
    for a in range(1, values.shape[-1]):
        out &= ufunc(values[..., a])
    return out


def copy_samples(dst: np.ndarray, src: np.ndarray | float, where: np.ndarray) -> np.ndarray:
    """``np.copyto(dst, src, where=where[:, :, None])``: the samples (frames, markers, 3) of ``src``
    (an array of ``dst``'s shape, or a scalar such as NaN) written into ``dst`` where the
    (frames, markers) mask ``where`` is True.  One coordinate plane at a time: numpy broadcasts a
    mask over a last axis of three element by element, ~1.7x slower on a trial than three copies
    against the (frames, markers) mask itself (issue 15, batch); the same values, and no
    temporary."""
    kern = exact_kernels.for_samples(dst)  # (where numba is loaded: one pass)
    if not isinstance(src, np.ndarray) or src.ndim == 0:  # a value
        if kern is not None:
            kern.fill_where(dst, float(src), where)
            return dst
        for a in range(dst.shape[-1]):
            np.copyto(dst[..., a], src, where=where)
        return dst
    if kern is not None and src.shape == dst.shape and src.dtype == np.float64:
        kern.copy_where(dst, src, where)
        return dst
    for a in range(dst.shape[-1]):
        np.copyto(dst[..., a], src[..., a], where=where)
    return dst


def zeros_to_missing(positions: np.ndarray, residuals: np.ndarray | None = None) -> int:
    """Mark samples whose three coordinates are exactly 0.0 as missing (NaN), in place.

    Many systems write a gap as (0, 0, 0).  A single zero coordinate is a marker crossing an
    axis plane and stays observed.  ``residuals`` (frames, markers), if given, become NaN
    there too.  Returns the number of samples made missing.
    """
    zero = positions[..., 0] == 0.0  # (one coordinate plane at a time: the values of (positions == 0).all(axis=-1))
    zero &= positions[..., 1] == 0.0
    zero &= positions[..., 2] == 0.0
    count = int(zero.sum())
    if count:
        positions[zero] = np.nan
        if residuals is not None:
            residuals[zero] = np.nan
    return count


@dataclass(eq=False)
class Trial:
    """One motion-capture trial.

    Parameters
    ----------
    positions : ndarray, shape (frames, markers, 3)
        Marker positions in ``unit``; NaN = missing.
    labels : list of str
        One label per marker column, as written in the file (subject prefix kept).
    rate : float
        Frame rate in Hz.
    unit : str
        Length unit of ``positions`` ("mm", "m", ...).
    first_frame : int
        Frame number of row 0, as the file numbers frames (C3D and TRC count from 1).
    residuals : ndarray, shape (frames, markers), optional
        C3D residuals of observed samples (>= 0); NaN where missing.  Kept so that a save
        writes observed samples back with their own residuals.
    extras : dict
        Whatever else the source format carries (C3D parameters and analogs, TRC header
        fields), kept opaque so that a save writes it back unchanged.
    source : Path, optional
        The file the trial was read from.
    renamed : dict
        ``{label: label in the file}`` for markers whose file label was an exact duplicate
        and was renamed on load (``RANK~2``); writers put the file's own label back
        (:attr:`file_labels`).  Duplicates given to the constructor are renamed here too,
        with a warning.
    zero_coded : int
        Samples the reader turned from exact (0, 0, 0) into missing (``zero_is_missing``).
    """

    positions: np.ndarray
    labels: list[str]
    rate: float
    unit: str = "mm"
    first_frame: int = 1
    residuals: np.ndarray | None = None
    extras: dict[str, Any] = field(default_factory=dict)
    source: Path | None = None
    renamed: dict[str, str] = field(default_factory=dict)
    zero_coded: int = 0

    def __post_init__(self) -> None:
        pos = np.asarray(self.positions, dtype=np.float64)
        if pos.ndim != 3 or pos.shape[2] != 3:
            raise TrialError(f"positions must have shape (frames, markers, 3), got {pos.shape}")
        self.positions = pos
        self.labels = [str(x) for x in self.labels]
        if len(self.labels) != pos.shape[1]:
            raise TrialError(
                f"{len(self.labels)} labels for {pos.shape[1]} markers: one label per marker is needed"
            )
        labels, renamed = unique_labels(self.labels)
        if renamed:
            self.labels = labels
            self.renamed = {**self.renamed, **renamed}
            warnings.warn(_rename_note(labels, renamed), stacklevel=3)
        if not np.isfinite(self.rate) or self.rate <= 0:
            raise TrialError(f"frame rate must be a positive number of Hz, got {self.rate!r}")
        if self.unit not in MM_PER_UNIT:
            raise TrialError(f"unknown length unit {self.unit!r} (known: {', '.join(MM_PER_UNIT)})")
        if np.isinf(pos).any():
            raise TrialError("positions contain infinite values")
        if self.residuals is not None:
            res = np.asarray(self.residuals, dtype=np.float64)
            if res.shape != pos.shape[:2]:
                raise TrialError(f"residuals must have shape {pos.shape[:2]}, got {res.shape}")
            self.residuals = res

    @classmethod
    def from_array(
        cls,
        positions: Any,
        labels: Sequence[str] | None = None,
        *,
        rate: float,
        unit: str = "mm",
        first_frame: int = 1,
    ) -> "Trial":
        """A trial from a (frames, markers, 3) array of positions in ``unit``; NaN = missing.

        ``labels`` default to ``M0, M1, ...`` (one per marker column); ``rate`` is in Hz.  The
        array is copied, so later changes to it do not reach the trial.
        """
        pos = np.array(positions, dtype=np.float64, copy=True)
        if pos.ndim != 3 or pos.shape[2] != 3:
            raise TrialError(f"positions must have shape (frames, markers, 3), got {pos.shape}")
        names = [f"M{i}" for i in range(pos.shape[1])] if labels is None else list(labels)
        return cls(positions=pos, labels=names, rate=float(rate), unit=unit, first_frame=int(first_frame))

    # -- shape -------------------------------------------------------------------------------
    @property
    def n_frames(self) -> int:
        return self.positions.shape[0]

    @property
    def n_markers(self) -> int:
        return self.positions.shape[1]

    @property
    def names(self) -> list[str]:
        """Labels without subject prefix: what markers are matched by."""
        return [strip_prefix(x) for x in self.labels]

    @property
    def file_labels(self) -> list[str]:
        """Labels as the file had them (duplicates renamed on load get their own name back)."""
        if not self.renamed:
            return list(self.labels)
        return [self.renamed.get(x, x) for x in self.labels]

    @property
    def fillable(self) -> np.ndarray:
        """Boolean (markers,): labelled markers.  Unlabelled points and model outputs (C3D angles,
        forces, ...: ``extras["point_kinds"]`` other than "marker") are carried, never filled."""
        ok = np.array([not is_unlabelled(x) for x in self.labels], dtype=bool)
        kinds = self.extras.get("point_kinds")
        if kinds is not None and len(kinds) == len(ok):
            ok &= np.array([k == "marker" for k in kinds], dtype=bool)
        return ok

    def carried_empty(self) -> bool:
        """True when no marker outside :attr:`fillable` holds a sample (all NaN: a method's own
        copy with them hidden, or a trial without any): its positions can serve as predictors
        as they are, with no copy that hides them."""
        return all(np.isnan(self.positions[:, j]).all() for j in np.flatnonzero(~self.fillable))

    @property
    def missing(self) -> np.ndarray:
        """Boolean (frames, markers): True where a sample is missing (any coordinate NaN);
        :func:`missing_mask` of the positions."""
        return missing_mask(self.positions)

    @property
    def mm_per_unit(self) -> float:
        return MM_PER_UNIT[self.unit]

    @property
    def times(self) -> np.ndarray:
        """Time of each frame in seconds, frame ``first_frame`` at ``(first_frame-1)/rate``."""
        return (np.arange(self.n_frames) + self.first_frame - 1) / self.rate

    # -- lookup ------------------------------------------------------------------------------
    def index(self, label: str) -> int:
        """Column of a marker: its exact label, else its name without subject prefix.

        ``"LFHD"`` finds ``"meinard:LFHD"`` when that is the only ``LFHD``; when several
        subjects have one (``A:LFHD``, ``B:LFHD``) the name is ambiguous and a KeyError names
        the candidates: give the full label.
        """
        try:
            return self.labels.index(label)
        except ValueError:
            pass
        key = strip_prefix(label)
        found = [i for i, name in enumerate(self.names) if name == key and not is_unlabelled(self.labels[i])]
        if len(found) == 1:
            return found[0]
        if found:
            choices = ", ".join(repr(self.labels[i]) for i in found)
            raise KeyError(f"marker name {label!r} is ambiguous: it matches {choices} (give the full label)")
        raise KeyError(f"no marker labelled {label!r}")

    def indices(self, labels: Sequence[str]) -> list[int]:
        return [self.index(x) for x in labels]

    # -- copies ------------------------------------------------------------------------------
    def copy(self) -> "Trial":
        """Deep copy: arrays and extras are not shared.

        Field by field, without re-running the checks of ``__init__`` (the source was checked):
        on long trials those checks cost as much as the copy itself."""
        return self._copy_with()

    def _copy_with(self, **arrays: Any) -> "Trial":
        """A copy with ``arrays`` (field -> value) used as given; every other field deep-copied."""
        out = copy.copy(self)  # a new instance with every field; nothing below is shared
        for f in fields(self):
            if f.name in arrays:
                setattr(out, f.name, arrays[f.name])
                continue
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                setattr(out, f.name, value.copy())
            elif f.name != "source":
                setattr(out, f.name, copy.deepcopy(value))
        return out

    def in_mm(self) -> "Trial":
        """A copy in millimetres (the unit every method works in)."""
        if self.unit == "mm":
            return self.copy()
        return self._copy_with(positions=self.positions * self.mm_per_unit, unit="mm")

    def mm_view(self) -> "Trial":
        """The trial in millimetres for reading only: in mm already, it shares ``positions`` and
        ``residuals`` as read-only views (no copy; a write raises), else it is :meth:`in_mm`'s copy."""
        if self.unit != "mm":
            return self.in_mm()
        shared = {}
        for name in ("positions", "residuals"):
            value = getattr(self, name)
            if value is not None:
                value = value.view()
                value.flags.writeable = False
            shared[name] = value
        return self._copy_with(**shared)

    def select_frames(self, start: int, stop: int) -> "Trial":
        """Frames ``start:stop`` (0-based array indices) as a new trial; extras are not kept."""
        return Trial(
            positions=self.positions[start:stop].copy(),
            labels=list(self.labels),
            rate=self.rate,
            unit=self.unit,
            first_frame=self.first_frame + start,
            residuals=None if self.residuals is None else self.residuals[start:stop].copy(),
            source=self.source,
            renamed=dict(self.renamed),
        )

    def select_markers(self, columns: Sequence[int]) -> "Trial":
        """Marker columns (indices) as a new trial; extras are not kept."""
        columns = list(columns)
        return Trial(
            positions=self.positions[:, columns].copy(),
            labels=[self.labels[i] for i in columns],
            rate=self.rate,
            unit=self.unit,
            first_frame=self.first_frame,
            residuals=None if self.residuals is None else self.residuals[:, columns].copy(),
            source=self.source,
            renamed=dict(self.renamed),
        )

    def equals(self, other: "Trial") -> bool:
        """Same labels, rate, unit, first frame, and positions equal bit for bit (NaN = NaN)."""
        return (
            self.labels == other.labels
            and self.rate == other.rate
            and self.unit == other.unit
            and self.first_frame == other.first_frame
            and self.positions.shape == other.positions.shape
            and np.array_equal(self.positions, other.positions, equal_nan=True)
        )

    def __repr__(self) -> str:
        name = f" {self.source.name!r}" if self.source else ""
        pct = 100.0 * self.missing[:, self.fillable].mean() if self.fillable.any() and self.n_frames else 0.0
        return (
            f"<Trial{name}: {self.n_frames} frames x {self.n_markers} markers at {self.rate:g} Hz, "
            f"{self.unit}, {pct:.1f}% missing>"
        )


def _rename_note(labels: list[str], renamed: dict[str, str]) -> str:
    """One line saying which duplicate labels were renamed, in column order."""
    items = []
    for new, old in renamed.items():
        items.append(f"{old!r} (column {labels.index(new) + 1}) loaded as {new!r}")
    return "duplicate marker labels: " + "; ".join(items) + " (files written keep the original labels)"
