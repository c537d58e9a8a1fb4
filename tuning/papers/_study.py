"""What the papers' tuning studies share (`jarc tune quarter-car|cylinder`): the race's
settings as one validated object, turned into the search objects, their budgets and the
comparison's record. Every field is named after the command line's flag (`steps` is
`--steps`), so a bad setting's error names the flag too."""

import dataclasses
import math

import jarc

from .._core import ConfigError, check_int, check_positive, is_int, parse_risk
from ..estimators import Auto, Pathwise, Smoothed
from ..experiments import compare_designs, heldout_chunk
from ..search import (
    CMAES,
    IPOP,
    Adam,
    Budget,
    GridSearch,
    LevenbergMarquardt,
    RandomSearch,
    Screened,
    TrustRegion,
)


#: The gradient run's step rules (`method`): Levenberg-Marquardt, the trust region, Adam.
METHODS = ("lm", "trust", "adam")
#: The gradient estimators a study names (`estimator`).
ESTIMATORS = ("pathwise", "smoothed", "auto")
#: The baseline searches a study races against the tuner (`baselines`).
BASELINES = ("random", "cma", "grid")
#: JAX's integer seeds: a signed 64-bit integer (`jax.random.key`); a study takes the
#: non-negative ones.
MAX_SEED = 2**63 - 1


#: The command-line form of the fields both studies share: field -> (type, help); `bool` is a
#: switch. A paper's `FLAGS` lists the flags it takes, these among them.
FLAGS = {
    "steps": (int, "optimiser steps"),
    "members": (int, "training members per step"),
    "validation_members": (int, "validation members"),
    "risk": (str, "mean, cvar:ALPHA or blend:WEIGHT:ALPHA over the members"),
    "estimator": (str, "pathwise, smoothed or auto (tuning.estimators.Auto: checked per gain)"),
    "pairs": (int, "antithetic pairs (smoothed estimator)"),
    "screen": (
        int,
        "random candidates screened on the validation set; the best (or the paper's design) "
        "starts the gradient (0: start at the paper's)",
    ),
    "learning_rate": (float, "Adam rate on log gains (relative change per step)"),
    "method": (
        str,
        "the gradient run's steps: lm (Levenberg-Marquardt on the residuals, forward-mode "
        "Jacobian, step control on validation and margins; pathwise only), trust (steepest "
        "descent in a trust region) or adam (optax Adam, the best iterate by validation); by "
        "default lm with the pathwise estimator, trust with the others",
    ),
    "starts": (int, "the screen's best points refined at once (lm, trust; adam takes 1)"),
    "fixed_members": (bool, "lm, trust: the same training members at every step"),
    "baselines": (
        str,
        "comma-separated searches on the same validation set: random, cma, grid (2 gains), or none",
    ),
    "baseline_evaluations": (int, "evaluations per baseline (default: the tuner's wall time)"),
    "baseline_batch": (int, "points random search and CMA-ES score per call (0: one)"),
    "cma_restarts": (int, "IPOP restarts of CMA-ES (each with a population twice as large)"),
    "patience": (int, "validations without improvement before a run stops"),
    "seed": (int, "root key of training, validation, held-out"),
    "checkpoint_every": (int, "steps between checkpoints"),
}


def split_names(value, field: str, owner: str) -> tuple[str, ...]:
    """A comma-separated list (the command line's form) or a sequence of names, as a tuple."""
    if isinstance(value, str):
        return tuple(n.strip() for n in value.split(",") if n.strip())
    try:
        return tuple(str(n) for n in value)
    except TypeError:
        raise ConfigError(owner, field, f"must be names, got {value!r}") from None


def check_horizon(owner: str, field: str, horizon, sample_period: float) -> float:
    """A horizon (s): finite, > 0 and a whole number of the controller's samples."""
    check_positive(field, horizon, "s", owner)
    try:
        jarc.extend.num_samples(horizon, 1.0 / sample_period)
    except ValueError as err:
        raise ConfigError(owner, field, f"{horizon:g} s: {err}") from None
    return horizon


@dataclasses.dataclass(frozen=True)
class Study:
    """The race of a paper's tuning study: the tuner (a screen, then a gradient search) and the
    baselines on the same validation set, and what they spend.

    **Fields** (each the command line's flag of the same name):

    - `seed` (in [0, 2^63 - 1]): the root key of the training, validation and held-out
        members (`tuning.experiments.experiment_keys`); the screen's candidates come from
        `seed + 2`, the baselines' from `seed + 1`.
    - `steps`, `members` (training members per step), `validation_members`, `patience`
        (>= 1 each); `learning_rate` (> 0: Adam's rate on log gains, the trust region's first
        radius).
    - `estimator`: `"pathwise"`, `"smoothed"` (`pairs` antithetic pairs) or `"auto"`
        (`tuning.estimators.Auto`: checked per gain).
    - `method`: `"lm"` (`LevenbergMarquardt`, the pathwise estimator only), `"trust"`
        (`TrustRegion`) or `"adam"` (`Adam`); default `"lm"` with the pathwise estimator,
        `"trust"` with the others. `starts`: the screen's best points refined at once (lm,
        trust; default `default_starts`, 1 with adam or without a screen); `fixed_members`:
        the same training members at every step (lm, trust).
    - `screen` (>= 0): random candidates scored before the gradient run (0: it starts at the
        paper's design).
    - `baselines`: names of `BASELINES` (or `"none"`), each raced at the tuner's wall time or
        for `baseline_evaluations` evaluations; `baseline_batch` (>= 0; 0: one point per
        call) points per call; `cma_restarts` (>= 0) IPOP restarts of CMA-ES.
    - `risk`: the objective's risk over the members (`"mean"`, `"cvar:A"`, `"blend:W:A"`);
        a CVaR's tail must hold a member in both the training and the validation batch.
    - `checkpoint_every` (>= 1): steps between checkpoints.
    """

    seed: int = 0
    steps: int = 40
    members: int = 8
    validation_members: int = 16
    risk: str = "mean"
    pairs: int = 8
    screen: int = 32
    learning_rate: float = 0.2
    estimator: str = "pathwise"
    method: str | None = None
    starts: int | None = None
    default_starts: int = 4
    fixed_members: bool = False
    baselines: tuple[str, ...] = ("random", "cma")
    baseline_evaluations: int | None = None
    baseline_batch: int = 16
    cma_restarts: int = 9
    patience: int = 10
    checkpoint_every: int = 5

    owner = "Study"

    def __post_init__(self):
        self._check_study()

    def _set(self, name, value) -> None:
        object.__setattr__(self, name, value)

    def _check_study(self) -> None:
        owner = self.owner
        if not is_int(self.seed) or not 0 <= self.seed <= MAX_SEED:
            raise ConfigError(
                owner,
                "seed",
                f"must be an integer in [0, 2^63 - 1 = {MAX_SEED}] (a JAX key's seed), got "
                f"{self.seed!r}",
            )
        for name, what in (
            ("steps", "optimiser steps"),
            ("members", "members"),
            ("validation_members", "members"),
            ("pairs", "antithetic pairs"),
            ("patience", "validations without improvement"),
            ("checkpoint_every", "steps"),
        ):
            check_int(name, getattr(self, name), 1, what, owner)
        check_int("screen", self.screen, 0, "candidates", owner)
        check_int("cma_restarts", self.cma_restarts, 0, "restarts", owner)
        check_int("baseline_batch", self.baseline_batch, 0, "points per call", owner)
        if self.baseline_evaluations is not None:
            check_int("baseline_evaluations", self.baseline_evaluations, 1, "evaluations", owner)
        self._check_rate_and_method()
        self._check_baselines_and_risk()

    def _check_rate_and_method(self) -> None:
        owner = self.owner
        rate = self.learning_rate
        if not (isinstance(rate, int | float) and math.isfinite(rate) and rate > 0):
            raise ConfigError(
                owner,
                "learning_rate",
                f"must be finite and > 0, got {rate!r} (relative change per step)",
            )
        if self.estimator not in ESTIMATORS:
            raise ConfigError(
                owner, "estimator", f"must be pathwise, smoothed or auto, got {self.estimator!r}"
            )
        if self.method is None:
            self._set("method", "lm" if self.estimator == "pathwise" else "trust")
        if self.method not in METHODS:
            raise ConfigError(
                owner, "method", f"must be one of {', '.join(METHODS)}, got {self.method!r}"
            )
        if self.starts is None:
            adam = self.method == "adam" or self.screen == 0
            self._set("starts", 1 if adam else self.default_starts)
        check_int("starts", self.starts, 1, "points", owner)
        if self.method == "adam" and self.starts != 1:
            raise ConfigError(
                owner, "starts", ": adam refines one start; use --method lm or trust for several"
            )
        if self.method == "adam" and self.fixed_members:
            raise ConfigError(
                owner, "fixed_members", ": adam draws its members anew; use --method lm or trust"
            )
        if self.method == "lm" and self.estimator != "pathwise":
            raise ConfigError(
                owner,
                "method",
                "lm takes the residuals' forward-mode Jacobian (the pathwise derivative); "
                f"--estimator {self.estimator} needs --method trust or adam",
            )
        if self.screen == 0 and self.starts > 1:
            raise ConfigError(
                owner, "starts", "> 1 needs a screen to take them from (--screen >= 1)"
            )

    def _check_baselines_and_risk(self) -> None:
        owner = self.owner
        baselines = split_names(self.baselines, "baselines", owner)
        baselines = () if baselines == ("none",) else baselines
        wrong = [b for b in baselines if b not in BASELINES]
        if wrong:
            raise ConfigError(
                owner,
                "baselines",
                f": unknown {wrong}; choose from {', '.join(BASELINES)} (comma-separated) or none",
            )
        self._set("baselines", baselines)
        try:
            weight, alpha = parse_risk(self.risk)
        except ValueError as err:
            raise ConfigError(owner, "risk", f": {err}") from None
        if alpha is not None and weight > 0:
            for name in ("members", "validation_members"):
                n = getattr(self, name)
                if (1.0 - alpha) * n < 1.0 - 1e-9:
                    flag = "--" + name.replace("_", "-")
                    raise ConfigError(
                        owner,
                        "risk",
                        f"{self.risk}: the CVaR tail (1 - {alpha:g}) x {flag} {n} holds less "
                        f"than one member; give {flag} >= "
                        f"{math.ceil(1.0 / (1.0 - alpha) - 1e-9)} or a lower level",
                    )

    def check_space(self, space) -> None:
        """The settings that depend on the tuned gains (the grid needs exactly 2)."""
        if "grid" in self.baselines and space.size != 2:
            raise ConfigError(
                self.owner,
                "baselines",
                "grid needs exactly 2 tuned gains (a plane, as seed 1's Fig. 16), got "
                f"{space.size} ({', '.join(space.names)}); use random or cma",
            )

    def check_processes(self, processes: int, sets) -> None:
        """Every held-out set (`(field, members)` pairs) gives each of `processes` processes a
        chunk of at least 2 members."""
        for field, n in sets:
            try:
                heldout_chunk(n, processes)
            except ValueError:
                flag = "--" + field.replace("_", "-")
                raise ConfigError(
                    self.owner,
                    field,
                    f"{n} members cannot give each of --num-processes {processes} processes a "
                    f"chunk of at least 2 members; give {flag} >= {2 * processes - 1}",
                ) from None

    # -- the searches --

    def gradient_estimator(self):
        """The tuner's estimator object."""
        if self.estimator == "pathwise":
            return Pathwise()
        if self.estimator == "smoothed":
            return Smoothed(pairs=self.pairs)
        return Auto(pairs=self.pairs)

    def gradient_search(self):
        """The tuner's gradient search."""
        if self.method == "adam":
            return Adam(
                steps=self.steps,
                members=self.members,
                learning_rate=self.learning_rate,
                estimator=self.gradient_estimator(),
                patience=self.patience,
            )
        settings = dict(
            steps=self.steps,
            members=self.members,
            patience=self.patience,
            resample=not self.fixed_members,
        )
        if self.method == "lm":
            return LevenbergMarquardt(**settings)
        return TrustRegion(
            radius=self.learning_rate, estimator=self.gradient_estimator(), **settings
        )

    def tuner(self):
        """The tuner: the screen (the paper's design and `screen` random candidates, key
        `seed + 2`, one per call), then the gradient search from its best `starts` points; the
        gradient search alone without a screen."""
        search = self.gradient_search()
        if not self.screen:
            return search
        screen = RandomSearch(candidates=self.screen + 1, seed=self.seed + 2)
        return Screened(search, screen=screen, starts=self.starts)

    def baseline_searches(self) -> dict:
        """The baselines by name: random search (key `seed + 1`), CMA-ES (pycma seed
        `seed + 1`, `cma_restarts` IPOP restarts), the grid (8 x 8, or the largest square
        within `baseline_evaluations`)."""
        batch = self.baseline_batch or None
        out = {}
        for name in self.baselines:
            if name == "random":
                out[name] = RandomSearch(seed=self.seed + 1, batch=batch)
            elif name == "cma":
                restart = IPOP(self.cma_restarts) if self.cma_restarts else None
                out[name] = CMAES(seed=self.seed + 1, restart=restart, batch=batch)
            else:
                side = 8
                if self.baseline_evaluations:
                    side = max(2, int(math.isqrt(self.baseline_evaluations)))
                out[name] = GridSearch(points_per_axis=side)
        return out

    def budgets(self) -> dict:
        """Each baseline's budget: `baseline_evaluations`, else the tuner's wall time."""
        if self.baseline_evaluations:
            budget = Budget(evaluations=self.baseline_evaluations)
        else:
            budget = Budget(match="tuned")
        return {name: budget for name in self.baselines}

    def settings(self) -> dict:
        """The study's settings as the comparison's record keeps them (JSON values)."""
        return {
            "steps": self.steps,
            "members": self.members,
            "learning_rate": self.learning_rate,
            "patience": self.patience,
            "baselines": list(self.baselines),
            "baseline_evaluations": self.baseline_evaluations,
            "baseline_batch": self.baseline_batch or None,
            "screen_batch": None,
            "compile_first": False,
            "cma_restarts": self.cma_restarts,
            "method": {"lm": "LevenbergMarquardt", "trust": "TrustRegion", "adam": "adam"}[
                self.method
            ],
            "resample": not self.fixed_members,
        }

    def compare(
        self, problem, heldout, *, checkpoints=None, callback=None, log=None, heldout_dir=None
    ):
        """`tuning.experiments.compare_designs` of the tuner against the baselines on
        `problem` and the held-out sets `heldout`."""
        self.check_space(problem.space)
        return compare_designs(
            problem,
            heldout,
            searches={"tuned": self.tuner(), **self.baseline_searches()},
            budgets=self.budgets(),
            seed=self.seed,
            validation_members=self.validation_members,
            checkpoints=checkpoints,
            callback=callback,
            log=log,
            heldout_dir=heldout_dir,
            settings=self.settings(),
        )
