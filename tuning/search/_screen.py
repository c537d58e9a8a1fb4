"""A screen followed by another search: a global look (random candidates on the validation
members) before a local one, which starts from the screen's best points."""

import dataclasses
import math

import numpy as np

from .._core import ConfigError, check_int, get_gain
from ._base import AbstractSearch, Context
from ._blackbox import RandomSearch


def best_points(history, z0, count: int) -> np.ndarray:
    """The `count` best distinct points of a black-box search's `history`, best first; `z0`
    alone when none is finite."""
    ranked = sorted((h for h in history if math.isfinite(h["loss"])), key=lambda h: h["loss"])
    points = []
    for h in ranked:
        if not any(np.allclose(h["z"], p) for p in points):
            points.append(np.asarray(h["z"]))
        if len(points) == count:
            break
    return np.stack(points) if points else np.asarray(z0)[None, :]


@dataclasses.dataclass(frozen=True)
class Screened(AbstractSearch):
    """`screen` (a black-box search, default `RandomSearch(candidates=33, seed=2)`: the
    problem's design and 32 random candidates) on the validation members, then `then` (a
    gradient search: `Adam`, `TrustRegion`, `LevenbergMarquardt`) from the screen's `starts` best
    distinct points, on the same clock. The screen's programs compile with the run's, and
    `then`'s when the screen ends (off the clock under the policy `"before"`). The run's
    result is `then`'s, with the screen's in `RunResult.screen`, the anytime curve the
    screen's and then `then`'s, and the evaluations and rollouts of both.

    **Fields:** `then`, `screen`, `starts` (>= 1; more than one needs a search that runs from
    several: `TrustRegion` or `LevenbergMarquardt`).
    """

    then: AbstractSearch
    screen: AbstractSearch = RandomSearch(candidates=33, seed=2)
    starts: int = 1

    name = "screened"

    def __post_init__(self):
        if not isinstance(self.screen, AbstractSearch) or not isinstance(self.then, AbstractSearch):
            raise ConfigError(
                "Screened", "then", f"screen and then must be search objects, got {self!r}"
            )
        check_int("starts", self.starts, 1, "points", "Screened")
        if self.starts > 1 and self.then.name == "adam":
            raise ConfigError(
                "Screened",
                "starts",
                "> 1 needs a refinement (TrustRegion, LevenbergMarquardt): Adam runs from one",
            )

    def init(self, context: Context, starts):
        z0 = context.problem.start if starts is None else starts[0]
        return {"phase": "screen", "screen": self.screen.init(context, starts), "z0": z0}

    def programs(self, context, state):
        return self.screen.programs(context, state["screen"])

    def start(self, context, state):
        return {**state, "screen": self.screen.start(context, state["screen"])}

    def _begin_then(self, context, state):
        screened = self.screen.result(context, state["screen"])
        screen_result = {
            "fields": screened,
            "evaluations": context.evaluations,
            "seconds": context.seconds(),
            "best": self.screen.best(state["screen"]),
            "rollouts": self.screen.rollouts(state["screen"]),
        }
        points = best_points(screened["history"], state["z0"], self.starts)
        problem = context.problem
        gains = problem.gains(points[0])
        start = ", ".join(f"{n}={float(get_gain(gains, n)):.5g}" for n in problem.space.names)
        context.log(
            f"screened {context.evaluations} candidates in {context.seconds():.1f} s: start at "
            f"{start}"
        )
        inner = self.then.init(context, points)
        context.compile_off_clock(self.then.programs(context, inner))
        inner = self.then.start(context, inner)
        return {**state, "phase": "then", "then": inner, "screen_result": screen_result}

    def step(self, context, state):
        if state["phase"] == "screen":
            state = {**state, "screen": self.screen.step(context, state["screen"])}
            if self.screen.stopped(state["screen"]) is not None:
                state = self._begin_then(context, state)
            return state
        return {**state, "then": self.then.step(context, state["then"])}

    def stopped(self, state):
        if state["phase"] == "screen":
            return None
        return self.then.stopped(state["then"])

    def best(self, state):
        """The screen's best while it runs, then `then`'s (which starts from it)."""
        if state["phase"] == "screen":
            return self.screen.best(state["screen"])
        return self.then.best(state["then"])

    def record(self, state):
        return None if state["phase"] == "screen" else self.then.record(state["then"])

    def checkpoint(self, state):
        return None if state["phase"] == "screen" else self.then.checkpoint(state["then"])

    def finite(self) -> bool:
        return self.screen.finite() and self.then.finite()

    def rollouts(self, state):
        if state["phase"] == "screen":
            return self.screen.rollouts(state["screen"])
        return state["screen_result"]["rollouts"] + self.then.rollouts(state["then"])

    def result(self, context, state):
        from ._base import RunResult

        if state["phase"] == "screen":  # the budget ended the screen
            return self.screen.result(context, state["screen"])
        screen = state["screen_result"]
        z, best = screen["best"]
        screened = RunResult(
            search=self.screen.name,
            gains=context.problem.gains(np.asarray(z)),
            z=np.asarray(z),
            best_val_loss=float(best),
            evaluations=screen["evaluations"],
            rollouts=screen["rollouts"] + screen["evaluations"] * context.members_per_evaluation,
            wall_time=screen["seconds"],
            **screen["fields"],
        )
        return {**self.then.result(context, state["then"]), "screen": screened}
