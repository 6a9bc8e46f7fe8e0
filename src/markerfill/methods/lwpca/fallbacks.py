"""What lwpca does where no map can be learnt: gap pieces whose marker too few training rows
show (a rigid-body fill, if asked, else left and said), and whole-frame gaps (the frame
regressor of :mod:`markerfill.methods.frames`, else interpolation)."""

from __future__ import annotations

import numpy as np

from ...constraints import linear_ramp
from ...trial import Trial
from .local_frames import _BodyFrame



def _no_map(m, x_all, obs, dist, rows_frames, p, j, a, b, a0, b0, cand, info):
    """A piece that no map can be learnt for (under 8 training rows): the rigid-body fill if
    ``p.rigid_fallback``, else left, saying what would fill it."""
    if p.rigid_fallback:
        return _rigid_fallback(m, x_all, obs, dist, rows_frames, p, j, a, b, a0, b0, cand, info)
    info.setdefault("left", []).append(
        "gap pieces whose marker fewer than 8 training frames show (with the markers seen "
        "through the piece) were left: give training trials that have it (--train), or "
        "--option rigid_fallback=true for a rigid-body fill")
    return None



def _rigid_fallback(m, x_all, obs, dist, rows_frames, p, j, a, b, a0, b0, cand, info):
    """A piece with too few training rows for a map (under 8): carry marker j rigidly with the
    3 markers nearest to it on the skeleton that are observed through the piece and seen with
    it somewhere, at its mean position in their frame over the rows where all four are seen
    (the classic rigid-body fill), ramped to the observed edges.  ((rows, 3) mm, NaN: no error
    estimate) or None when no such 3 markers exist."""
    L = m.shape[0]
    common = obs[:, j].copy()
    chosen: list[int] = []
    for k in np.flatnonzero(cand)[np.argsort(dist[j, cand], kind="stable")]:
        both = common & obs[:, k]
        if both.any():
            common = both
            chosen.append(int(k))
            if len(chosen) == 3:
                break
    if len(chosen) < 3:
        return None
    markers = np.array(sorted(chosen))
    c_all, rot_all = rows_frames.frames(markers)
    seen = np.flatnonzero(common & np.isfinite(rot_all).all(axis=(1, 2)))
    if seen.size == 0:
        return None
    local = _BodyFrame.to_local(x_all[seen][:, [j]], (c_all[seen], rot_all[seen]))
    shape = local.mean(axis=0)  # (1, 3): the marker in its neighbours' frame

    def carried(rows: np.ndarray) -> np.ndarray:
        at = rows + rows_frames.window_start
        return _BodyFrame.to_global(np.broadcast_to(shape, (rows.size, 1, 3)), (c_all[at], rot_all[at]))[:, 0]

    vals = carried(np.arange(a0, b0 + 1))
    offs = []
    for e, at_edge in ((a0 - 1, a0 == a), (b0 + 1, b0 == b)):
        if not at_edge:
            offs.append(np.zeros(3))  # a cut inside the gap: fade to 0 there
        elif 0 <= e < L and obs[e + rows_frames.window_start, j]:
            offs.append(m[e, j] - carried(np.array([e]))[0])
        else:
            offs.append(None)  # the trial's edge: one-sided
    offs = [None if o is not None and not np.isfinite(o).all() else o for o in offs]
    vals = linear_ramp(vals, offs[0], offs[1], p.ramp_decay) if p.ramp else vals
    if not np.isfinite(vals).all():
        return None
    info.setdefault("fallback", []).append(
        "rigid-body fill (marker carried with its 3 nearest neighbours) where fewer than 8 "
        "training frames show the marker; no error estimate there")
    return vals, np.full(vals.shape[0], np.nan)



def _fill_whole_frames(trial: Trial, frame_runs, training, info, out: np.ndarray) -> None:
    """Whole-frame gaps: handed to ``methods.frames.fill_whole_frames`` when it exists; the
    estimates are written into ``out`` (frames, markers, 3) mm at the runs' rows, for the
    labelled markers (those of ``trial.fillable``), NaN where there is none.  ``out`` is the
    caller's copy of the trial's positions (the unlabelled points may be NaN in it), which the
    regressor reads."""
    rows = np.concatenate([np.arange(a, b + 1) for a, b in frame_runs])
    labelled = np.flatnonzero(trial.fillable)
    try:
        from ..frames import _fill_whole_frames as frames_fill  # noqa: PLC0415 (lands separately)
    except ImportError:
        frames_fill = None
    if frames_fill is not None:
        try:
            info["whole frames"] = "lwpca-frames (Eq. 11-14)"
            # read from ``out`` itself, the predictors' copy (the unlabelled points NaN there: the
            # frame regressor reads it whole instead of copying the labelled columns out)
            frames_fill(trial._copy_with(positions=out, residuals=None), list(frame_runs), list(training), out=out)
            return
        except Exception as exc:  # noqa: BLE001 - fall back rather than fail the whole fill
            info["whole frames"] = f"lwpca-frames failed ({exc}); linear interpolation instead"
            out[rows[:, None], labelled[None, :]] = np.nan  # (whatever it wrote before failing)
    else:
        info["whole frames"] = "lwpca-frames not available: linear interpolation instead"
    pos = trial.positions
    obs = ~np.isnan(pos).any(axis=2)
    for j in labelled:
        seen = np.flatnonzero(obs[:, j])
        if seen.size >= 2:
            for c in range(3):
                out[rows, j, c] = np.interp(rows, seen, pos[seen, j, c])
