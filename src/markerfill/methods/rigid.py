"""Rigid fill: the marker carried with the three neighbours most rigidly attached to it.

The acceptance step's second fallback (:func:`markerfill.acceptance.rigid_fill`) as a method
of its own, so the per-gap selection (:mod:`markerfill.selection`) can try it by name.  Each
gap is cut where the set of other missing markers changes (pieces of at least
:data:`markerfill.acceptance.MIN_PIECE` frames); a piece without three neighbours observed
through it stays missing.  Positions mm.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..acceptance import MIN_PIECE, rigid_fill
from ..constraints import split_gap
from ..gaps import Gap
from ..trial import Trial
from .base import FillMethod, Filled, register


@register
class Rigid(FillMethod):
    """Mean position in the frame of the three most rigid observed neighbours, ramped to meet
    the marker's samples at each piece's edges."""

    name = "rigid"
    summary = "carried rigidly with the three most rigid neighbours observed through each gap piece"

    def __init__(self):
        pass

    def fill(self, trial: Trial, gaps: Sequence[Gap], training: Sequence[Trial] = ()) -> Filled:
        out = Filled.empty(trial)
        pos = trial.positions
        miss = np.isnan(pos).any(axis=2)
        ctx = pos.copy()
        cache: dict = {}
        for g in gaps:
            for a, b in split_gap(miss, g.marker, g.first, g.last, MIN_PIECE):
                vals = rigid_fill(pos, ctx, g.marker, a, b, usable=trial.fillable, cache=cache)
                if vals is not None:
                    out.positions[a: b + 1, g.marker] = vals
        return out
