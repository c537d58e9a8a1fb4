"""A learned gain schedule in place of a hand-picked remedy: $\\varepsilon$ as a monotone
piecewise-linear function of the online instability indicator (seed 1, Section 4.4's signal)."""

import math

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._core.custom_types import Array, Float, ScalarLike
from .._core.numerics import leaf, unit_field
from .._core.units import unit_text
from .._core.validation import _concrete, check_finite, check_positive, check_tree_finite
from .base import AbstractController
from .filters import design_bandpass
from .one_state import ARCGains
from .remedies import (
    EpsilonAdaptationState,
    _driven_eps,
    _with_eps,
    adaptation_init,
    indicator_step,
)
from .two_state import TwoStateARCGains


#: The indicator's knots of `EpsilonSchedule` by default, N: 0 (a quiet loop), 2.5 (the
#: paper's Fig. 16 limit), 5 (where the paper's rule starts raising eps, $F_{offset}/2$), 7.5,
#: 10 (twice that) and 20 (the study's instability threshold, `QuarterCarSetup.unstable_threshold`).
DEFAULT_INDICATOR_KNOTS = (0.0, 2.5, 5.0, 7.5, 10.0, 20.0)
#: The default schedule's values at `DEFAULT_INDICATOR_KNOTS`, N^2/s: 15000 up to 5 N, 100000
#: by 10 N (the equilibrium map of the paper's rule, which jumps from its eps_min to eps_max at
#: $F_{offset}/2$ = 5 N), a 500 N^2/s rise on each flat segment.
DEFAULT_SCHEDULE_VALUES = (15000.0, 15500.0, 16000.0, 58000.0, 100000.0, 100500.0)
#: The smallest rise per segment of a default schedule, N^2/s (a flat segment: under 0.1 % of
#: the paper's 15000, and the lower bound of `tuning.GainSpace.default_eps_schedule`).
FLAT_RISE = 10.0


def even_knots(count: int, top: float = 20.0) -> tuple[float, ...]:
    """`count` knots evenly spaced over [0, `top`] N of the indicator (default: 0 to the
    study's instability threshold, 20 N): a schedule's resolution as one number (`jarc tune
    quarter-car --controller eps-schedule --knots COUNT`, the scaling study's problems).

    **Raises:** `ValueError` for fewer than 2 knots or a `top` that is not positive, naming
    the value and its unit."""
    if int(count) != count or count < 2:
        raise ValueError(f"knots: need an integer count >= 2, got {count!r}")
    if not (math.isfinite(top) and top > 0):
        raise ValueError(f"knots: the top knot must be positive and finite, got {top!r} N")
    return tuple(float(v) for v in np.linspace(0.0, top, int(count)))


def check_knots(name: str, knots, unit: str) -> tuple[float, ...]:
    """`knots` as a tuple of floats, or `ValueError` naming `name`, the values and `unit`:
    at least 2, finite and strictly increasing (the abscissae of a piecewise-linear map)."""
    values = tuple(float(k) for k in np.asarray(knots, dtype=float).reshape(-1))
    if len(values) < 2:
        raise ValueError(f"{name} needs at least 2 knots, got {values} {unit}")
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"{name} must be finite, got {values} {unit}")
    for i in range(1, len(values)):
        if not values[i] > values[i - 1]:
            raise ValueError(
                f"{name} must be strictly increasing, got {values} {unit}: knot {i} = "
                f"{values[i]:g} {unit} is not above knot {i - 1} = {values[i - 1]:g} {unit}"
            )
    return values


def knot_values(start, increments) -> Float[Array, " knots"]:
    """The schedule's values at its knots: $v_0 = $ `start`, $v_j = v_0 + \\sum_{i<j} d_i$.
    Non-decreasing whenever every increment $d_i \\ge 0$; a tuner moving $\\log d_i$ (as
    `tuning.GainSpace` does for positive bounds) keeps it monotone by construction."""
    increments = jnp.asarray(increments)
    return jnp.concatenate([jnp.reshape(start, (1,)), start + jnp.cumsum(increments)])


def monotone_schedule(signal, knots, start, increments):
    """The monotone piecewise-linear schedule at `signal`: linear between the knots' values
    (`knot_values(start, increments)`) at the abscissae `knots` (strictly increasing, static),
    constant beyond the first and the last knot (as `numpy.interp`). Differentiable in `start`,
    `increments` and (between knots) `signal`."""
    return jnp.interp(signal, jnp.asarray(knots, dtype=float), knot_values(start, increments))


class EpsilonScheduleGains(eqx.Module):
    """Gains of `EpsilonSchedule`: the wrapped ARC's gains and the schedule's knot values.

    **Fields** (each field's unit is also its metadata, `jarc.extend.unit_of(gains, name)`):

    - `inner`: the wrapped controller's gains, `jarc.ARCGains` or `jarc.TwoStateARCGains`; their
      `eps11`, `eps12` (or `one_state.eps11`, `one_state.eps12`) are replaced by the
      scheduled $\\varepsilon_k$ every sample, so those two leaves have no effect.
    - `eps_start` (N^2/s): $\\varepsilon$ at the first knot (and below it).
    - `eps_increments` (knots - 1,), N^2/s: the rise of $\\varepsilon$ from each knot to the
      next, each $\\ge 0$ (the schedule is non-decreasing in the indicator: more vibration,
      a larger tolerance, a softer robust gain $h^2/(4\\varepsilon)$).
    """

    inner: ARCGains | TwoStateARCGains
    eps_start: ScalarLike = leaf(15000.0, unit="N^2/s")
    eps_increments: Float[Array, " segments"] = unit_field(
        "N^2/s",
        default_factory=lambda: jnp.asarray(np.diff(DEFAULT_SCHEDULE_VALUES)),
        converter=jnp.asarray,
    )

    def validate(self) -> None:
        name = "EpsilonScheduleGains"
        check_tree_finite(name, self)
        check_positive(f"{name}.eps_start", self.eps_start, unit_text(self, "eps_start"))
        increments = _concrete(self.eps_increments)
        if increments is None:
            return  # traced: no checks inside jit/vmap/grad
        unit = unit_text(self, "eps_increments")
        bad = np.flatnonzero(np.asarray(increments) < 0)
        if bad.size:
            raise ValueError(
                f"{name}.eps_increments must be >= 0 (a non-decreasing schedule), got "
                f"{np.asarray(increments).tolist()} {unit}: entry {int(bad[0])} is "
                f"{float(np.asarray(increments)[bad[0]]):g} {unit}"
            )


class EpsilonSchedule(AbstractController):
    """A learned $\\varepsilon$ schedule around a one- or two-state ARC: every sample $k$
    the inner controller runs with $\\varepsilon_{11} = \\varepsilon_{12} = \\varepsilon_k =
    S(Ind_{k-1})$, where $Ind$ is the online instability indicator of seed 1, Section 4.4
    (the band-pass of $e_1$ and its std over `window` samples, exactly as
    `jarc.EpsilonAdaptation` computes it; $Ind_{-1} = 0$) and $S$ is a monotone
    piecewise-linear map with abscissae `knots` (N, strictly increasing, fixed) and values
    `jarc.control.knot_values(gains.eps_start, gains.eps_increments)`
    (`jarc.control.monotone_schedule`).

    Where the paper's adaptation integrates $\\dot\\varepsilon = \\pm\\eta s_k^2$ (a rule whose
    equilibrium map jumps from $\\varepsilon_{min}$ to $\\varepsilon_{max}$ at $Ind = F_{offset}/2$),
    the schedule is a static map whose shape is tuned. The default gains approximate that
    equilibrium map: 15000 N^2/s up to 5 N, rising to 100000 N^2/s by 10 N.

    Signals add `epsilon` ($\\varepsilon_k$) and `indicator` ($Ind_k$); the state is a
    `jarc.extend.EpsilonAdaptationState` (its `eps` is the next sample's $\\varepsilon$).

    **Raises:** `ValueError` at construction for knots that are not strictly increasing,
    naming the knots and their unit (N).
    """

    inner: AbstractController
    knots: tuple[float, ...] = eqx.field(static=True, default=DEFAULT_INDICATOR_KNOTS)
    window: int = eqx.field(static=True, default=20)
    band: tuple[float, float] = eqx.field(static=True, default=(70.0, 150.0))
    order: int = eqx.field(static=True, default=2)

    def __check_init__(self):
        check_knots("EpsilonSchedule.knots", self.knots, "N")
        if int(self.window) != self.window or self.window < 2:
            raise ValueError(
                f"EpsilonSchedule.window must be an integer >= 2, got {self.window} samples"
            )
        self.bandpass_sos()

    @property
    def sample_period(self) -> float:
        return self.inner.sample_period

    def bandpass_sos(self) -> np.ndarray:
        """The indicator's band-pass as second-order sections at the controller rate."""
        low, high = self.band
        return design_bandpass(float(low), float(high), 1.0 / self.sample_period, self.order)

    def default_gains(self) -> EpsilonScheduleGains:
        """The inner controller's gains and the schedule described above: at the default
        knots `DEFAULT_SCHEDULE_VALUES`; at other knots, that map sampled there (linear
        between the default knots, constant beyond them), each rise at least `FLAT_RISE`
        N^2/s, so that schedules of every resolution start from the same map."""
        gains = EpsilonScheduleGains(inner=self.inner.default_gains())
        if tuple(self.knots) == DEFAULT_INDICATOR_KNOTS:
            return gains
        values = np.interp(self.knots, DEFAULT_INDICATOR_KNOTS, DEFAULT_SCHEDULE_VALUES)
        rises = np.maximum(np.diff(values), FLAT_RISE)
        return eqx.tree_at(
            lambda g: (g.eps_start, g.eps_increments),
            gains,
            (float(values[0]), jnp.asarray(rises)),
        )

    def epsilon(self, gains: EpsilonScheduleGains, indicator):
        """$S(Ind)$, N^2/s."""
        return monotone_schedule(indicator, self.knots, gains.eps_start, gains.eps_increments)

    def init(self, gains: EpsilonScheduleGains, measurement, reference) -> EpsilonAdaptationState:
        eps0 = self.epsilon(gains, 0.0 * measurement[0])
        return adaptation_init(self, gains.inner, eps0, measurement, reference)

    def step(
        self,
        gains: EpsilonScheduleGains,
        state: EpsilonAdaptationState,
        measurement,
        reference,
        key,
    ):
        eps = state.eps
        command, inner_state, signals = self.inner.step(
            _with_eps(gains.inner, eps), state.inner, measurement, reference, key
        )
        indicator, bandpass, ring, count = indicator_step(
            self.bandpass_sos(), self.window, state, signals["force_error"]
        )
        new_state = EpsilonAdaptationState(
            inner=inner_state,
            bandpass=bandpass,
            ring=ring,
            count=count,
            eps=self.epsilon(gains, indicator),
        )
        return command, new_state, dict(signals, epsilon=eps, indicator=indicator)

    def validate(self, gains: EpsilonScheduleGains) -> None:
        gains.validate()
        segments = int(np.shape(gains.eps_increments)[0]) if np.ndim(gains.eps_increments) else 0
        if np.ndim(gains.eps_increments) != 1 or segments != len(self.knots) - 1:
            raise ValueError(
                f"EpsilonScheduleGains.eps_increments must have one entry per segment of the "
                f"{len(self.knots)} knots {self.knots} N, i.e. shape ({len(self.knots) - 1},), "
                f"got shape {np.shape(gains.eps_increments)} (N^2/s)"
            )
        _driven_eps(gains.inner)  # TypeError naming the type of unsupported inner gains
        self.inner.validate(gains.inner)
        check_finite("EpsilonSchedule.band", np.asarray(self.band, dtype=float), "Hz")
