"""NumPy ``.npz``: positions (NaN = missing), labels, rate, unit, first_frame, residuals."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..trial import Trial


def read(path: Path) -> Trial:
    with np.load(path, allow_pickle=False) as data:
        missing = [k for k in ("positions", "labels", "rate") if k not in data.files]
        if missing:
            raise ValueError(f"not a markerfill .npz: no {', '.join(missing)}")
        residuals = data["residuals"] if "residuals" in data.files else None
        extras = json.loads(str(data["extras"])) if "extras" in data.files else {}
        return Trial(
            positions=data["positions"].astype(np.float64),
            labels=[str(x) for x in data["labels"]],
            rate=float(data["rate"]),
            unit=str(data["unit"]) if "unit" in data.files else "mm",
            first_frame=int(data["first_frame"]) if "first_frame" in data.files else 1,
            residuals=residuals,
            extras=extras,
        )


def write(trial: Trial, path: Path) -> None:
    arrays = dict(
        positions=trial.positions,
        labels=np.array(trial.labels, dtype=str),
        rate=np.float64(trial.rate),
        unit=np.array(trial.unit),
        first_frame=np.int64(trial.first_frame),
    )
    if trial.residuals is not None:
        arrays["residuals"] = trial.residuals
    jsonable = {k: v for k, v in trial.extras.items() if _is_json(v)}
    if jsonable:
        arrays["extras"] = np.array(json.dumps(jsonable))
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


def _is_json(v) -> bool:
    try:
        json.dumps(v)
        return True
    except (TypeError, ValueError):
        return False
