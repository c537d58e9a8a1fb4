"""Seed 2's tuning study as one validated object: the problem, its held-out sets, the race or
the tracking-communication front, every field named after `jarc tune cylinder`'s flag."""

import dataclasses
import math

import jarc
from jarc.studies import cylinder

from ..._core import ConfigError, check_int, check_nonnegative, check_positive
from ...experiments import pareto_sweep
from .._study import FLAGS as STUDY_FLAGS, Study, check_horizon, split_names
from ._problem import (
    RATE_SCALE,
    SPACES,
    TRIGGERS,
    make_heldout_sets,
    make_objective,
    make_problem,
    make_scenario,
    make_space,
)


#: The units of the cylinder's held-out metrics.
UNITS = {
    "l1_mm_s": "mm s",
    "l2sq_mm2_s": "mm^2 s",
    "max_mm": "mm",
    "transmissions_per_s": "1/s",
    "drop_fraction": "-",
    "command_saturation_fraction": "-",
}
#: The adaptation rates a study runs: the tamed ones, or the printed Gamma.
GAMMAS = ("tamed", "paper")
#: The steps and the patience of each front point's run (`pareto`) unless given: a front's
#: warm-started runs adjust a neighbour's optimum through a noisy validation (measured: 6
#: weights, 50 steps and patience 10 gave 4 distinct front points, 80 and 25 gave 5).
PARETO_STEPS = 80
#: The patience of each front point's run (`pareto`) unless given (see `PARETO_STEPS`).
PARETO_PATIENCE = 25
#: The controllers a front is drawn beside, each with the paper's design on the same held-out
#: members: ET-ARC (when the front is another trigger's), Exp. 1's C1 and C2, and the
#: time-triggered ARC (every sample sent).
PARETO_COMPARED = ("etarc", "c1", "c2", "arc")
#: The learning rate of a warm-started front point, relative to `learning_rate`.
WARM_START_RATE = 1.0 / 3.0
#: The reference point of the fronts' hypervolume, relative to the paper design's coordinates.
HYPERVOLUME_REFERENCE = 1.1
#: The stress members' int z1^2 limits: the paper design's mean on other draws (`probe`), or
#: the paper design's on the validation set's own stress members (`validation`).
STRESS_LIMITS = ("probe", "validation")


#: `jarc tune cylinder`'s flags: field -> (type, help).
FLAGS = {
    "trigger": (
        str,
        "etarc (k1, K2, K3, trigger.sigma, trigger.m), c1 or c2 (k1, K2, K3, trigger.m), arc or "
        "rc (k1, K2, K3)",
    ),
    "network": (
        str,
        "ideal, ratecap:RATE (updates/s) or congestion, optionally @PERIOD (s, the "
        "controller's 0.001)",
    ),
    "gamma": (str, "tamed or paper (the printed Gamma)"),
    "relaxation": (
        float,
        "experiment: train on a straight-through trigger of temperature T (V; hard forward, "
        "sigmoid backward); every reported number from the hard trigger",
    ),
    "space": (
        str,
        "design (k1, K2, K3 and the trigger's thresholds) or full (also w2 and the 7 "
        "adaptation rates Gamma[0]..Gamma[6]), every gain in log coordinates",
    ),
    "bounds": (str, "NAME=LOW:HIGH,... replacing the space's default bounds (gain units)"),
    "rate_limit": (
        str,
        "mean transmissions/s allowed (a constraint), paper (the paper design's mean on "
        "training draws) or none",
    ),
    "drop_limit": (
        str,
        "mean drop fraction allowed (in (0, 1]) over a network that drops, paper or none",
    ),
    "certify": (int, "Exp. 2 S-curve members per evaluation that must meet the rate budget too"),
    "rate_weight": (float, "weight of transmissions_per_s / 150 in the loss (>= 0)"),
    "pareto": (
        str,
        "W1,W2,...: the tracking-communication front, one tuning per communication weight "
        "(warm-started from its neighbour); writes pareto.json and pareto.png",
    ),
    "grid": (int, "with --pareto: the (sigma, m) grid's values per threshold (0: none)"),
    "heldout": (int, "held-out members of each held-out set"),
    "stress_members": (
        int,
        "stress members per evaluation and network (sinusoids of 0.10 m at 1.0-1.4 Hz, "
        "1.0-1.5x the valve's no-load speed; 0: none)",
    ),
    "stress_horizon": (float, "horizon of the stress members in training, s"),
    "stress_limit": (
        str,
        "the stress members' int z1^2 limits: probe (the paper design's mean on other draws) "
        "or validation (its own on the validation set's stress members)",
    ),
    "stress_heldout": (int, "held-out stress members per network (10 s; 0: none)"),
    "horizon": (float, "training horizon, s"),
    "heldout_horizon": (float, "held-out horizon, s (default: the full Exp. 2 S-curve)"),
    **STUDY_FLAGS,
}


def parse_bounds(owner: str, text):
    """`NAME=LOW:HIGH,...` (or a mapping) as `{name: (low, high)}`, None when not given."""
    if not text:
        return None
    if not isinstance(text, str):
        return {str(k): (float(v[0]), float(v[1])) for k, v in dict(text).items()}
    bounds = {}
    for item in (p.strip() for p in text.split(",") if p.strip()):
        name, _, span = item.partition("=")
        low, _, high = span.partition(":")
        name = name.strip()
        if name in bounds:
            raise ConfigError(
                owner, "bounds", f": {name!r} is given twice in {text!r}; give each gain once"
            )
        try:
            bounds[name] = (float(low), float(high))
        except ValueError:
            raise ConfigError(
                owner,
                "bounds",
                f": {item!r} is not NAME=LOW:HIGH (in the gain's unit: k1, K2, K3 1/s, "
                "trigger.sigma -, trigger.m V, w2 N^2 s^2/m^2, Gamma[i] theta_i/(s tau_i))",
            ) from None
        if not all(math.isfinite(v) for v in bounds[name]):
            raise ConfigError(owner, "bounds", f": {item!r}: LOW and HIGH must be finite numbers")
        if not bounds[name][0] < bounds[name][1]:
            raise ConfigError(owner, "bounds", f": {item!r}: LOW must be below HIGH")
    return bounds


def parse_budget(owner: str, field: str, value, unit: str, high: float | None = None):
    """A budget: a number, `"paper"` or `"none"` (None)."""
    if value is None:
        return None
    text = str(value).strip().lower()
    if text in ("paper", "none"):
        return None if text == "none" else "paper"
    try:
        number = float(text)
    except ValueError:
        raise ConfigError(owner, field, f"must be {unit}, paper or none, got {value!r}") from None
    if not (math.isfinite(number) and number > 0 and (high is None or number <= high)):
        span = f"in (0, {high:g}]" if high is not None else "finite and > 0"
        raise ConfigError(owner, field, f"must be {span}, got {value} ({unit})")
    return number


def parse_weights(owner: str, value) -> tuple[float, ...] | None:
    """The front's communication weights (comma-separated or a sequence), sorted, distinct."""
    if value is None:
        return None
    weights = []
    for item in split_names(value, "pareto", owner):
        try:
            weights.append(float(item))
        except ValueError:
            raise ConfigError(
                owner,
                "pareto",
                f": {item!r} is not a communication weight (a number >= 0, dimensionless); "
                "give comma-separated weights",
            ) from None
        if not (math.isfinite(weights[-1]) and weights[-1] >= 0):
            raise ConfigError(
                owner,
                "pareto",
                f": communication weight {item} must be a finite number >= 0 (dimensionless, "
                f"per {RATE_SCALE:g} transmissions/s)",
            )
    if len(weights) < 2:
        raise ConfigError(owner, "pareto", f"needs at least 2 weights, got {value!r}")
    return tuple(sorted(set(weights)))


@dataclasses.dataclass(frozen=True)
class Config(Study):
    """`jarc tune cylinder`'s study of seed 2, validated when built (no JAX work): the problem
    (`make_problem`), its held-out sets (`make_heldout_sets`), and the race
    (`tuning.papers.Study`'s fields with this paper's defaults: risk `"mean"`, a screen of 16,
    Adam at 0.3, one start) or, with `pareto`, the tracking-communication front.

    **Fields** (beside `Study`'s; each the command line's flag):

    - `trigger` (a `TRIGGERS` name), `network` (a network name of
        `jarc.studies.cylinder.make_network`: `ideal`, `ratecap:R`, `congestion`), `gamma`
        (`GAMMAS`), `relaxation` (None, or the straight-through trigger's temperature, V,
        for an event trigger), `space` (`SPACES`), `bounds` (`NAME=LOW:HIGH,...` or a
        mapping replacing the space's default bounds).
    - `rate_limit` (transmissions/s, `"paper"` or None/`"none"`), `drop_limit` (a fraction
        of the sent packets in (0, 1], `"paper"` or None; over a network that drops),
        `certify` (>= 0 Exp. 2 members per evaluation), `rate_weight` (>= 0).
    - `stress_members`, `stress_heldout` (>= 0), `stress_horizon` (s), `stress_limit`
        (`STRESS_LIMITS`).
    - `horizon`, `heldout_horizon` (s, whole numbers of the 1 kHz samples), `heldout` (>= 1).
    - `pareto`: the front's communication weights (>= 2, each >= 0), or None; `grid`: the
        front's (sigma, m) grid's values per threshold (0: none, else >= 2).
    - `steps`, `patience`: default 50 and 10, or 80 and 25 per weight of a front.
    - `uncertainty`: the training draws' `jarc.Uncertainty` (default
        `training_uncertainty(trigger, network)`; e.g. one identified from a rig's logs).

    **Raises:** `tuning.ConfigError` (a `ValueError`) naming the field, the value and the unit.
    """

    trigger: str = "etarc"
    network: str = "ideal"
    gamma: str = "tamed"
    relaxation: float | None = None
    space: str = "design"
    bounds: object = None
    rate_limit: object = "paper"
    drop_limit: object = None
    certify: int = 4
    rate_weight: float = 0.0
    pareto: tuple | None = None
    grid: int = 8
    heldout: int = 256
    stress_members: int = 4
    stress_horizon: float = 4.0
    stress_limit: str = "probe"
    stress_heldout: int = 256
    horizon: float = 2.0
    heldout_horizon: float = 30.0
    uncertainty: object = None
    steps: int | None = None
    patience: int | None = None
    risk: str = "mean"
    screen: int = 16
    learning_rate: float = 0.3
    estimator: str = "auto"
    method: str | None = "adam"
    default_starts: int = 1
    baselines: tuple = ("random", "cma")

    owner = "cylinder.Config"
    FLAGS = FLAGS

    def __post_init__(self):
        owner = self.owner
        self._set("pareto", parse_weights(owner, self.pareto))
        if self.steps is None:
            self._set("steps", PARETO_STEPS if self.pareto else 50)
        if self.patience is None:
            self._set("patience", PARETO_PATIENCE if self.pareto else 10)
        if self.trigger not in TRIGGERS:
            raise ConfigError(
                owner, "trigger", f": unknown {self.trigger!r}; choose from {', '.join(TRIGGERS)}"
            )
        if self.gamma not in GAMMAS:
            raise ConfigError(owner, "gamma", f"must be tamed or paper, got {self.gamma!r}")
        period = cylinder.CylinderSetup().sample_period
        try:
            cylinder.make_network(self.network, period)
        except ValueError as err:
            raise ConfigError(owner, "network", f"{self.network}: {err}") from None
        if self.relaxation is not None:
            if self.trigger in ("arc", "rc"):
                raise ConfigError(
                    owner,
                    "relaxation",
                    f": the time-triggered {self.trigger} has no event decision to relax; use "
                    "etarc, c1 or c2",
                )
            check_positive("relaxation", self.relaxation, "V", owner)
        space = self._check_space()
        self._check_budgets()
        self._check_sizes(period)
        self.check_space(space)

    def _check_space(self):
        owner = self.owner
        if self.space not in SPACES:
            raise ConfigError(
                owner, "space", f"must be one of {', '.join(SPACES)}, got {self.space!r}"
            )
        given = self.bounds
        self._set("bounds", parse_bounds(owner, given))
        try:
            space = make_space(self.trigger, bounds=self.bounds, space=self.space)
        except ValueError as err:
            raise ConfigError(owner, "bounds", f"{given}: {err}") from None
        return space

    def _check_budgets(self) -> None:
        owner = self.owner
        check_nonnegative(
            "rate_weight",
            self.rate_weight,
            f"dimensionless, per {RATE_SCALE:g} transmissions/s",
            owner,
        )
        self._set(
            "rate_limit",
            parse_budget(owner, "rate_limit", self.rate_limit, "a number of transmissions/s"),
        )
        self._set(
            "drop_limit",
            parse_budget(
                owner, "drop_limit", self.drop_limit, "a fraction of the sent packets", high=1.0
            ),
        )
        if self.drop_limit is not None and self.network == "ideal":
            raise ConfigError(
                owner,
                "drop_limit",
                f"{self.drop_limit}: the ideal network drops no packet; train over --network "
                "ratecap:R or congestion to hold a drop fraction",
            )
        if self.pareto:
            if self.trigger in ("arc", "rc"):
                raise ConfigError(
                    owner,
                    "pareto",
                    f": the time-triggered {self.trigger} sends every sample (1000 "
                    "transmissions/s whatever its gains): no communication to trade; use "
                    "etarc, c1 or c2",
                )
            if not isinstance(self.grid, int) or self.grid < 0 or self.grid == 1:
                raise ConfigError(
                    owner,
                    "grid",
                    f"must be 0 (no grid) or an integer >= 2 (values per threshold), got "
                    f"{self.grid!r}",
                )

    def _check_sizes(self, period: float) -> None:
        owner = self.owner
        check_int("certify", self.certify, 0, "members", owner)
        for name in ("stress_members", "stress_heldout"):
            check_int(name, getattr(self, name), 0, "members", owner)
        check_int("heldout", self.heldout, 1, "members", owner)
        self._check_study()
        check_horizon(owner, "horizon", self.horizon, period)
        check_horizon(owner, "heldout_horizon", self.heldout_horizon, period)
        if self.stress_limit not in STRESS_LIMITS:
            raise ConfigError(
                owner, "stress_limit", f"must be probe or validation, got {self.stress_limit!r}"
            )
        check_horizon(owner, "stress_horizon", self.stress_horizon, period)
        if self.uncertainty is not None and not isinstance(self.uncertainty, jarc.Uncertainty):
            raise ConfigError(
                owner,
                "uncertainty",
                f"must be a jarc.Uncertainty or None, got {self.uncertainty!r}",
            )

    def heldout_members(self) -> tuple:
        """The held-out sets' `(field, members)` (the validation members too: the problem's
        probes share them out)."""
        sets = (("heldout", self.heldout), ("validation_members", self.validation_members))
        return sets + ((("stress_heldout", self.stress_heldout),) if self.stress_heldout else ())

    def gain_space(self):
        """The tuned gains' space (`make_space`)."""
        return make_space(self.trigger, bounds=self.bounds, space=self.space)

    def relaxed(self):
        """The training's straight-through trigger (`jarc.control.SigmoidRelaxation`), or None."""
        if self.relaxation is None:
            return None
        return jarc.control.SigmoidRelaxation(self.relaxation, straight_through=True)

    def training(self):
        """`(scenario, paper gains, uncertainty)` of the training draws."""
        from ._problem import training_uncertainty

        scenario, paper = make_scenario(
            self.trigger,
            network=self.network,
            horizon=self.horizon,
            gamma=self.gamma,
            relaxation=self.relaxed(),
        )
        draws = self.uncertainty or training_uncertainty(self.trigger, self.network)
        return scenario, paper, draws

    def problem(self, *, key, probe_dir=None):
        """The tuning problem (`make_problem`, its budgets probed on the paper's design from
        the tuning key `key`); for a front, without a rate budget or certification."""
        front = self.pareto is not None
        problem = make_problem(
            self.trigger,
            network=self.network,
            horizon=self.horizon,
            gamma=self.gamma,
            relaxation=self.relaxed(),
            bounds=self.bounds,
            rate_limit=None if front else self.rate_limit,
            drop_limit=None if front else self.drop_limit,
            certify=0 if front else self.certify,
            rate_weight=0.0 if front else self.rate_weight,
            risk=self.risk,
            key=key,
            probe_members=16 if front else self.validation_members,
            probe_dir=probe_dir,
            stress_members=0 if front else self.stress_members,
            stress_horizon=self.stress_horizon,
            stress_limit=self.stress_limit,
            space=self.space,
            uncertainty=self.uncertainty,
        )
        return problem

    def heldout_sets(self, key):
        """The held-out sets (`make_heldout_sets`) of the held-out key `key` (a front scores
        the first alone, without stress members)."""
        return make_heldout_sets(
            self.trigger,
            key=key,
            network=self.network,
            gamma=self.gamma,
            horizon=self.heldout_horizon,
            members=self.heldout,
            stress_members=0 if self.pareto else self.stress_heldout,
        )

    def record(self, info: dict) -> dict:
        """What `summary.json` says of the problem beside the comparison (`info`: the
        problem's budgets as measured)."""
        relaxation = None
        if self.relaxation is not None:
            relaxation = {
                "temperature_V": self.relaxation,
                "straight_through": True,
                "note": "training only; validation, the baselines and every held-out set run "
                "the hard trigger (a straight-through rollout is the hard one)",
            }
        from ._problem import UNSEEN_REFERENCE

        _, _, draws = self.training()
        return {
            "system": "cylinder",
            "trigger": self.trigger,
            "network": self.network,
            "gamma": self.gamma,
            "relaxation": relaxation,
            "risk": self.risk,
            "objective": info,
            "uncertainty": draws.to_json(),
            "heldout_reference": "the Exp. 2 S-curve",
            "heldout_uncertainty": cylinder.default_uncertainty().to_json(),
            "unseen_reference": UNSEEN_REFERENCE,
        }

    def front(self, problem, heldout, *, checkpoints_dir=None, resume=False, log=None):
        """The tracking-communication front (`tuning.experiments.pareto_sweep` over the
        `pareto` weights, no rate budget), beside the `grid` x `grid` (sigma, m) grid at the
        paper's k (m alone for C1 and C2) and the other controllers of `PARETO_COMPARED` at
        their paper designs, every design on the same held-out members with the hard trigger."""
        compared = {}
        for trigger in (t for t in PARETO_COMPARED if t != self.trigger):
            scenario, gains = make_scenario(
                trigger, network=self.network, horizon=self.heldout_horizon, gamma=self.gamma
            )
            compared[trigger] = (scenario, gains, make_space(trigger).names)
        grid = [n for n in problem.space.names if n.split(".")[-1] in ("sigma", "m")]
        return pareto_sweep(
            problem,
            self.pareto,
            lambda weight: make_objective(
                horizon=self.horizon, communication_weight=weight, risk=self.risk
            ),
            heldout,
            seed=self.seed,
            steps=self.steps,
            patience=self.patience,
            members=self.members,
            validation_members=self.validation_members,
            learning_rate=self.learning_rate,
            warm_start_rate=WARM_START_RATE,
            estimator=self.gradient_estimator(),
            checkpoints_dir=checkpoints_dir,
            checkpoint_every=self.checkpoint_every,
            resume=resume,
            grid_gains=grid if self.grid else (),
            grid_points=self.grid or 8,
            compared=compared,
            reference_factor=HYPERVOLUME_REFERENCE,
            log=log,
        )


def rows(sets) -> tuple:
    """The rows of the cylinder's held-out table for the sets `sets`: (label, summary key,
    format)."""
    labels = {
        "heldout": "",
        "unseen": "unseen: ",
        "ratecap250": "RateCap(250): ",
        "other_gamma": None,
        "stress": "stress: ",
        "stress_ratecap250": "stress RateCap(250): ",
    }
    out = []
    for s in sets:
        label = labels.get(s.name)
        if label is None:  # the other Gamma's set, named by its prefix
            label = s.prefix.replace("_gamma_", " Gamma: ")
        metrics = s.metrics if s.name in ("heldout", "unseen") else ("l2sq_mm2_s", *s.metrics[3:])
        stats = (("mean", "mean"), ("cvar90", "CVaR0.9"))
        for metric in metrics:
            for stat, name in stats + ((("max", "max"),) if s.name.startswith("stress") else ()):
                if stat == "max" and metric != "l2sq_mm2_s":
                    continue
                out.append(
                    (
                        f"{label}{metric} {name} ({UNITS[metric]})",
                        f"{s.prefix}{metric}_{stat}",
                        "{:.4g}",
                    )
                )
        out.append((f"{label}failure fraction", f"{s.prefix}failure_fraction", "{:.4g}"))
        if s.name.startswith("stress"):
            out.append(
                (
                    f"{label}failed where paper holds",
                    f"{s.prefix}failures_where_paper_holds",
                    "{:d}",
                )
            )
    out += [
        ("validation loss", "validation_loss", "{:.4g}"),
        ("rollouts", "rollouts", "{:d}"),
        ("wall seconds", "seconds", "{:.1f}"),
    ]
    return tuple(out)
