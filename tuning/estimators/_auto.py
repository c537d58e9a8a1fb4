"""The estimator chosen per coordinate by the check at the start of a run."""

import dataclasses

import jax
import jax.numpy as jnp

from .._core import check_int, check_positive, is_number
from ._base import AbstractEstimator, Estimate
from ._blend import Blend
from ._check import check_estimators, choose
from ._pathwise import Pathwise
from ._per_coordinate import PerCoordinate
from ._smoothed import Smoothed


@dataclasses.dataclass(frozen=True)
class Auto(AbstractEstimator):
    """The estimator per coordinate chosen by `check_estimators` at the start of a run, on
    the validation members (`choose`: pathwise where it passes, smoothed elsewhere); `pairs`,
    `sigma` as `Smoothed`, `windows`, `points`, `tolerance` as `check_estimators`. The report
    is kept in the run's result (`estimator_report`) and the chosen estimator in its
    `estimator`.

    With `window` (s, or None: default), the truncated gradient (`Pathwise(window)`) is
    checked too and taken where the pathwise gradient fails and it passes; with `blend`
    (default False), a coordinate where nothing first-order passes takes the blend
    (`Blend(Pathwise(window), Smoothed(pairs, sigma), confidence)`, checked and reported too)
    instead of the smoothed estimate alone.

    An `Auto` computes nothing itself: `resolve` turns it into the estimator a run takes (one
    estimator, or a `PerCoordinate`), which a run then keeps for every step."""

    pairs: int = 8
    sigma: float = 0.05
    windows: tuple[float, ...] = (0.05, 0.2)
    points: int = 5
    tolerance: float = 0.2
    window: float | None = None
    blend: bool = False
    confidence: float = 3.0

    def __post_init__(self):
        check_int("pairs", self.pairs, 1, "antithetic pairs", "Auto")
        check_positive("sigma", self.sigma, "smoothing scale in units of z", "Auto")
        object.__setattr__(self, "windows", tuple(self.windows))
        check_int("points", self.points, 2, "offsets per window", "Auto")
        check_positive("tolerance", self.tolerance, "relative error", "Auto")
        if self.window is not None:
            if not is_number(self.window):
                raise ValueError(f"Auto.window must be a number of seconds, got {self.window!r}")
            check_positive("window", self.window, "s, a whole number of controller samples", "Auto")
        if not isinstance(self.blend, bool):
            raise ValueError(f"Auto.blend must be True or False, got {self.blend!r}")
        if self.blend:
            self._blend()

    def _blend(self) -> Blend:
        return Blend(Pathwise(self.window), Smoothed(self.pairs, self.sigma), self.confidence)

    def candidates(self) -> dict[str, AbstractEstimator]:
        """The estimators the check may choose, by their report names."""
        out = {"pathwise": Pathwise(), "smoothed": Smoothed(self.pairs, self.sigma)}
        if self.window is not None:
            out["truncated"] = Pathwise(self.window)
        if self.blend:
            out["blend"] = self._blend()
        return out

    def __call__(self, loss, z, key, members, *, noise=None, variance: bool = False) -> Estimate:
        raise ValueError(
            "tuning.estimators.Auto chooses an estimator per coordinate at the start of a run "
            "(Auto.resolve); run it through tuning.run, tuning.tune or tuning.refine, or call "
            "the estimator its resolve returns"
        )

    def rollouts_per_member(self) -> int:
        raise ValueError("Auto costs what the estimator it resolves to costs (Auto.resolve)")

    def labels(self, size: int) -> tuple[str, ...]:
        return ("auto",) * size

    def check(self, problem) -> None:
        if self.window is not None:
            Pathwise(self.window).check(problem)

    def resolve(self, loss, z, key, members, *, names=None, noise=None):
        """Check the candidates at `z` on members `members` of `key` (`check_estimators`, the
        smoothed estimates drawn from `noise`, default `fold_in(key, 1)`) and return
        `(estimator, report)`: one estimator where every coordinate chose the same, else a
        `PerCoordinate`."""
        smoothing_key = jax.random.fold_in(key, 1) if noise is None else noise
        z = jnp.asarray(z)
        extra = {}
        if self.window is not None:
            windowed = loss.windowed(self.window)
            _, extra["truncated"] = jax.jit(jax.value_and_grad(windowed.scalar))(z, key, members)
        if self.blend:
            blend = self._blend()
            run = jax.jit(
                lambda z, key, indices, sigma, draws: blend.parts(
                    loss, z, key, indices, sigma, draws
                )
            )
            extra["blend"] = run(
                z, key, members, jnp.asarray(self.sigma, dtype=z.dtype), smoothing_key
            ).grad
        report = check_estimators(
            loss,
            z,
            key,
            members,
            windows=self.windows,
            points=self.points,
            tolerance=self.tolerance,
            pairs=self.pairs,
            sigma=self.sigma,
            smoothing_key=smoothing_key,
            names=names,
            extra=extra,
        )
        labels = choose(report, fallback="blend" if self.blend else "smoothed")
        candidates = self.candidates()
        chosen = tuple(candidates[label] for label in labels)
        estimator = chosen[0] if len(set(chosen)) == 1 else PerCoordinate(chosen)
        return estimator, report

    def fingerprint(self) -> dict:
        return dataclasses.asdict(self)
