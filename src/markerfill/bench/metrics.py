"""Errors of one fill over the scored (missing) entries only, in mm.

- ``mse``: the paper's Eq. 15: sum of squared coordinate errors / number of missing coordinate
  entries (mm²);
- ``mae``: mean absolute coordinate error (mm), what the public reference code reports;
- ``e3d``: mean Euclidean distance between filled and true positions (mm), the headline;
- ``e3d_max``: the largest such distance (mm).

Samples the method left missing (NaN) are not scored but counted in ``unfilled``; ``scored``
is the number of samples the errors are averaged over (``missing - unfilled``).  When every
scored sample is unfilled the errors are NaN.
"""

from __future__ import annotations

import numpy as np

__all__ = ["METRICS", "errors"]

METRICS = ("mse", "mae", "e3d", "e3d_max")


def errors(filled: np.ndarray, truth: np.ndarray, mask: np.ndarray) -> dict:
    """Error figures of ``filled`` against ``truth`` (both (frames, markers, 3) mm) over ``mask``.

    Returns a dict with ``mse mae e3d e3d_max`` (floats, NaN when nothing was filled), and the
    counts ``missing`` (scored samples) and ``unfilled`` (of those, left NaN by the method).
    """
    mask = np.asarray(mask, dtype=bool)
    est = filled[mask]  # (n, 3)
    ref = truth[mask]
    done = np.isfinite(est).all(axis=1)
    out = {"missing": int(mask.sum()), "unfilled": int((~done).sum())}
    if not done.any():
        out.update(dict.fromkeys(METRICS, float("nan")))
        return out
    diff = est[done] - ref[done]
    dist = np.sqrt((diff**2).sum(axis=1))
    out["mse"] = float((diff**2).sum() / diff.size)
    out["mae"] = float(np.abs(diff).mean())
    out["e3d"] = float(dist.mean())
    out["e3d_max"] = float(dist.max())
    return out
