"""Weighted PCA regression (Kieu et al. 2022, Eq. 1-6) for marker gaps.

The paper's first method, without the locality mask: for each gap g, eigenspaces U of the
training data and Ũ^g of the training data with gap g applied, the k x k map T^g by least
squares (Eq. 2), the residual of Eq. 3 and its weight W (inverse eigenvalues, floored), the
coefficients α by weighted least squares (Eq. 5), and M* = M Σ α_g Ũ^g T^g Uᵀ (Eq. 6).  It is
:class:`~markerfill.methods.lwpca.LWPCA` with the mask switched off (σ_t = σ_s = ∞) and the
paper's settings (global coordinates, one gap applied at a time, α from Eq. 5): kept as the
faithful reference beside the refined default.
"""

from __future__ import annotations

import math

from .base import Interval, Options, register
from .lwpca import LWPCA, _Params


@register
class WPCA(LWPCA):
    """Weighted PCA regression (Eq. 1-6): no locality mask, the paper's settings.

    Parameters
    ----------
    energy : fraction of the eigenvalue sum kept by the principal subspaces (chooses k).
    threshold : residual-covariance eigenvalues below ``threshold`` x the largest are raised to
        it before W = inverse eigenvalues.
    flank : observed frames either side of a gap included in its test matrix M, frames.
    window : longest run of gap frames solved in one test matrix, frames.
    n_chunks : most training chunks (of the test matrix's length) used per test matrix.
    self_train : also train from the gappy trial itself (its complete frames and chunks).
    """

    name = "wpca"
    summary = "weighted PCA regression (Kieu et al. 2022, Eq. 1-6), no locality mask"
    parameter_constraints = {
        "energy": Interval(float, 0, 1, closed="right"),
        "threshold": Interval(float, 0, 1, closed="right"),
        "flank": Interval(int, 0, None),
        "window": Interval(int, 10, None),
        "n_chunks": Interval(int, 0, None),
        "self_train": Options(True, False),
    }

    def __init__(self, energy=0.999, threshold=1e-3, flank=60, window=1000, n_chunks=8, self_train=True):
        self.energy = energy
        self.threshold = threshold
        self.flank = flank
        self.window = window
        self.n_chunks = n_chunks
        self.self_train = self_train

    def validate(self) -> None:
        for pname in ("energy", "threshold"):
            v = getattr(self, pname)
            if isinstance(v, int) and not isinstance(v, bool):
                setattr(self, pname, float(v))
        super(LWPCA, self).validate()

    def _params(self) -> _Params:
        return _Params(math.inf, math.inf, float(self.energy), float(self.threshold),
                       frame="global", alpha="eq9", pattern="gap", ramp=False)

    def _flank(self) -> int:
        return int(self.flank)
