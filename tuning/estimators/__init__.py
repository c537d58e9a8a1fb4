"""Gradient estimators of the tuning loss, as objects that compute: each
`estimator(loss, z, key, members)` returns an `Estimate` (value, gradient, variance, parts)
and says what it costs per member (`rollouts_per_member`) and what identifies it
(`fingerprint`).

- `Pathwise(window=None)`: reverse mode through the rollouts' discrete adjoint; with a
  `window`, the short-window (truncated) gradient.
- `Smoothed(pairs, sigma)`: antithetic Gaussian smoothing of the exact loss, forward rollouts
  only.
- `Blend(first, second, confidence)`: the inverse-variance blend of a pathwise and a smoothed
  estimate per coordinate (Suh et al. 2022).
- `PerCoordinate(estimators)`: one estimator per gain, each distinct one computed once.
- `Auto(...)`: `check_estimators` at the start of a run chooses per gain (`choose`) and
  `resolve` returns the estimator the run keeps.

`check_estimators` checks estimates against least-squares slopes of the exact loss;
`check_gradient` checks the pathwise gradient against central differences; `blend` is the
blend's per-coordinate rule on given estimates.
"""

from ._auto import Auto as Auto
from ._base import AbstractEstimator as AbstractEstimator, Estimate as Estimate
from ._blend import Blend as Blend, blend as blend
from ._check import check_estimators as check_estimators, choose as choose
from ._gradient_check import check_gradient as check_gradient
from ._pathwise import Pathwise as Pathwise
from ._per_coordinate import PerCoordinate as PerCoordinate
from ._smoothed import Smoothed as Smoothed


__all__ = [
    "AbstractEstimator",
    "Auto",
    "Blend",
    "Estimate",
    "Pathwise",
    "PerCoordinate",
    "Smoothed",
    "blend",
    "check_estimators",
    "check_gradient",
    "choose",
]
