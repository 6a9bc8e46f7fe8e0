"""PMA: probabilistic model averaging (Tits, Tilmanne & Dutoit 2018, "Robust and automatic
motion-capture data recovery using soft skeleton constraints and model averaging", PLOS ONE
13(7) e0199744), rebuilt from the article's description (its MATLAB code needs three toolboxes).

Each gappy marker is filled by five models whose fills are averaged, frame by frame, with
weights saying how plausible each fill's distances to the marker's rigid neighbours are:

1. markers present in fewer than ``presence_min`` of the frames are dropped (neither filled nor
   used; the article's 30 %, off by default here: see the parameter); positions are taken relative to a moving centre, the mean of the markers that are
   never missing (article, "Pre-processing");
2. neighbours are ranked by the standard deviation of their distance to the marker over the
   trial (low = on the same rigid segment);
3. markers are filled in order of presence, most present first; a filled marker is then used
   like an observed one by the markers after it (recursive filling);
4. the models, per gap:

   - ``pca-r2``: PCA_R2 (Gløersen & Federolf 2016), the project's
     :class:`~markerfill.methods.pca_r2.PCAR2`, called once on the trial as given (as the
     published code does);
   - ``regression``: a linear regression of the marker on the markers present throughout the
     gap (needs more than 3 of them), dropping predictors whose distance std to the marker is
     above ``regression_std_mm`` (all kept if none is below it);
   - in the frame of the three best-ranked neighbours p1, p2, p3 present throughout the gap and
     at its edges (origin p1, x = p2 - p1, y = x × (p3 - p1), z = y × x, normalised):
     ``interpolation`` (linear interpolation of the marker's local coordinates across the gap),
     ``polynomial`` (degree-2 polynomial regression of the local coordinates on the shape of
     the reference triangle: |p2 - p1| and p3's local x and z) and ``grnn`` (a generalised
     regression network on the same inputs, i.e. a Nadaraya-Watson kernel regressor: Gaussian
     kernel on z-scored inputs, weight 1/2 at distance ``grnn_spread``);

5. time constraint (each model): a linear ramp removing the offsets between the model and the
   observed marker at both gap edges (one-sided, a constant shift, at the trial's start or
   end); local models are ramped in their local frame, global ones in global coordinates;
6. weights: per frame, the product over p1, p2, p3 of the kernel density (Gaussian KDE of the
   observed distances, normal-reference bandwidth) of the distance the fill implies, taken
   relative to the frame's most plausible model (in logs; the published code floors each
   product at 1e-200 instead, which makes all models equal wherever all are implausible) and
   smoothed by a moving average over ``window_s`` seconds (at most half the gap);
7. space constraint: up to ``space_passes`` passes moving the averaged point along the line to
   p3, p2, then p1 into the shell between the ``quantiles`` of its observed distance to each.

``constraints=False`` switches off 5 and 7 (the article's "PMA without constraints"; also
registered as ``pma-nc``).  Defaults are the article's / its published code's (except the
presence threshold, see ``presence_min``): 50 mm, spread 0.3, 0.07 s, 1 %/99 % quantiles, at most 1000 training frames per
regression and 500 samples per density.  Not reproduced: the median/mean filtering of the input
and of each model's fill that the published code applies by default (``filtering``): the fills
here use the data as given, so an observed sample is never smoothed into a fill.
Whole-frame gaps (no neighbour present) are filled only where PCA_R2 can fill them (it cannot:
they are left missing).  Training trials are not used: the method fills from the trial itself.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy.ndimage import uniform_filter1d

from ..constraints import linear_ramp
from ..gaps import Gap
from ..skeleton import distance_stats
from ..trial import Trial
from .base import FillMethod, Filled, Interval, Options, register
from .pca_r2 import PCAR2

__all__ = ["PMA", "PMANoConstraints", "MODELS"]

#: the five individual models, in the article's order
MODELS = ("interpolation", "polynomial", "grnn", "regression", "pca-r2")
_LOCAL = ("interpolation", "polynomial", "grnn")
_LN2 = float(np.log(2.0))


def _models_ok(value) -> bool:
    return (isinstance(value, (tuple, list)) and len(value) > 0
            and all(isinstance(v, str) and v in MODELS for v in value) and len(set(value)) == len(value))


class _ModelsRule:
    def check(self, value) -> bool:
        return _models_ok(value)

    def __str__(self) -> str:
        return "a non-empty tuple of distinct names from " + ", ".join(MODELS)


@register
class PMA(FillMethod):
    """Probabilistic model averaging (Tits et al. 2018), constraints on.

    Parameters
    ----------
    constraints : time and space constraints (True, the article's PMA); False = "PMA without
        constraints" (article, Table 2).
    models : the individual models averaged (default all five, article Fig. 1).
    presence_min : markers observed in fewer than this fraction of frames are dropped: neither
        filled nor used as references.  The article and its code use 0.30 (``presenceMin =
        30``); the default here is 0 because in the paper's window scenarios (S1, M3-M9) every
        gappy marker is present in only 5-7.5 % of its 400-frame window and 0.30 would leave
        them all unfilled (Kieu et al. 2022 report PMA figures there, so they must have lowered
        it too).  ``presence_min=0.3`` is the article's setting.
    regression_std_mm : predictors of the global regression whose distance std to the marker is
        above this are dropped, mm (50; published code ``weightThres``).
    grnn_spread : spread of the GRNN kernel on z-scored inputs (0.3; published code ``smooth``).
    window_s : smoothing window of the per-frame weights, s (0.07; published code ``window``).
    quantiles : the distance shell of the space constraint, lower and upper quantile of the
        observed distances (0.01, 0.99; published code).
    space_passes : most passes of the space constraint over p3, p2, p1 (5).
    max_train : most frames (evenly spaced) a regression is trained on (1000 local, the
        published code's figure; the global regression uses the same).
    kde_samples : most samples (evenly spaced) per distance density (500; published code).
    """

    name = "pma"
    summary = "PMA (Tits et al. 2018): five models averaged by neighbour-distance likelihood, soft skeleton constraints"
    default_edge = "extrapolate"
    uses_training = False
    parameter_constraints = {
        "constraints": Options(True, False),
        "models": _ModelsRule(),
        "presence_min": Interval(float, 0, 1, closed="left"),
        "regression_std_mm": Interval(float, 0, None, closed="neither"),
        "grnn_spread": Interval(float, 0, None, closed="neither"),
        "window_s": Interval(float, 0, None),
        "quantiles": lambda q: (isinstance(q, (tuple, list)) and len(q) == 2
                                and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in q)
                                and 0 <= q[0] < q[1] <= 1),
        "space_passes": Interval(int, 1, None),
        "max_train": Interval(int, 20, None),
        "kde_samples": Interval(int, 10, None),
    }

    def __init__(self, constraints: bool = True, models: tuple = MODELS, presence_min: float = 0.0,
                 regression_std_mm: float = 50.0, grnn_spread: float = 0.3, window_s: float = 0.07,
                 quantiles: tuple = (0.01, 0.99), space_passes: int = 5, max_train: int = 1000,
                 kde_samples: int = 500):
        self.constraints = constraints
        self.models = models
        self.presence_min = presence_min
        self.regression_std_mm = regression_std_mm
        self.grnn_spread = grnn_spread
        self.window_s = window_s
        self.quantiles = quantiles
        self.space_passes = space_passes
        self.max_train = max_train
        self.kde_samples = kde_samples

    def validate(self) -> None:
        if isinstance(self.models, list):
            self.models = tuple(self.models)
        for pname in ("presence_min", "regression_std_mm", "grnn_spread", "window_s"):
            v = getattr(self, pname)
            if isinstance(v, int) and not isinstance(v, bool):
                setattr(self, pname, float(v))
        super().validate()

    # -- the fill -----------------------------------------------------------------------------
    def fill(self, trial: Trial, gaps: Sequence[Gap], training: Sequence[Trial] = ()) -> Filled:
        self.validate()
        out = Filled.empty(trial)
        n, m = trial.n_frames, trial.n_markers
        pos = trial.positions  # mm
        seen = ~trial.missing
        presence = seen.mean(axis=0) if n else np.zeros(m)
        usable = trial.fillable & (presence >= self.presence_min) & seen.any(axis=0)
        never_missing = usable & seen.all(axis=0)
        centre = pos[:, never_missing].mean(axis=1) if never_missing.any() else np.zeros((n, 3))
        x = np.where(usable[None, :, None], pos - centre[:, None, :], np.nan)  # working copy
        obs = seen & usable[None, :]

        by_marker: dict[int, list[Gap]] = {}
        for g in gaps:
            by_marker.setdefault(g.marker, []).append(g)
        notes = []
        dropped = [trial.labels[j] for j in by_marker if not usable[j]]
        if dropped:
            notes.append(f"left (present in < {self.presence_min:.0%} of frames): {', '.join(dropped)}")
        todo = sorted((j for j in by_marker if usable[j]), key=lambda j: (-presence[j], j))
        if not todo:
            if notes:
                out.info = {"pma": "; ".join(notes)}
            return out

        # (m, m) mm, NaN where never seen together; only the rows of the markers filled are read,
        # so only their pairs are measured (the same bits as every pair's statistics)
        wanted = np.zeros((m, m), dtype=bool)
        wanted[todo, :] = True
        _, std, _ = distance_stats(x, pairs=wanted)
        std = np.where(np.isfinite(std), std, np.inf)
        std[~usable, :] = np.inf
        std[:, ~usable] = np.inf
        np.fill_diagonal(std, np.inf)
        win = max(1, int(np.ceil(self.window_s * trial.rate)))
        left = 0
        # PCA_R2 once, on the trial as given (as the published code does: its PCA fill is the
        # one model that does not see the markers filled before)
        pca_all = self._pca_r2(trial, x, centre, obs, [g for j in todo for g in by_marker[j]]) \
            if "pca-r2" in self.models else None
        for k in todo:
            rank = [int(j) for j in np.argsort(std[k], kind="stable") if np.isfinite(std[k, j])]
            pca = pca_all[:, k] if pca_all is not None else None
            cache: dict = {}
            for g in by_marker[k]:
                a, b = g.first, g.stop
                fills = self._models_for_gap(x, obs, k, g, rank, std[k], pca, cache)
                refs = _refs(obs, rank, a, b, n, edges=True) or _refs(obs, rank, a, b, n, edges=False)
                value = self._average(x, obs, k, a, b, refs, fills, win)
                if self.constraints and refs and value is not None:
                    value = self._space(x, obs, k, a, b, refs, value)
                if value is None:
                    left += b - a
                    continue
                good = np.isfinite(value).all(axis=1)
                left += int((~good).sum())
                idx = np.arange(a, b)[good]
                x[idx, k] = value[good]
                obs[idx, k] = True
                out.positions[idx, k] = value[good] + centre[idx]
        if left:
            notes.append(f"{left} samples left missing (no model could fill them: no neighbour or predictor present)")
        if notes:
            out.info = {"pma": "; ".join(notes)}
        return out

    # -- global models ------------------------------------------------------------------------
    def _pca_r2(self, trial, x, centre, obs, gaps) -> np.ndarray:
        """PCA_R2's fill of ``gaps`` (frames, markers, 3), centred coordinates; dropped markers
        are absent from its input."""
        work = np.where(obs[..., None], x + centre[:, None, :], np.nan)
        t = Trial(work, list(trial.labels), trial.rate, "mm")
        res = PCAR2().fill(t, gaps)
        return res.positions - centre[:, None, :]

    def _regression(self, x, obs, k, g, n, std_row) -> np.ndarray | None:
        """Linear regression on the markers present throughout the gap: values (gap rows + the
        edge rows where its predictors are present, as rows a0..b0) or None."""
        a, b = g.first, g.stop
        through = obs[a:b].all(axis=0)
        through[k] = False
        cand = np.flatnonzero(through)
        if cand.size <= 3:  # the article: more than 3 markers present across the gap
            return None
        keep = cand[std_row[cand] <= self.regression_std_mm]
        if keep.size == 0:
            keep = cand
        train = obs[:, k] & obs[:, keep].all(axis=1)
        tr = _even(np.flatnonzero(train), self.max_train)
        if tr.size < 10:
            return None
        a0, b0 = max(a - 1, 0), min(b + 1, n)
        pred_rows = np.arange(a0, b0)
        xin = x[:, keep].reshape(x.shape[0], -1)
        mu = xin[tr].mean(axis=0)
        sd = xin[tr].std(axis=0)
        sd[sd == 0] = 1.0
        design = np.column_stack([np.ones(tr.size), (xin[tr] - mu) / sd])
        coef, *_ = np.linalg.lstsq(design, x[tr, k], rcond=None)
        ok = obs[pred_rows][:, keep].all(axis=1)
        vals = np.full((pred_rows.size, 3), np.nan)
        vals[ok] = np.column_stack([np.ones(int(ok.sum())), (xin[pred_rows[ok]] - mu) / sd]) @ coef
        return vals

    # -- local models -------------------------------------------------------------------------
    def _local(self, x, obs, k, refs, cache) -> dict:
        """Frames on ``refs`` over the whole trial, the marker's local coordinates and the fitted
        regressions (polynomial, GRNN training set); cached per reference triple."""
        key = tuple(refs)
        if key in cache:
            return cache[key]
        p1, p2, p3 = (x[:, j] for j in refs)
        ok = obs[:, refs].all(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            rot = _frames(p1, p2, p3)  # (frames, 3, 3), NaN where a reference is missing
            local = np.einsum("fi,fij->fj", x[:, k] - p1, rot)
            e12 = np.linalg.norm(p2 - p1, axis=1)
            q3 = np.einsum("fi,fij->fj", p3 - p1, rot)
        feats = np.column_stack([e12, q3[:, 0], q3[:, 2]])
        ok &= np.isfinite(rot).all(axis=(1, 2))
        train = _even(np.flatnonzero(ok & obs[:, k]), self.max_train)
        fit = {"rot": rot, "p1": p1, "local": local, "feats": feats, "ok": ok, "train": train}
        if train.size >= 20:
            # inputs z-scored over every frame where the references are present (the gap
            # included, as the published code does), not just the training frames: a short
            # training set would otherwise blow up the scale of the gap's inputs
            mu = feats[ok].mean(axis=0)
            sd = feats[ok].std(axis=0)
            sd[sd == 0] = 1.0
            fit["mu"], fit["sd"] = mu, sd
            z = (feats[train] - mu) / sd
            if "polynomial" in self.models:
                fit["poly"], *_ = np.linalg.lstsq(_poly2(z), local[train], rcond=None)
            fit["z_train"] = z
        cache[key] = fit
        return fit

    def _models_for_gap(self, x, obs, k, g, rank, std_row, pca, cache) -> dict[str, np.ndarray]:
        """Each model's fill of the gap (rows a..b-1), centred coordinates, time constraint done."""
        n = x.shape[0]
        a, b = g.first, g.stop
        before, after = a > 0, b < n
        fills: dict[str, np.ndarray] = {}
        if pca is not None:
            v = pca[a:b].copy()
            if self.constraints and np.isfinite(v).all():
                # offsets at the edges: the jump from the observed sample to the fill's first
                # (last) sample (PCA_R2 gives no value at the observed edge rows)
                ob = x[a - 1, k] - v[0] if before else None
                oa = x[b, k] - v[-1] if after else None
                v = linear_ramp(v, ob, oa)
            fills["pca-r2"] = v
        if "regression" in self.models:
            vals = self._regression(x, obs, k, g, n, std_row)
            if vals is not None:
                fills["regression"] = self._ramped(vals, x[:, k], a, b, n)
        refs = _refs(obs, rank, a, b, n, edges=True)
        if len(refs) == 3 and any(mname in self.models for mname in _LOCAL):
            fit = self._local(x, obs, k, refs, cache)
            a0, b0 = max(a - 1, 0), min(b + 1, n)
            rows = np.arange(a0, b0)
            loc_obs = fit["local"]  # observed local coordinates at the edge rows
            to_global = lambda v: fit["p1"][a:b] + np.einsum("fj,fij->fi", v, fit["rot"][a:b])  # noqa: E731
            if "interpolation" in self.models:
                lo = loc_obs[a - 1] if before else None
                hi = loc_obs[b] if after else None
                v = linear_ramp(np.zeros((b - a, 3)), lo, hi)  # a ramp from 0 = the interpolation
                fills["interpolation"] = to_global(v)
            if "mu" in fit:
                z = (fit["feats"][rows] - fit["mu"]) / fit["sd"]
                if "polynomial" in self.models:
                    v = _poly2(z) @ fit["poly"]
                    fills["polynomial"] = to_global(self._ramped(v, loc_obs, a, b, n))
                if "grnn" in self.models:
                    v = _nadaraya_watson(z, fit["z_train"], loc_obs[fit["train"]], self.grnn_spread)
                    fills["grnn"] = to_global(self._ramped(v, loc_obs, a, b, n))
        return fills

    def _ramped(self, vals, observed, a, b, n) -> np.ndarray:
        """Gap rows of ``vals`` (rows a0..b0-1 with a0 = max(a-1, 0), b0 = min(b+1, n)), with the
        time constraint: the offsets observed - model at the edge rows ramped across the gap."""
        off = 1 if a > 0 else 0
        v = vals[off : off + (b - a)]
        if not self.constraints:
            return v
        ob = observed[a - 1] - vals[0] if a > 0 else None
        oa = observed[b] - vals[-1] if b < n else None
        if ob is not None and not np.isfinite(ob).all():
            ob = observed[a - 1] - v[0]  # the model has no value at the edge row: the jump
        if oa is not None and not np.isfinite(oa).all():
            oa = observed[b] - v[-1]
        return linear_ramp(v, ob, oa)

    # -- averaging and space constraint -------------------------------------------------------
    def _average(self, x, obs, k, a, b, refs, fills, win) -> np.ndarray | None:
        """Per-frame average of the model fills weighted by the kernel densities of the
        distances they imply to the references (rows a..b-1), or None with no fill at all."""
        if not fills:
            return None
        stack = np.stack(list(fills.values()))  # (models, rows, 3)
        valid = np.isfinite(stack).all(axis=2)
        if len(fills) == 1 or not refs:
            return _masked_mean(stack, valid)
        logw = np.zeros(valid.shape)
        for j in refs:
            both = obs[:, k] & obs[:, j]
            both[a:b] = False
            sample = np.linalg.norm(x[both, k] - x[both, j], axis=1)
            sample = sample[_even(np.arange(sample.size), self.kde_samples)]
            with np.errstate(invalid="ignore"):
                d = np.linalg.norm(stack - x[None, a:b, j], axis=2)
            logw += _log_kde(np.where(valid, d, 0.0), sample)
        # weights relative to the most plausible model of each frame (computed in logs): the
        # published code floors each product at 1e-200, so wherever every model is that
        # implausible (a narrow density: rigid neighbours, bandwidths of ~1 mm) they all weigh
        # the same and a diverging model is averaged in; relative weights keep the ordering
        logw = np.where(valid, logw, -np.inf)
        top = logw.max(axis=0)
        w = np.exp(logw - np.where(np.isfinite(top), top, 0.0)[None, :])
        size = max(1, min(win, int(np.ceil((b - a) / 2))))
        if size > 1:
            w = uniform_filter1d(w, size=size, axis=1, mode="nearest")
        w = np.where(valid, w, 0.0)
        total = w.sum(axis=0)
        flat = total <= 0  # every weight underflowed: plain mean of the valid models
        w[:, flat] = valid[:, flat]
        total = w.sum(axis=0)
        out = np.full((b - a, 3), np.nan)
        some = total > 0
        out[some] = np.einsum("mr,mri->ri", w[:, some], np.where(valid[..., None], stack, 0.0)[:, some]) \
            / total[some, None]
        return out

    def _space(self, x, obs, k, a, b, refs, value) -> np.ndarray:
        """Space constraint: up to ``space_passes`` passes moving each point onto the shell of
        its observed distance range (quantiles) to p3, p2, then p1."""
        lo_q, hi_q = self.quantiles
        shells = []
        for j in refs:
            both = obs[:, k] & obs[:, j]
            both[a:b] = False
            if both.sum() < 3:
                continue
            dist = np.linalg.norm(x[both, k] - x[both, j], axis=1)
            lo, hi = np.quantile(dist, [lo_q, hi_q])
            shells.append((x[a:b, j], lo, hi))
        if not shells:
            return value
        p = value.copy()
        ok = np.isfinite(p).all(axis=1)
        for _ in range(self.space_passes):
            moved = False
            for ref, lo, hi in shells[::-1]:  # p3, p2, p1: the nearest neighbour last
                v = p[ok] - ref[ok]
                d = np.linalg.norm(v, axis=1)
                target = np.clip(d, lo, hi)
                change = (np.abs(target - d) > 1e-9) & (d > 0)
                if change.any():
                    moved = True
                    scale = np.ones_like(d)
                    scale[change] = target[change] / d[change]
                    p[ok] = ref[ok] + v * scale[:, None]
            if not moved:
                break
        return p


@register
class PMANoConstraints(PMA):
    """PMA with the time and space constraints off (Tits et al. 2018, "PMA without
    constraints"); the same as ``pma`` with ``constraints=False``."""

    name = "pma-nc"
    summary = "PMA (Tits et al. 2018) without its time and space constraints"

    def __init__(self, constraints: bool = False, models: tuple = MODELS, presence_min: float = 0.0,
                 regression_std_mm: float = 50.0, grnn_spread: float = 0.3, window_s: float = 0.07,
                 quantiles: tuple = (0.01, 0.99), space_passes: int = 5, max_train: int = 1000,
                 kde_samples: int = 500):
        super().__init__(constraints, models, presence_min, regression_std_mm, grnn_spread, window_s,
                         quantiles, space_passes, max_train, kde_samples)


# -- helpers ------------------------------------------------------------------------------------
def _even(idx: np.ndarray, most: int) -> np.ndarray:
    """At most ``most`` evenly spaced entries of ``idx`` (deterministic subsampling)."""
    if idx.size <= most:
        return idx
    return idx[np.linspace(0, idx.size - 1, most).round().astype(int)]


def _refs(obs, rank, a, b, n, *, edges: bool) -> list[int]:
    """The three best-ranked neighbours present throughout rows a..b-1 (and at the edge rows
    a-1 and b where they exist, with ``edges``)."""
    lo, hi = (max(a - 1, 0), min(b + 1, n)) if edges else (a, b)
    block = obs[lo:hi]
    out = []
    for j in rank:
        if block[:, j].all():
            out.append(j)
            if len(out) == 3:
                break
    return out


def _frames(p1, p2, p3) -> np.ndarray:
    """Per-frame rotation (frames, 3, 3), columns the local axes: x along p2 - p1, y = x × (p3 - p1),
    z = y × x (all unit); local coordinates of p are (p - p1) @ R."""
    ex = p2 - p1
    ex = ex / np.linalg.norm(ex, axis=1, keepdims=True)
    ey = np.cross(ex, p3 - p1)
    ey = ey / np.linalg.norm(ey, axis=1, keepdims=True)
    ez = np.cross(ey, ex)
    return np.stack([ex, ey, ez], axis=2)


def _poly2(z: np.ndarray) -> np.ndarray:
    """Degree-2 polynomial design matrix of (rows, 3) inputs: 1, z_i, z_i z_j (i <= j)."""
    i, j = np.triu_indices(z.shape[1])
    return np.column_stack([np.ones(z.shape[0]), z, z[:, i] * z[:, j]])


def _nadaraya_watson(z: np.ndarray, z_train: np.ndarray, y_train: np.ndarray, spread: float) -> np.ndarray:
    """GRNN (Specht 1991) = Nadaraya-Watson regression: Gaussian kernel exp(-ln2 (d/spread)²)
    (weight 1/2 at distance ``spread``, MATLAB newgrnn's radial basis), stable in logs."""
    d2 = np.maximum((z * z).sum(axis=1)[:, None] + (z_train * z_train).sum(axis=1)[None, :] - 2.0 * z @ z_train.T, 0.0)
    logk = -_LN2 * d2 / spread**2
    logk -= logk.max(axis=1, keepdims=True)
    w = np.exp(logk)
    return (w @ y_train) / w.sum(axis=1, keepdims=True)


def _log_kde(d: np.ndarray, sample: np.ndarray) -> np.ndarray:
    """Log of a Gaussian kernel density of ``sample`` (mm) at ``d`` (any shape); bandwidth by
    the normal reference rule with a robust spread (median absolute deviation / 0.6745, as
    MATLAB's ksdensity), floored at 0.01 mm."""
    if sample.size == 0:
        return np.zeros(d.shape)
    sig = np.median(np.abs(sample - np.median(sample))) / 0.6745
    if sig <= 0:
        sig = sample.std()
    bw = max(sig * (4.0 / (3.0 * sample.size)) ** 0.2, 0.01)
    norm = np.log(sample.size * bw * np.sqrt(2 * np.pi))
    # exact on a grid (step bw/4) over the samples' range +- 8 bandwidths, interpolated there;
    # exact at each query outside it (few: the implausible fills)
    lo, hi = sample.min() - 8 * bw, sample.max() + 8 * bw
    grid = np.linspace(lo, hi, int(min(4096, max(16, np.ceil((hi - lo) / (bw / 4)) + 1))))
    flat = d.ravel()
    out = np.empty(flat.shape)
    inside = (flat >= lo) & (flat <= hi)
    out[inside] = np.interp(flat[inside], grid, _logsumexp_kernel(grid, sample, bw))
    out[~inside] = _logsumexp_kernel(flat[~inside], sample, bw)
    return out.reshape(d.shape) - norm


def _logsumexp_kernel(points: np.ndarray, sample: np.ndarray, bw: float) -> np.ndarray:
    """log Σ_s exp(-((p - s) / bw)² / 2) for each point (stable)."""
    if points.size == 0:
        return np.zeros(0)
    u = (points[:, None] - sample[None, :]) / bw
    e = -0.5 * u * u
    top = e.max(axis=1)
    return top + np.log(np.exp(e - top[:, None]).sum(axis=1))


def _masked_mean(stack: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Mean over models of the valid fills per row; NaN where none."""
    cnt = valid.sum(axis=0)
    tot = np.where(valid[..., None], stack, 0.0).sum(axis=0)
    out = np.full(tot.shape, np.nan)
    out[cnt > 0] = tot[cnt > 0] / cnt[cnt > 0, None]
    return out
