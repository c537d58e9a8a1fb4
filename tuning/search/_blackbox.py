"""Derivative-free searches: random search, CMA-ES (pycma) with IPOP restarts, and a two-gain
grid. Each scores its candidates on the run's validation members, one point per call or a
batch at a time, within the run's budget."""

import dataclasses
import math
import warnings

import jax
import numpy as np

from .._core import ConfigError, check_int, check_positive
from ._base import AbstractSearch, Context


def _check_inside(space, z, name: str) -> np.ndarray:
    lower, upper = space.coordinate_bounds()
    z = np.asarray(z, dtype=float)
    if z.shape != (space.size,):
        raise ValueError(f"{name} must have shape ({space.size},) (one per gain), got {z.shape}")
    outside = [
        f"{n} = {v:.6g}" for n, v, lo, hi in zip(space.names, z, lower, upper) if not lo <= v <= hi
    ]
    if outside:
        raise ValueError(
            f"{name} lies outside the space's bounds (in its coordinates: log of the gain for a "
            f"gain in log coordinates) at {outside}; project it with space.project first"
        )
    return z


#: Random search's candidates under a budget of seconds alone (no count given), and the block
#: they are drawn by.
_UNBOUNDED, _BLOCK = 100_000, 4096


def _draw(space, key, count: int) -> np.ndarray:
    """`count` points uniform in the box of `space`, in its coordinates."""
    lower, upper = space.coordinate_bounds()
    unit = np.asarray(jax.random.uniform(key, (count, space.size)), dtype=float)
    return lower[None, :] + unit * (upper - lower)[None, :]


def _check_batch(owner: str, batch) -> None:
    if batch is not None:
        check_int("batch", batch, 1, "candidates per call", owner)


class _Scored:
    """The evaluations of a black-box search: the history, the best point, and the compiled
    validation loss (one point per call, or `batch` points per call)."""

    def __init__(self, context: Context, batch):
        self.context = context
        self.batch = batch
        self.history: list = []
        self.best_z: np.ndarray | None = None
        self.best_loss = math.inf
        if batch is None:
            self.one = context.programs.one()
        else:
            self.many = context.programs.batched(batch)

    def programs(self, z0):
        if self.batch is None:
            return ((self.context.programs.jitted(), (np.asarray(z0, dtype=float),)),)
        block = self.context.programs.batched(self.batch)
        return ((block, (np.asarray(z0, dtype=float)[None, :],)),)

    def score(self, Z) -> list[float]:
        """Score the rows of `Z`: one call per point, or the batch in wide calls."""
        Z = np.atleast_2d(np.asarray(Z, dtype=float))
        if self.batch is None:
            return [self._record(z, float(self.one(z))) for z in Z]
        losses = np.asarray(self.many(Z), dtype=float)
        return [self._record(z, float(loss)) for z, loss in zip(Z, losses)]

    def _record(self, z, loss: float) -> float:
        # a non-finite loss (a diverged design) is never the best
        if math.isfinite(loss) and (self.best_z is None or loss < self.best_loss):
            self.best_z, self.best_loss = np.array(z), loss
        self.history.append(
            {
                "evaluation": len(self.history),
                "z": np.asarray(z).tolist(),
                "loss": loss,
                "best_loss": self.best_loss,
                "seconds": self.context.seconds(),
            }
        )
        self.context.count(1)
        return loss

    def best(self):
        if self.best_z is None:  # every loss was non-finite: report the first point
            first = self.history[0]["z"] if self.history else None
            return np.asarray(first), math.inf
        return self.best_z, self.best_loss

    def result(self) -> dict:
        best_step = 0
        for h in self.history:
            if h["best_loss"] == self.best_loss and math.isfinite(h["loss"]):
                best_step = h["evaluation"]
                break
        return {"start_val_loss": None, "best_step": best_step, "history": self.history}


@dataclasses.dataclass(frozen=True)
class RandomSearch(AbstractSearch):
    """Random search: candidates drawn uniformly in the box of the space's bounds, in its
    coordinates (log-uniform for a gain in log coordinates), each scored on the validation
    members; with `include_start` the run's start (the problem's design) is candidate 0 and the others
    are drawn.

    **Fields:** `candidates` (>= 1 evaluations, the start included; None: as many as the run's
    budget of evaluations, or under a budget of seconds as many as time allows, drawn 4096 at
    a time from `fold_in(key, block)`), `seed` (an integer: the draws'
    key `jax.random.key(seed)`, same seed same candidates), `batch` (None: one candidate per
    call; else that many per compiled call), `include_start` (default True).
    """

    candidates: int | None = None
    seed: int = 0
    batch: int | None = None
    include_start: bool = True

    name = "random"

    def __post_init__(self):
        if self.candidates is not None:
            check_int("candidates", self.candidates, 1, "evaluations", "RandomSearch")
        check_int("seed", self.seed, 0, "the candidates' key", "RandomSearch")
        _check_batch("RandomSearch", self.batch)

    def init(self, context, starts):
        space = context.problem.space
        candidates = self.candidates
        lazy = candidates is None and context.budget.evaluations is None
        if candidates is None:
            candidates = context.budget.evaluations or _UNBOUNDED
        z0 = None
        if self.include_start:
            z0 = context.problem.start if starts is None else starts[0]
            z0 = _check_inside(space, z0, "the start")
        drawn = candidates if z0 is None else candidates - 1
        if lazy:  # a budget of seconds alone: the candidates drawn a block at a time
            drawn = min(drawn, _BLOCK)
        points = _draw(space, jax.random.key(self.seed), drawn)
        if z0 is not None:
            points = np.concatenate([z0[None, :], points])
        scored = _Scored(context, self.batch)
        return {"points": points, "next": 0, "scored": scored, "lazy": lazy, "blocks": 1}

    def programs(self, context, state):
        return state["scored"].programs(state["points"][0])

    def step(self, context, state):
        width = 1 if self.batch is None else self.batch
        left = context.evaluations_left()
        width = width if left is None else max(1, min(width, left))
        start = state["next"]
        if state["lazy"] and start + width > len(state["points"]):
            space = context.problem.space
            key = jax.random.fold_in(jax.random.key(self.seed), state["blocks"])
            more = _draw(space, key, _BLOCK)
            state = {**state, "points": np.concatenate([state["points"], more])}
            state["blocks"] += 1
        state["scored"].score(state["points"][start : start + width])
        return {**state, "next": start + width}

    def stopped(self, state):
        if state["lazy"]:
            return None
        return "candidates" if state["next"] >= len(state["points"]) else None

    def finite(self) -> bool:
        return self.candidates is not None

    def best(self, state):
        return state["scored"].best()

    def result(self, context, state):
        return state["scored"].result()


@dataclasses.dataclass(frozen=True)
class IPOP:
    """CMA-ES's restart policy (IPOP-CMA-ES, Auger & Hansen 2005): when a run stops on pycma's
    own termination (tolerances, stagnation, a flat fitness), restart with a population
    `factor` times as large from a uniformly random point of the box, up to `restarts` times,
    while budget and time last; the best point over all runs is the result.

    **Fields:** `restarts` (>= 0), `factor` (>= 1)."""

    restarts: int = 9
    factor: int = 2

    def __post_init__(self):
        check_int("restarts", self.restarts, 0, "IPOP restarts", "IPOP")
        check_int("factor", self.factor, 1, "population growth per restart", "IPOP")


@dataclasses.dataclass(frozen=True)
class CMAES(AbstractSearch):
    """CMA-ES (Hansen's pycma, `cma.CMAEvolutionStrategy`) from the run's start within the
    space's box, by ask and tell, in the space's coordinates with pycma's bound handling
    (`"bounds"`: every evaluated point lies inside the box). One step is one generation; a
    generation that would overrun the budget of evaluations is scored only up to it (those
    points count for the best, not for the strategy).

    **Fields:** `sigma0` (> 0: the initial step size in units of $z$; 0.3 is a ~35 % change of
    a gain in log coordinates), `seed` (>= 1: pycma's seed, which takes 0 to mean the clock;
    restart $r$ uses `seed + r` and draws its start from it), `popsize` (the first run's
    population, >= 2; default pycma's $4 + \\lfloor 3\\ln n\\rfloor$), `restart` (an `IPOP`
    policy, or None: one run), `batch` (None: one point per call; else each generation scored
    in compiled calls of that many points: the population at a time).
    """

    sigma0: float = 0.3
    seed: int = 1
    popsize: int | None = None
    restart: IPOP | None = None
    batch: int | None = None

    name = "cma"

    def __post_init__(self):
        check_positive("sigma0", self.sigma0, "step size in units of z", "CMAES")
        check_int("seed", self.seed, 1, "pycma's random seed; 0 would mean the clock", "CMAES")
        if self.popsize is not None:
            check_int("popsize", self.popsize, 2, "candidates per generation", "CMAES")
        if self.restart is not None and not isinstance(self.restart, IPOP):
            raise ConfigError(
                "CMAES",
                "restart",
                f"must be a tuning.search.IPOP policy or None, got {self.restart!r}",
            )
        _check_batch("CMAES", self.batch)

    @property
    def restarts(self) -> int:
        return 0 if self.restart is None else self.restart.restarts

    def init(self, context, starts):
        space = context.problem.space
        z0 = context.problem.start if starts is None else starts[0]
        z0 = _check_inside(space, z0, "the start")
        return {
            "scored": _Scored(context, self.batch),
            "strategy": None,
            "run": -1,
            "start": z0,
            "population": self.popsize,
            "done": False,
        }

    def programs(self, context, state):
        return state["scored"].programs(state["start"])

    def _next_run(self, context, state) -> bool:
        """Start the next run (the first, or an IPOP restart); False when none is left."""
        import cma

        run = state["run"] + 1
        budget = context.budget.evaluations or 100_000
        left = budget - len(state["scored"].history)
        if run > self.restarts or left <= 0:
            return False
        space = context.problem.space
        lower, upper = space.coordinate_bounds()
        start = state["start"]
        if run > 0:  # IPOP: twice as wide, from a random point of the box
            state["population"] = self.restart.factor * state["population"]
            rng = np.random.default_rng(self.seed + run)
            start = lower + rng.uniform(size=space.size) * (upper - lower)
        options = {
            "bounds": [lower.tolist(), upper.tolist()],
            "seed": self.seed + run,
            "maxfevals": left,
            "verbose": -9,
        }
        if state["population"] is not None:
            options["popsize"] = state["population"]
        with warnings.catch_warnings():
            # pycma warns about one-dimensional problems and about its own restarts
            warnings.simplefilter("ignore")
            state["strategy"] = cma.CMAEvolutionStrategy(start.tolist(), self.sigma0, options)
        state["population"] = state["strategy"].popsize
        state["run"] = run
        return True

    def step(self, context, state):
        state = dict(state)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            while state["strategy"] is None or state["strategy"].stop():
                if not self._next_run(context, state):
                    state["done"] = True
                    return state
            strategy = state["strategy"]
            solutions = strategy.ask()
            budget = context.budget.evaluations or 100_000
            left = budget - len(state["scored"].history)
            losses = state["scored"].score(np.asarray(solutions[:left]))
            if len(losses) < len(solutions):  # out of budget mid-generation: not told
                state["done"] = True
                return state
            # pycma ranks the losses: a diverged design is just the worst
            strategy.tell(solutions, [f if math.isfinite(f) else 1e300 for f in losses])
        return state

    def stopped(self, state):
        return "cma" if state["done"] else None

    def finite(self) -> bool:
        return False

    def best(self, state):
        return state["scored"].best()

    def result(self, context, state):
        return state["scored"].result()


@dataclasses.dataclass(frozen=True)
class GridSearch(AbstractSearch):
    """The full grid over a two-gain space, as seed 1's Fig. 16 maps its (p1, eps) plane:
    `points_per_axis` (>= 2) equally spaced values per gain from its lower to its upper bound
    in the space's coordinates (log-spaced for a gain in log coordinates), all
    `points_per_axis`$^2$ combinations, the first gain varying slowest, one per call."""

    points_per_axis: int = 8

    name = "grid"

    def __post_init__(self):
        check_int("points_per_axis", self.points_per_axis, 2, "grid values per gain", "GridSearch")

    def init(self, context, starts):
        space = context.problem.space
        if space.size != 2:
            raise ValueError(
                f"the grid search needs a space of exactly 2 gains, got {space.size} "
                f"({space.names}); use RandomSearch or CMAES for more"
            )
        lower, upper = space.coordinate_bounds()
        axes = [np.linspace(lo, hi, self.points_per_axis) for lo, hi in zip(lower, upper)]
        points = np.array([[a, b] for a in axes[0] for b in axes[1]])
        return {"points": points, "next": 0, "scored": _Scored(context, None)}

    def programs(self, context, state):
        return state["scored"].programs(state["points"][0])

    def step(self, context, state):
        state["scored"].score(state["points"][state["next"]][None, :])
        return {**state, "next": state["next"] + 1}

    def stopped(self, state):
        return "grid" if state["next"] >= len(state["points"]) else None

    def best(self, state):
        return state["scored"].best()

    def result(self, context, state):
        return state["scored"].result()
