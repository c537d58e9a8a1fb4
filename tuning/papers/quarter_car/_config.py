"""Seed 1's tuning study as one validated object: the problem, its held-out sets and the race,
every field named after `jarc tune quarter-car`'s flag."""

import dataclasses

import jarc
from jarc.studies import quarter_car

from ..._core import ConfigError, check_int
from .._study import FLAGS as STUDY_FLAGS, Study, check_horizon, split_names
from ._problem import CONTROLLERS, make_heldout_sets, make_problem, make_space


#: The rows of the quarter car's held-out table: (label, summary key, format).
ROWS = (
    ("force_error_std mean (N)", "force_error_std_mean", "{:.4g}"),
    ("force_error_std p90 (N)", "force_error_std_p90", "{:.4g}"),
    ("force_error_std CVaR0.9 (N)", "force_error_std_cvar90", "{:.4g}"),
    ("force_error_std max (N)", "force_error_std_max", "{:.4g}"),
    ("failure fraction", "failure_fraction", "{:.4g}"),
    ("saturation <= 1% (members)", "within_limits", "{:.4g}"),
    ("sine test: indicator mean (N)", "test_indicator_mean_mean", "{:.3g}"),
    ("sine test: Ind <= 2.5 N (members)", "test_within_limits", "{:.3g}"),
    ("shifted: force_error_std mean (N)", "shifted_force_error_std_mean", "{:.4g}"),
    ("shifted: CVaR0.9 (N)", "shifted_force_error_std_cvar90", "{:.4g}"),
    ("shifted: failure fraction", "shifted_failure_fraction", "{:.4g}"),
    ("stress: force_error_std mean (N)", "stress_force_error_std_mean", "{:.4g}"),
    ("stress: CVaR0.9 (N)", "stress_force_error_std_cvar90", "{:.4g}"),
    ("stress: max (N)", "stress_force_error_std_max", "{:.4g}"),
    ("stress: failure fraction", "stress_failure_fraction", "{:.4g}"),
    ("stress: failed where paper holds", "stress_failures_where_paper_holds", "{:d}"),
    ("stress: saturation <= 1% (members)", "stress_within_limits", "{:.4g}"),
    ("stress: max spectral radius (p90)", "stress_spectral_radius_max_p90", "{:.4g}"),
    ("validation loss", "validation_loss", "{:.4g}"),
    ("rollouts", "rollouts", "{:d}"),
    ("wall seconds", "seconds", "{:.1f}"),
)


#: `jarc tune quarter-car`'s flags: field -> (type, help); `margin` is the switch `--no-margin`.
FLAGS = {
    "controller": (
        str,
        "one-state, two-state, cancellation, eps-adaptive, eps-schedule (the learned eps "
        "schedule of the instability indicator) or lq-arc (the LQ weights with the one-state "
        "ARC, for ride: RMS body acceleration)",
    ),
    "gains": (str, "comma-separated gains to tune (default: the controller's space)"),
    "knots": (
        str,
        "eps-schedule only: the indicator's knots, a count (evenly spaced over 0-20 N, count "
        "+ 1 gains) or comma-separated values in N (default: 0,2.5,5,7.5,10,20)",
    ),
    "heldout": (int, "held-out members (random roads)"),
    "test_members": (int, "held-out members of the paper's sine-road test"),
    "horizon": (float, "training horizon, s"),
    "heldout_horizon": (float, "held-out horizon, s"),
    "margin": (bool, "no stability margin: neither its barrier in the loss nor its check"),
    "stress_members": (
        int,
        "stress-set members (rough roads, stiff oil, a slow valve) in every evaluation (0: none)",
    ),
    "stress_heldout": (int, "held-out stress-set members (3 s, the margins reported; 0: none)"),
    **{k: v for k, v in STUDY_FLAGS.items() if k != "patience"},
}


def parse_knots(owner: str, text, controller: str):
    """The eps schedule's knots as a tuple of floats (None when not given): a count (evenly
    spaced over 0-20 N, `jarc.control.even_knots`), or values in N, comma-separated or a
    sequence."""
    if text is None:
        return None
    if controller != "eps-schedule":
        raise ConfigError(
            owner, "knots", f": only --controller eps-schedule has knots, not {controller}"
        )
    parts = split_names(text, "knots", owner) if isinstance(text, str) else tuple(text)
    try:
        if len(parts) == 1:
            count = parts[0]
            if isinstance(count, str):
                number = float(count)
                if not number.is_integer():
                    raise ValueError(
                        f"a single value is a count of knots, a whole number >= 2, got {count}; "
                        "give the knots themselves comma-separated (N)"
                    )
                count = int(number)
            return jarc.control.even_knots(count)
        return jarc.control.check_knots("knots", [float(p) for p in parts], "N")
    except ValueError as err:
        shown = text if isinstance(text, str) else ",".join(str(p) for p in text)
        message = (
            str(err)
            if "could not convert" not in str(err)
            else ("the knots must be numbers in N (or one count)")
        )
        raise ConfigError(owner, "knots", f"{shown!r}: {message}") from None


@dataclasses.dataclass(frozen=True)
class Config(Study):
    """`jarc tune quarter-car`'s study of seed 1, validated when built (no JAX work): the
    problem (`make_problem`), its held-out sets (`make_heldout_sets`) and the race
    (`tuning.papers.Study`'s fields, with this paper's defaults: risk `"cvar:0.75"`, a screen
    of 32, 4 starts, a learning rate of 0.2).

    **Fields** (beside `Study`'s; each the command line's flag):

    - `controller`: a `CONTROLLERS` name.
    - `gains`: the gains to tune (names, or comma-separated; default the controller's space).
    - `knots`: eps-schedule only: a count (evenly spaced over 0-20 N, count + 1 gains) or the
        indicator's knots in N.
    - `horizon`, `heldout_horizon` (s, whole numbers of the controller's samples).
    - `heldout`, `test_members` (>= 1): held-out members on random roads and of the paper's
        sine-road test; `stress_heldout` (>= 0): held-out stress members.
    - `margin`: the stability margin's barrier in the loss and its check in the steps.
    - `stress_members` (>= 0): stress members in every evaluation.
    - `estimator`: default `"pathwise"` for one-state (its gradient check passes), `"auto"`
        for the others.
    - `uncertainty`: the training members' `jarc.Uncertainty` (default
        `jarc.studies.quarter_car.default_uncertainty()`; e.g. one identified from a rig's
        logs); the held-out sets keep the default.

    **Raises:** `tuning.ConfigError` (a `ValueError`) naming the field, the value and the unit.
    """

    controller: str = "one-state"
    gains: tuple | None = None
    knots: tuple | None = None
    horizon: float = 1.0
    heldout_horizon: float = 3.0
    heldout: int = 512
    test_members: int = 32
    stress_heldout: int = 256
    margin: bool = True
    stress_members: int = 4
    uncertainty: object = None
    risk: str = "cvar:0.75"
    estimator: str | None = None

    owner = "quarter_car.Config"
    FLAGS = FLAGS

    def __post_init__(self):
        owner = self.owner
        if self.controller not in CONTROLLERS:
            raise ConfigError(
                owner,
                "controller",
                f": unknown {self.controller!r}; choose from {', '.join(CONTROLLERS)}",
            )
        if self.estimator is None:
            self._set("estimator", "pathwise" if self.controller == "one-state" else "auto")
        self._check_study()
        self._set("knots", parse_knots(owner, self.knots, self.controller))
        try:
            full = make_space(self.controller, knots=self.knots)
        except ValueError as err:
            raise ConfigError(
                owner, "controller", f"{self.controller}: not supported for tuning ({err})"
            ) from None
        names = full.names if self.gains is None else split_names(self.gains, "gains", owner)
        unknown = [n for n in names if n not in full.names]
        if not names or unknown:
            raise ConfigError(
                owner,
                "gains",
                f": unknown gain(s) {unknown or [self.gains]} for {self.controller}; choose "
                f"from {', '.join(full.names)} (comma-separated)",
            )
        if len(set(names)) != len(names):
            raise ConfigError(owner, "gains", f": a gain is named twice in {self.gains!r}")
        self._set("gains", tuple(names))
        for name, what in (("heldout", "members"), ("test_members", "members")):
            check_int(name, getattr(self, name), 1, what, owner)
        for name in ("stress_members", "stress_heldout"):
            check_int(name, getattr(self, name), 0, "members", owner)
        setup = quarter_car.QuarterCarSetup()
        adaptive = self.controller in ("eps-adaptive", "eps-schedule")
        period = 1.0 / (setup.adaptation_sample_rate if adaptive else setup.sample_rate)
        check_horizon(owner, "horizon", self.horizon, period)
        check_horizon(owner, "heldout_horizon", self.heldout_horizon, period)
        if self.uncertainty is not None and not isinstance(self.uncertainty, jarc.Uncertainty):
            raise ConfigError(
                owner,
                "uncertainty",
                f"must be a jarc.Uncertainty or None, got {self.uncertainty!r}",
            )
        self.check_space(full.select(names))

    def heldout_members(self) -> tuple:
        """The held-out sets' `(field, members)`."""
        sets = (("heldout", self.heldout), ("test_members", self.test_members))
        return sets + ((("stress_heldout", self.stress_heldout),) if self.stress_heldout else ())

    def problem(self):
        """The tuning problem (`make_problem`), on `uncertainty` when given."""
        problem = make_problem(
            self.controller,
            gains=list(self.gains),
            horizon=self.horizon,
            risk=self.risk,
            margin=self.margin,
            stress_members=self.stress_members,
            knots=self.knots,
        )
        if self.uncertainty is not None:
            problem = problem.replace(uncertainty=self.uncertainty)
        return problem

    def heldout_sets(self, key):
        """The held-out sets (`make_heldout_sets`) of the held-out key `key`."""
        return make_heldout_sets(
            self.controller,
            key=key,
            horizon=self.heldout_horizon,
            members=self.heldout,
            test_members=self.test_members,
            stress_members=self.stress_heldout,
            knots=self.knots,
        )

    def record(self) -> dict:
        """What `summary.json` says of the problem beside the comparison."""
        uncertainty = self.uncertainty or quarter_car.default_uncertainty()
        return {
            "system": "quarter-car",
            "controller": self.controller,
            "knots": None if self.knots is None else list(self.knots),
            "risk": self.risk,
            "uncertainty": uncertainty.to_json(),
        }
