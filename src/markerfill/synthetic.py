"""Synthetic trials: an articulated body model, gap punching, and exactly low-rank data.

The body model is a kinematic tree of rigid segments (pelvis, thorax, head, upper arms,
forearms, hands, thighs, shanks, feet) carrying the 41 markers of the CMU marker set.  Each
joint angle is a walking-like rhythm plus a sum of a few seeded sinusoids, so the motion is
smooth, human-sized (positions in mm, z up) and fully determined by the seed.  Forward
kinematics is batched over frames: one matrix product per segment, no loop over frames.

Used by ``markerfill demo`` and by the tests: ground truth is known, so fill errors can be
measured without any data file.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .trial import Trial

__all__ = ["CMU_LABELS", "make_trial", "punch_gaps", "low_rank_trial"]

#: The 41 markers of the CMU marker set, in the order :func:`make_trial` writes them.
CMU_LABELS = (
    "LFHD RFHD LBHD RBHD C7 T10 CLAV STRN RBAC LSHO LUPA LELB LFRM LWRA LWRB LFIN "
    "RSHO RUPA RELB RFRM RWRA RWRB RFIN LFWT RFWT LBWT RBWT LTHI LKNE LSHN LANK LHEE "
    "LTOE LMT5 RTHI RKNE RSHN RANK RHEE RTOE RMT5"
).split()

# -- the body: segment -> (parent, joint offset in the parent's frame, mm) ------------------
# Frames: x forward, y to the subject's left, z up; in the neutral pose every segment frame
# is parallel to the pelvis frame.  Limbs hang along -z.
_SEGMENTS: dict[str, tuple[str | None, tuple[float, float, float]]] = {
    "pelvis": (None, (0.0, 0.0, 0.0)),
    "thorax": ("pelvis", (-20.0, 0.0, 110.0)),
    "head": ("thorax", (-10.0, 0.0, 470.0)),
}
for _s, _side in ((1.0, "L"), (-1.0, "R")):
    _SEGMENTS.update({
        f"{_side}uarm": ("thorax", (-30.0, _s * 185.0, 400.0)),
        f"{_side}farm": (f"{_side}uarm", (0.0, 0.0, -300.0)),
        f"{_side}hand": (f"{_side}farm", (0.0, 0.0, -255.0)),
        f"{_side}thigh": ("pelvis", (0.0, _s * 90.0, -70.0)),
        f"{_side}shank": (f"{_side}thigh", (0.0, 0.0, -420.0)),
        f"{_side}foot": (f"{_side}shank", (0.0, 0.0, -405.0)),
    })

# -- markers: label -> (segment, position in the segment's frame, mm) -----------------------
_MARKERS: dict[str, tuple[str, tuple[float, float, float]]] = {
    "LFHD": ("head", (85.0, 55.0, 140.0)),
    "RFHD": ("head", (85.0, -55.0, 140.0)),
    "LBHD": ("head", (-85.0, 55.0, 150.0)),
    "RBHD": ("head", (-85.0, -55.0, 150.0)),
    "C7": ("thorax", (-60.0, 0.0, 445.0)),
    "T10": ("thorax", (-115.0, 0.0, 215.0)),
    "CLAV": ("thorax", (65.0, 0.0, 405.0)),
    "STRN": ("thorax", (105.0, 0.0, 270.0)),
    "RBAC": ("thorax", (-105.0, -85.0, 330.0)),
    "LFWT": ("pelvis", (75.0, 125.0, 15.0)),
    "RFWT": ("pelvis", (75.0, -125.0, 15.0)),
    "LBWT": ("pelvis", (-110.0, 55.0, 30.0)),
    "RBWT": ("pelvis", (-110.0, -55.0, 30.0)),
}
for _s, _side in ((1.0, "L"), (-1.0, "R")):
    _MARKERS.update({
        f"{_side}SHO": ("thorax", (-25.0, _s * 195.0, 450.0)),
        f"{_side}UPA": (f"{_side}uarm", (-15.0, _s * 50.0, -160.0)),
        f"{_side}ELB": (f"{_side}uarm", (-30.0, _s * 35.0, -300.0)),
        f"{_side}FRM": (f"{_side}farm", (-10.0, _s * 40.0, -120.0)),
        f"{_side}WRA": (f"{_side}farm", (20.0, _s * 30.0, -255.0)),
        f"{_side}WRB": (f"{_side}farm", (-20.0, -_s * 25.0, -255.0)),
        f"{_side}FIN": (f"{_side}hand", (10.0, _s * 15.0, -85.0)),
        f"{_side}THI": (f"{_side}thigh", (10.0, _s * 70.0, -210.0)),
        f"{_side}KNE": (f"{_side}thigh", (0.0, _s * 55.0, -420.0)),
        f"{_side}SHN": (f"{_side}shank", (45.0, _s * 25.0, -200.0)),
        f"{_side}ANK": (f"{_side}shank", (-5.0, _s * 45.0, -405.0)),
        f"{_side}HEE": (f"{_side}foot", (-65.0, 0.0, -45.0)),
        f"{_side}TOE": (f"{_side}foot", (155.0, _s * 5.0, -55.0)),
        f"{_side}MT5": (f"{_side}foot", (110.0, _s * 45.0, -55.0)),
    })

# -- joint rhythms: segment -> (mean, gait amplitude, gait phase) per axis (x, y, z), degrees.
# Rotation about y swings a limb fore-aft (negative = forward for a limb hanging along -z),
# about x abducts, about z twists.  The gait phase of the right side is shifted by half a cycle.
_RHYTHM: dict[str, tuple[tuple[float, float, float], ...]] = {
    "thorax": ((0.0, 2.0, 0.25), (5.0, 2.0, 0.5), (0.0, 6.0, 0.5)),
    "head": ((0.0, 2.0, 0.0), (5.0, 3.0, 0.5), (0.0, 5.0, 0.0)),
    "uarm": ((10.0, 2.0, 0.0), (-5.0, 20.0, 0.5), (0.0, 5.0, 0.0)),
    "farm": ((0.0, 0.0, 0.0), (-35.0, 15.0, 0.5), (0.0, 5.0, 0.0)),
    "hand": ((0.0, 3.0, 0.0), (-5.0, 8.0, 0.4), (0.0, 0.0, 0.0)),
    "thigh": ((2.0, 3.0, 0.0), (-10.0, 22.0, 0.0), (0.0, 4.0, 0.0)),
    "shank": ((0.0, 0.0, 0.0), (25.0, 22.0, 0.3), (0.0, 2.0, 0.0)),
    "foot": ((0.0, 3.0, 0.0), (-5.0, 12.0, 0.6), (0.0, 3.0, 0.0)),
    "pelvis": ((0.0, 3.0, 0.5), (0.0, 2.0, 0.0), (0.0, 4.0, 0.0)),
}


def _rotations(angles: np.ndarray) -> np.ndarray:
    """Rotation matrices (frames, 3, 3) from angles (frames, 3) in radians, R = Rz Ry Rx."""
    cx, cy, cz = np.cos(angles).T
    sx, sy, sz = np.sin(angles).T
    r = np.empty(angles.shape[:1] + (3, 3))
    r[:, 0, 0] = cz * cy
    r[:, 0, 1] = cz * sy * sx - sz * cx
    r[:, 0, 2] = cz * sy * cx + sz * sx
    r[:, 1, 0] = sz * cy
    r[:, 1, 1] = sz * sy * sx + cz * cx
    r[:, 1, 2] = sz * sy * cx - cz * sx
    r[:, 2, 0] = -sy
    r[:, 2, 1] = cy * sx
    r[:, 2, 2] = cy * cx
    return r


def _wiggle(rng: np.random.Generator, t: np.ndarray, n_axes: int, amplitude: float) -> np.ndarray:
    """(frames, n_axes): a sum of three sinusoids per axis, 0.1-1.2 Hz, random phases."""
    freq = rng.uniform(0.1, 1.2, size=(3, n_axes))
    phase = rng.uniform(0.0, 2 * np.pi, size=(3, n_axes))
    amp = amplitude * rng.uniform(0.3, 1.0, size=(3, n_axes)) / 3.0
    return (amp[None] * np.sin(2 * np.pi * freq[None] * t[:, None, None] + phase[None])).sum(axis=1)


def _segment_poses(t: np.ndarray, rng: np.random.Generator):
    """Global rotation (frames, 3, 3) and origin (frames, 3) of every segment, mm."""
    n = t.size
    stride_hz = rng.uniform(0.8, 1.0)  # gait cycles per second
    cycle = 2 * np.pi * stride_hz * t
    speed = rng.uniform(900.0, 1300.0)  # mm/s
    # root path: walk forward while turning slowly, with a vertical bob twice per cycle
    heading = rng.uniform(-np.pi, np.pi) + rng.uniform(0.15, 0.35) * t + 0.2 * np.sin(
        2 * np.pi * rng.uniform(0.05, 0.15) * t + rng.uniform(0, 2 * np.pi))
    dt = np.diff(t, prepend=t[0])
    step = speed * dt
    root = np.empty((n, 3))
    root[:, 0] = np.cumsum(step * np.cos(heading)) + rng.uniform(-1000, 1000)
    root[:, 1] = np.cumsum(step * np.sin(heading)) + rng.uniform(-1000, 1000)
    root[:, 2] = 990.0 + 20.0 * np.sin(2 * cycle)

    rot: dict[str, np.ndarray] = {}
    org: dict[str, np.ndarray] = {}
    for seg, (parent, offset) in _SEGMENTS.items():  # parents come before children
        kind = seg if seg in _RHYTHM else seg[1:]
        phase_shift = 0.5 if seg.startswith("R") else 0.0
        rhythm = np.array(_RHYTHM[kind])  # (3 axes, [mean, amp, phase])
        ang = rhythm[:, 0] + rhythm[:, 1] * np.sin(
            cycle[:, None] + 2 * np.pi * (rhythm[:, 2] + phase_shift))
        ang = np.deg2rad(ang + _wiggle(rng, t, 3, 12.0))
        if parent is None:
            ang[:, 2] += heading
            rot[seg] = _rotations(ang)
            org[seg] = root
        else:
            rot[seg] = rot[parent] @ _rotations(ang)
            org[seg] = org[parent] + rot[parent] @ np.asarray(offset)
    return rot, org


def make_trial(n_frames: int = 600, rate: float = 120.0, seed: int = 0, noise_mm: float = 0.0) -> Trial:
    """A synthetic walking-and-turning trial with the 41 CMU markers, in mm, no gaps.

    Parameters
    ----------
    n_frames : number of frames.
    rate : frame rate in Hz (the motion's speed is in seconds, so a higher rate samples it finer).
    seed : the whole motion (and the noise) follows from it.
    noise_mm : standard deviation of Gaussian noise added to each coordinate, mm.

    Residuals are a seeded 0.2-1.5 mm per sample, as a C3D file would carry.
    """
    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames!r}")
    if noise_mm < 0:
        raise ValueError(f"noise_mm must be >= 0, got {noise_mm!r}")
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / float(rate)
    rot, org = _segment_poses(t, rng)
    pos = np.empty((n_frames, len(CMU_LABELS), 3))
    for j, label in enumerate(CMU_LABELS):
        seg, local = _MARKERS[label]
        pos[:, j] = org[seg] + rot[seg] @ np.asarray(local)
    if noise_mm:
        pos += rng.normal(0.0, noise_mm, size=pos.shape)
    residuals = np.round(rng.uniform(0.2, 1.5, size=pos.shape[:2]), 3)
    return Trial(pos, list(CMU_LABELS), float(rate), "mm", 1, residuals=residuals,
                 extras={"synthetic": {"seed": int(seed), "noise_mm": float(noise_mm)}})


def punch_gaps(
    trial: Trial,
    n_gaps: int,
    min_len: int,
    max_len: int,
    rng: np.random.Generator | int | None = None,
    markers: Sequence[str | int] | None = None,
    *,
    seed: int | None = None,
    margin: int = 1,
) -> tuple[Trial, np.ndarray]:
    """Remove ``n_gaps`` random runs of frames from random markers of a copy of ``trial``.

    Parameters
    ----------
    n_gaps : number of gaps to punch.
    min_len, max_len : gap length range in frames (inclusive), drawn uniformly.
    rng : a ``numpy.random.Generator`` or an int seed (``seed=`` is accepted as an alias).
    markers : labels or column indices to choose from; None = every labelled marker.
    margin : observed frames kept at the trial's start and end (0 lets gaps touch the edges).

    A gap only removes observed samples and keeps at least one observed frame between itself
    and any other gap of the same marker, so every punched gap is found as one gap.
    Returns ``(gappy_trial, mask)``: mask (frames, markers) is True where a sample was punched.
    Raises ValueError when the gaps do not fit.
    """
    if rng is None:
        rng = seed
    if rng is None:
        raise ValueError("punch_gaps needs rng (a numpy Generator or an int seed)")
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    if not 1 <= min_len <= max_len:
        raise ValueError(f"need 1 <= min_len <= max_len, got {min_len}, {max_len}")
    n = trial.n_frames
    if markers is None:
        columns = np.flatnonzero(trial.fillable)
    else:
        columns = np.array([m if isinstance(m, (int, np.integer)) else trial.index(m) for m in markers], dtype=int)
    if columns.size == 0:
        raise ValueError("no marker to punch gaps into")
    # blocked: missing already, or next to a missing sample (gaps must stay separate)
    missing = trial.missing.copy()
    blocked = missing.copy()
    blocked[1:] |= missing[:-1]
    blocked[:-1] |= missing[1:]
    mask = np.zeros(trial.missing.shape, dtype=bool)
    for _ in range(n_gaps):
        for _attempt in range(200):
            length = int(rng.integers(min_len, max_len + 1))
            lo, hi = margin, n - margin - length  # start range, inclusive
            if hi < lo:
                raise ValueError(f"a gap of {length} frames does not fit in {n} frames with margin {margin}")
            col = int(rng.choice(columns))
            start = int(rng.integers(lo, hi + 1))
            if not blocked[start : start + length, col].any():
                break
        else:
            raise ValueError(f"could not place {n_gaps} non-overlapping gaps of {min_len}-{max_len} frames")
        mask[start : start + length, col] = True
        blocked[max(start - 1, 0) : start + length + 1, col] = True
    out = trial.copy()
    out.positions[mask] = np.nan
    if out.residuals is not None:
        out.residuals[mask] = np.nan
    return out, mask


def low_rank_trial(n_frames: int = 300, n_markers: int = 20, rank: int = 3, seed: int = 0,
                   rate: float = 120.0) -> Trial:
    """A trial whose (frames, 3*markers) matrix has rank <= ``rank`` once each column is de-meaned.

    Positions = mean shape + smooth scores (frames x rank, sums of sinusoids) times a random
    loading matrix (rank x 3*markers), in mm.  For exact-recovery tests of PCA methods.
    Labels are M01, M02, ...
    """
    if rank < 1 or rank > min(n_frames, 3 * n_markers):
        raise ValueError(f"rank must be in [1, min(frames, 3*markers)], got {rank}")
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / float(rate)
    freq = rng.uniform(0.2, 2.0, size=(rank, 1))
    phase = rng.uniform(0, 2 * np.pi, size=(rank, 1))
    scores = np.sin(2 * np.pi * freq * t[None, :] + phase).T  # (frames, rank)
    loadings = rng.normal(0.0, 100.0, size=(rank, 3 * n_markers))  # mm per unit score
    mean = rng.uniform(-500.0, 500.0, size=3 * n_markers) + np.tile([0.0, 0.0, 1000.0], n_markers)
    pos = (mean[None, :] + scores @ loadings).reshape(n_frames, n_markers, 3)
    labels = [f"M{i + 1:02d}" for i in range(n_markers)]
    return Trial(pos, labels, float(rate), "mm", 1)
