"""Event triggers of the cylinder ARC: when a new valve command is sent (seed 2).

Chen et al., "Adaptive Robust Motion Control for Hydraulic Actuators With an Adjustable Event
Trigger", IEEE TSMC 2025, Eqs. (33)-(37), with the choices of
`docs/models/cylinder.md#24-valve-command-and-the-sign-of-g`,
`docs/models/cylinder.md#26-event-trigger` and `docs/models/cylinder.md#27-baselines`.
SI units: commands in V, valve gains $g$ in m^2/(s V), flows $g\\alpha_3$ in m^2/s.

A trigger turns the controller's valve demand at one sample ($g\\alpha_{3a}$, $g\\alpha_{3s}$,
$z_3$ and both branches of $g$, a `ValveDemand`) into the command law $\\mu$ and the decision to
send it. The family:

- `TimeTrigger`: sends every sample, $u = \\alpha_{3a} + \\alpha_{3s}$ (the continuous ARC).
- `AbsoluteThresholdTrigger`: Exp. 1's C1 ($\\sigma = 0$, $N \\equiv -1$, $\\epsilon_j$ from the
  occupation) and C2 (the same with a static $\\epsilon$).
- `AdjustableTrigger`: the ET-ARC trigger, Eqs. (33)-(37) with the Nussbaum gain.

Each has explicit state: `init(gains) -> TriggerState` and
`decide(gains, state, demand, occupation, sample_period, acknowledged) ->
(TriggerDecision, TriggerState)`, with `gains` the trigger's own `TriggerGains` ($\\sigma$, $m$,
$\\xi(0)$, $\\bar\\epsilon$: the `trigger` field of `CylinderARCGains`). The state carries the
zero-order hold of Eq. (36): the last sent command and the counters, so a trigger is a
self-contained swappable piece of a controller (`CylinderARC(trigger=...)`, or `eqx.tree_at` on
a built one).

**Relaxed decision.** Eq. (33) is a hard comparison, so the number of transmissions is piecewise
constant in $\\sigma$ and $m$ and its gradient is zero. The event triggers take an optional
`relaxation` (`None` by default: the hard decision, exactly). With a `SigmoidRelaxation` of
temperature $T$ (V), the decision margin $\\Delta = |e| - (\\sigma_j|u| + m_j)$ (V; the hard
decision is $\\Delta > 0$) gives the transmit weight $w = 1/(1 + e^{-\\Delta/T}) \\in [0, 1]$
($w = 1$ at the first sample), and the hold of Eq. (36) becomes the convex blend
$u \\leftarrow w\\mu + (1 - w)u$. The weight is `TriggerDecision.transmit_weight` and the
signal `"transmit_weight"`: its sum over a rollout is the differentiable transmission count.
With `straight_through=True`, $w$ is the hard flag in the forward pass and has the sigmoid's
gradient in the backward pass, so the rollout is exactly the hard one. The hard flag
`transmit` (what a network carries: a packet is sent or not), the $\\epsilon_j$ latch and
`num_transmissions` always follow the hard decision. The one place where the weight enters is
`_hold`.
"""

import abc

import equinox as eqx
import jax
import jax.numpy as jnp

from .._core.custom_types import Array, Bool, Int, Scalar, ScalarLike
from .._core.numerics import leaf
from .._core.units import unit_text
from .._core.validation import _concrete, check_in_range, check_positive


# --- the trigger math (Eqs. 33-37, `docs/models/cylinder.md#26-event-trigger`) ----------------


def nussbaum(xi):
    """The Nussbaum-type gain of Eq. (34), $N(\\xi) = \\xi^2\\cos\\xi$ (dimensionless),
    $\\xi$ the solution of Eq. (35); $N(1.86) \\approx -0.986$, so $\\mu \\approx \\alpha_{3a}$
    at $t = 0$ with the paper's $\\xi(0) = 1.86$."""
    return xi**2 * jnp.cos(xi)


def epsilon_from_occupation(occupation):
    """Eq. (37): $\\epsilon_j = p/100$ for $p \\in [10, 100]$, else 0.1 (dimensionless);
    `occupation` is the network bandwidth occupation $p$ in percent."""
    p = jnp.asarray(occupation, dtype=float)
    return jnp.where((p >= 10.0) & (p <= 100.0), p / 100.0, 0.1)


def trigger_thresholds(epsilon, sigma, m):
    """Eq. (34)'s thresholds: $(\\sigma_j, m_j) = (\\epsilon_j\\sigma, \\epsilon_jm)$
    (dimensionless, V), from $\\epsilon_j$ of Eq. (37) and the design parameters $\\sigma$ (-)
    and $m$ (V)."""
    return epsilon * sigma, epsilon * m


def event_triggered(held_command, mu, sigma_j, m_j) -> Array:
    """Eq. (33): whether $|u - \\mu| > \\sigma_j|u| + m_j$ for the held command $u$ (V),
    the law's value $\\mu$ (V), $\\sigma_j$ (-) and $m_j$ (V)."""
    return jnp.abs(held_command - mu) > sigma_j * jnp.abs(held_command) + m_j


def resolve_valve_branch(bracket, offset, g_plus, g_minus):
    """Resolve the sign of $g$, which depends on the sign of the command ([A],
    `docs/models/cylinder.md#24-valve-command-and-the-sign-of-g`).

    The command is $u(s) = $ `bracket` $/g_s$ $-$ `offset` for the branch $s = \\pm$. The
    branch $s$ is consistent when $\\mathrm{sign}(u(s)) = s$ (with $u = 0$ counted as $+$,
    as $s(0) = 1$ in Eq. (4)). If exactly one branch is consistent it is taken; if both or
    neither are, the branch is the sign of `bracket`. With `offset = 0` this is exact:
    $u = $ `bracket` $/g_{\\mathrm{sign(bracket)}}$ (Yao 2000 practice).

    **Arguments:** `bracket` (m^2/s), `offset` (V), `g_plus`, `g_minus` (m^2/(s V)).

    **Returns:** `(u, g)`: the command (V) and the branch's $g$ (m^2/(s V)).
    """
    u_plus = bracket / g_plus - offset
    u_minus = bracket / g_minus - offset
    plus_ok = u_plus >= 0
    minus_ok = u_minus < 0
    choose_plus = jnp.where(plus_ok != minus_ok, plus_ok, bracket >= 0)
    return jnp.where(choose_plus, u_plus, u_minus), jnp.where(choose_plus, g_plus, g_minus)


# --- the gains -------------------------------------------------------------------------------


class TriggerGains(eqx.Module):
    """The tunable numbers of the event triggers (Eqs. 33-37): every field is a JAX leaf.

    Defaults are the paper's Experiment 2 values (Sec. IV-B): $\\sigma = 0.02$, $m = 0.02$ V,
    $\\xi(0) = 1.86$; $\\bar\\epsilon = 0.5$ is the [A] value for C2 (`docs/models/cylinder.md#27-baselines`). The cylinder
    ARC's gains hold them as their `trigger` field (`CylinderARCGains.trigger`), so a tuned
    name reads `trigger.sigma`.

    **Fields** (each field's unit is also its metadata, `jarc.extend.unit_of(gains, name)`):

    - `sigma` (-): the relative threshold $\\sigma$ of Eqs. (33)-(34), scaled to
      $\\sigma_j = \\epsilon_j\\sigma$ by Eq. (37); $0 \\le \\sigma < 1$ (ET-ARC needs
      $\\sigma > 0$); C1 and C2 ignore it ($\\sigma = 0$ by construction).
    - `m` (V): the absolute threshold $m$ of Eqs. (33)-(34), $m_j = \\epsilon_jm$; $m > 0$.
    - `xi0` (-): $\\xi(0)$, the initial argument of the Nussbaum gain $N(\\xi)$, Eqs. (34)-(35).
    - `static_epsilon` (-): $\\bar\\epsilon$ of the static-threshold baseline C2 ([A], `docs/models/cylinder.md#27-baselines`),
      in [0.1, 1] as Eq. (37)'s $\\epsilon_j$.
    """

    sigma: ScalarLike = leaf(0.02, unit="-")
    m: ScalarLike = leaf(0.02, unit="V")
    xi0: ScalarLike = leaf(1.86, unit="-")
    static_epsilon: ScalarLike = leaf(0.5, unit="-")

    def validate(self, name: str = "TriggerGains") -> None:
        """Raise `ValueError` (naming the field, the value and the unit) for a non-positive
        `m`, a `sigma` outside [0, 1) or a `static_epsilon` outside [0.1, 1]. `name` is the
        prefix of the messages (`"CylinderARCGains.trigger"` from the cylinder ARC's gains).
        Skipped for traced leaves."""
        check_positive(f"{name}.m", self.m, unit_text(self, "m"))
        sigma = _concrete(self.sigma)
        if sigma is not None and not (0.0 <= float(sigma) < 1.0):
            raise ValueError(
                f"{name}.sigma must lie in [0, 1) {unit_text(self, 'sigma')}, got {float(sigma)!r}"
            )
        check_in_range(
            f"{name}.static_epsilon",
            self.static_epsilon,
            0.1,
            1.0,
            unit_text(self, "static_epsilon"),
        )


# --- inputs, state, decision -----------------------------------------------------------------


class ValveDemand(eqx.Module):
    """What the cylinder ARC asks of the valve at one sample, the input of a trigger.

    - `adaptive_flow` (m^2/s): $g\\alpha_{3a}$, the model-compensation part of Eq. (22) times
      $g$ (independent of the branch of $g$).
    - `robust_flow` (m^2/s): $g\\alpha_{3s}$, the robust feedback part of Eq. (22) times $g$.
    - `z3` (N): $z_3 = x_3 - \\alpha_2$.
    - `g_plus`, `g_minus` (m^2/(s V)): $g$ of Eq. (6) for $u \\ge 0$ and $u < 0$.
    """

    adaptive_flow: Scalar
    robust_flow: Scalar
    z3: Scalar
    g_plus: Scalar
    g_minus: Scalar

    @property
    def nussbaum_rate(self) -> Scalar:
        """Eq. (35): $\\dot\\xi = -g\\alpha_{3a}z_3$ (the paper's SI numbers, per s)."""
        return -self.adaptive_flow * self.z3


class TriggerState(eqx.Module):
    """Explicit state of a trigger, one structure for the whole family (so triggers are
    interchangeable); a field a trigger does not use keeps its `init` value.

    - `sent_command` (V): the last transmitted $\\mu(t_j)$, the $u$ held by Eq. (36) over an
      ideal network and compared by the trigger (33) without an acknowledgement.
    - `held_command` (V): the command the controller believes the actuator holds: the last
      transmitted one, or, with an acknowledgement, the reported actuator command.
    - `epsilon` (-): the latched $\\epsilon_j$ of Eq. (37) (0.1 before the first event).
    - `xi` (-): the Nussbaum argument $\\xi$ of Eq. (35), advanced by `AdjustableTrigger`.
    - `num_transmissions`: hard events so far (int32); 0 means the next sample is $t_0$.
    """

    sent_command: Scalar
    held_command: Scalar
    epsilon: Scalar
    xi: Scalar
    num_transmissions: Int[Array, ""]


class TriggerDecision(eqx.Module):
    """A trigger's output at one sample.

    - `transmit` (bool): Eq. (33) fired (always at $t_0$): a packet is sent.
    - `transmit_weight` (-, in [0, 1]): `transmit` as a float for the hard decision, the soft
      weight $w$ under a `relaxation` (see the module docstring).
    - `mu` (V): the law's value, $\\mu(t)$ of Eq. (34) with the $\\epsilon_j$ after this
      sample's decision ($u = \\alpha_{3a} + \\alpha_{3s}$ for `TimeTrigger`).
    - `valve_gain` (m^2/(s V)): the branch of $g$ that `mu` was resolved on.
    - `sigma_j` (-), `m_j` (V): the thresholds of Eq. (34) with that $\\epsilon_j$.
    - `epsilon` (-): $\\epsilon_j$ after the decision.
    - `trigger_error` (V): $e = u - \\mu$ of Eq. (33), with $\\mu$ at the latched $\\epsilon$.
    - `threshold` (V): $\\sigma_j|u| + m_j$ of Eq. (33) at the latched $\\epsilon$.
    - `nussbaum_gain` (-): $N(\\xi)$ used in $\\mu$ ($-1$ for C1, C2 and the time trigger).
    """

    transmit: Bool[Array, ""]
    transmit_weight: Scalar
    mu: Scalar
    valve_gain: Scalar
    sigma_j: Scalar
    m_j: Scalar
    epsilon: Scalar
    trigger_error: Scalar
    threshold: Scalar
    nussbaum_gain: Scalar


class SigmoidRelaxation(eqx.Module):
    """The soft transmit weight of a relaxed decision: $w = \\mathrm{sigmoid}(\\Delta/T)$ of
    the decision margin $\\Delta = |e| - (\\sigma_j|u| + m_j)$ (V).

    **Fields:**

    - `temperature` (V): $T > 0$, a leaf (tune or anneal it without recompiling). As
      $T \\to 0$ the weight tends to the hard flag.
    - `straight_through` (static): forward pass with the hard flag (the rollout is exactly the
      hard one), backward pass with the sigmoid's gradient.
    """

    temperature: ScalarLike = leaf(5e-3, unit="V")
    straight_through: bool = eqx.field(static=True, default=False)

    def __check_init__(self):
        check_positive(
            "SigmoidRelaxation.temperature", self.temperature, unit_text(self, "temperature")
        )

    def weight(self, margin, transmit) -> Scalar:
        """$w \\in [0, 1]$ for the margin `margin` (V) and the hard flag `transmit`."""
        soft = jax.nn.sigmoid(margin / self.temperature)
        if self.straight_through:
            return transmit.astype(soft.dtype) + (soft - jax.lax.stop_gradient(soft))
        return soft


def _hold(relaxation, transmit, first, margin, mu, sent, held):
    """Eq. (36): the new `(transmit_weight, sent, held)` commands. The one place where a
    relaxation replaces the hard flag: `None` keeps the held values unless `transmit`,
    otherwise the hold is the blend $w\\mu + (1 - w)u$ with $w = 1$ at the first sample."""
    if relaxation is None:
        weight = transmit.astype(float)
        return weight, jnp.where(transmit, mu, sent), jnp.where(transmit, mu, held)
    weight = jnp.where(first, 1.0, relaxation.weight(margin, transmit))
    return weight, weight * mu + (1.0 - weight) * sent, weight * mu + (1.0 - weight) * held


def _initial_state(gains: TriggerGains) -> TriggerState:
    zero = jnp.zeros(())
    return TriggerState(
        sent_command=zero,
        held_command=zero,
        epsilon=jnp.asarray(0.1),
        xi=jnp.asarray(gains.xi0, dtype=float),
        num_transmissions=jnp.zeros((), dtype=jnp.int32),
    )


def _compared_command(state: TriggerState, acknowledged):
    """The $u$ of Eq. (33): the acknowledged actuator command, else the last sent one."""
    compared = state.sent_command if acknowledged is None else acknowledged
    return jnp.asarray(compared, dtype=float)


# --- the family ------------------------------------------------------------------------------


class AbstractTrigger(eqx.Module):
    """When the cylinder ARC sends its valve command, and which command law it sends.

    - `init(gains) -> TriggerState`: before the first sample.
    - `decide(gains, state, demand, occupation, sample_period, acknowledged=None) ->
      (TriggerDecision, TriggerState)`: one controller sample.
    - `validate(gains)`: the trigger's checks of the gains (concrete values only).
    - `differentiable_events`: whether its decision carries a derivative (a `relaxation`).
    """

    @property
    def differentiable_events(self) -> bool:
        """Whether the decision carries a derivative: a relaxed trigger's transmit weight
        (`TriggerDecision.transmit_weight`). False here: a hard decision, or none."""
        return False

    @abc.abstractmethod
    def init(self, gains: TriggerGains) -> TriggerState:
        """The state before the first sample: no command sent yet (0 V), $\\epsilon = 0.1$,
        $\\xi = \\xi(0)$ (`gains.xi0`)."""

    @abc.abstractmethod
    def decide(
        self,
        gains: TriggerGains,
        state: TriggerState,
        demand: ValveDemand,
        occupation: ScalarLike,
        sample_period: float,
        acknowledged: ScalarLike | None = None,
    ) -> tuple[TriggerDecision, TriggerState]:
        """One sample.

        **Arguments:**

        - `gains`: the `TriggerGains` ($\\sigma$, $m$, `static_epsilon` are read).
        - `state`: the `TriggerState` from `init` or the previous sample.
        - `demand`: the `ValveDemand` of this sample.
        - `occupation`: the bandwidth occupation $p$ (%) of Eq. (37) at this sample.
        - `sample_period` (s): $T_s$, the Euler step of Eq. (35).
        - `acknowledged` (V): the actuator's held command, when the actuator reports it;
          Eq. (33) then compares against it instead of the last sent value.

        **Returns:** `(decision, new_state)`.
        """

    @abc.abstractmethod
    def validate(self, gains: TriggerGains) -> None:
        """Raise `ValueError` for trigger gains this trigger cannot use (beyond
        `TriggerGains.validate`, which the cylinder ARC's gains run)."""


class TimeTrigger(AbstractTrigger):
    """Send every sample: the continuous ARC $u = \\alpha_{3a} + \\alpha_{3s}$ (Yao 2000), with
    the sign of $g$ resolved exactly, $u = D/g_{\\mathrm{sign}(D)}$ for
    $D = g\\alpha_{3a} + g\\alpha_{3s}$
    (`docs/models/cylinder.md#24-valve-command-and-the-sign-of-g`). Neither $\\epsilon$ nor $\\xi$
    changes."""

    def init(self, gains: TriggerGains) -> TriggerState:
        return _initial_state(gains)

    def decide(self, gains, state, demand, occupation, sample_period, acknowledged=None):
        del gains, occupation, sample_period
        compared = _compared_command(state, acknowledged)
        mu, g = resolve_valve_branch(
            demand.adaptive_flow + demand.robust_flow, 0.0, demand.g_plus, demand.g_minus
        )
        transmit = jnp.ones((), dtype=bool)
        previous = state.held_command if acknowledged is None else compared
        weight, sent, held = _hold(None, transmit, None, None, mu, state.sent_command, previous)
        zero = jnp.zeros(())
        decision = TriggerDecision(
            transmit=transmit,
            transmit_weight=weight,
            mu=mu,
            valve_gain=g,
            sigma_j=zero,
            m_j=zero,
            epsilon=state.epsilon,
            trigger_error=compared - mu,
            threshold=zero,
            nussbaum_gain=-jnp.ones(()),
        )
        new_state = TriggerState(
            sent_command=sent,
            held_command=held,
            epsilon=state.epsilon,
            xi=state.xi,
            num_transmissions=state.num_transmissions + transmit.astype(jnp.int32),
        )
        return decision, new_state

    def validate(self, gains: TriggerGains) -> None:
        del gains


def _threshold_decision(
    gains, state, demand, acknowledged, relaxation, *, nussbaum_gain, sigma, latched, fresh
):
    """Eqs. (33), (34), (36), (37) for a given $N(\\xi)$ and $\\sigma$: $\\mu$ at the latched
    $\\epsilon$ decides, an event latches `fresh`, and $\\mu$ is re-evaluated with it. The
    branch of $g$ is resolved with the offset $\\mathrm{sign}(z_3)m_j$
    (`docs/models/cylinder.md#24-valve-command-and-the-sign-of-g`).
    **Returns:** `(decision, sent, held)`."""
    first = state.num_transmissions == 0
    compared = _compared_command(state, acknowledged)
    sign_z3 = jnp.sign(demand.z3)

    def law(epsilon):  # Eq. (34) with the thresholds (37)
        sigma_j, m_j = trigger_thresholds(epsilon, sigma, gains.m)
        bracket = -nussbaum_gain * demand.adaptive_flow + (1.0 + sigma_j) * demand.robust_flow
        mu, g = resolve_valve_branch(bracket, sign_z3 * m_j, demand.g_plus, demand.g_minus)
        return mu, g, sigma_j, m_j

    mu_check, _, sigma_check, m_check = law(latched)
    error = compared - mu_check
    threshold = sigma_check * jnp.abs(compared) + m_check
    transmit = event_triggered(compared, mu_check, sigma_check, m_check) | first
    epsilon = jnp.where(transmit, fresh, latched)
    mu, g, sigma_j, m_j = law(epsilon)
    margin = jnp.abs(error) - threshold  # V; the hard decision is margin > 0
    previous = state.held_command if acknowledged is None else compared
    weight, sent, held = _hold(
        relaxation, transmit, first, margin, mu, state.sent_command, previous
    )
    decision = TriggerDecision(
        transmit=transmit,
        transmit_weight=weight,
        mu=mu,
        valve_gain=g,
        sigma_j=sigma_j,
        m_j=m_j,
        epsilon=epsilon,
        trigger_error=error,
        threshold=threshold,
        nussbaum_gain=nussbaum_gain,
    )
    return decision, sent, held


class AbsoluteThresholdTrigger(AbstractTrigger):
    """The comparison triggers C1 and C2 of Exp. 1: Eq. (33) with $\\sigma = 0$ (the threshold
    is the absolute $m_j$ alone) and $N(\\xi) \\equiv -1$, so
    $\\mu = \\alpha_{3a} + \\alpha_{3s} - \\mathrm{sign}(z_3)m_j$ and an event is
    $|u - \\mu| > m_j$.

    - C1 (`occupation_scaled=True`, `AbsoluteThresholdTrigger.c1()`): the paper's mechanism
      with $\\sigma = 0$, $N = -1$: $\\epsilon_j$ of Eq. (37) is latched from the occupation at
      each event, $m_j = \\epsilon_jm$.
    - C2 (`occupation_scaled=False`, `AbsoluteThresholdTrigger.c2()`): the "fixed threshold"
      of ref. [11] as `docs/models/cylinder.md#27-baselines` defines it ([A]): $\\epsilon \\equiv$
      `gains.static_epsilon` (`TriggerGains`), so $m_j = \\bar\\epsilon m$ whatever the occupation.

    **Fields:**

    - `occupation_scaled` (static): C1 (True) or C2 (False).
    - `relaxation`: `None` (hard Eq. 33) or a `SigmoidRelaxation`.
    """

    occupation_scaled: bool = eqx.field(static=True, default=True)
    relaxation: SigmoidRelaxation | None = None

    @property
    def differentiable_events(self) -> bool:
        """True under a `relaxation` (the transmit weight is a sigmoid of the margin)."""
        return self.relaxation is not None

    @classmethod
    def c1(cls, relaxation: SigmoidRelaxation | None = None) -> "AbsoluteThresholdTrigger":
        """C1: $\\epsilon_j$ from the occupation (Eq. 37)."""
        return cls(occupation_scaled=True, relaxation=relaxation)

    @classmethod
    def c2(cls, relaxation: SigmoidRelaxation | None = None) -> "AbsoluteThresholdTrigger":
        """C2: static $\\epsilon$ = `gains.static_epsilon`."""
        return cls(occupation_scaled=False, relaxation=relaxation)

    def init(self, gains: TriggerGains) -> TriggerState:
        return _initial_state(gains)

    def decide(self, gains, state, demand, occupation, sample_period, acknowledged=None):
        del sample_period
        if self.occupation_scaled:
            latched, fresh = state.epsilon, epsilon_from_occupation(occupation)
        else:
            latched = fresh = jnp.asarray(gains.static_epsilon, dtype=float)
        decision, sent, held = _threshold_decision(
            gains,
            state,
            demand,
            acknowledged,
            self.relaxation,
            nussbaum_gain=-jnp.ones(()),
            sigma=0.0,
            latched=latched,
            fresh=fresh,
        )
        new_state = TriggerState(
            sent_command=sent,
            held_command=held,
            epsilon=decision.epsilon,
            xi=state.xi,
            num_transmissions=state.num_transmissions + decision.transmit.astype(jnp.int32),
        )
        return decision, new_state

    def validate(self, gains: TriggerGains) -> None:
        del gains


class AdjustableTrigger(AbstractTrigger):
    """The adjustable event trigger of ET-ARC (Chen et al. 2025, Eqs. 33-37).

    - Law (34): $\\mu = -N(\\xi)\\alpha_{3a} + (1 + \\sigma_j)\\alpha_{3s}
      - \\mathrm{sign}(z_3)m_j$, with the Nussbaum gain $N(\\xi) = \\xi^2\\cos\\xi$.
    - Trigger (33): send when $|u - \\mu| > \\sigma_j|u| + m_j$, $u$ the last sent command.
    - Thresholds (37): $\\sigma_j = \\epsilon_j\\sigma$, $m_j = \\epsilon_jm$, with
      $\\epsilon_j$ latched from the bandwidth occupation $p$ at each event $t_j$.
    - Eq. (35): $\\xi \\leftarrow \\xi + T_s(-g\\alpha_{3a}z_3)$ every sample (forward Euler).

    **Fields:**

    - `relaxation`: `None` (hard Eq. 33) or a `SigmoidRelaxation`.
    """

    relaxation: SigmoidRelaxation | None = None

    @property
    def differentiable_events(self) -> bool:
        """True under a `relaxation` (the transmit weight is a sigmoid of the margin)."""
        return self.relaxation is not None

    def init(self, gains: TriggerGains) -> TriggerState:
        return _initial_state(gains)

    def decide(self, gains, state, demand, occupation, sample_period, acknowledged=None):
        decision, sent, held = _threshold_decision(
            gains,
            state,
            demand,
            acknowledged,
            self.relaxation,
            nussbaum_gain=nussbaum(state.xi),
            sigma=gains.sigma,
            latched=state.epsilon,
            fresh=epsilon_from_occupation(occupation),
        )
        new_state = TriggerState(
            sent_command=sent,
            held_command=held,
            epsilon=decision.epsilon,
            xi=state.xi + sample_period * demand.nussbaum_rate,
            num_transmissions=state.num_transmissions + decision.transmit.astype(jnp.int32),
        )
        return decision, new_state

    def validate(self, gains: TriggerGains) -> None:
        """$0 < \\sigma < 1$, as Eq. (34) requires."""
        sigma = _concrete(gains.sigma)
        if sigma is not None and not (0.0 < float(sigma) < 1.0):
            raise ValueError(
                f"TriggerGains.sigma must lie in (0, 1) {unit_text(gains, 'sigma')} for the "
                f"AdjustableTrigger (ET-ARC, Eq. 34), got {float(sigma)!r}"
            )


__all__ = [
    "AbsoluteThresholdTrigger",
    "AbstractTrigger",
    "AdjustableTrigger",
    "SigmoidRelaxation",
    "TimeTrigger",
    "TriggerDecision",
    "TriggerGains",
    "TriggerState",
    "ValveDemand",
    "epsilon_from_occupation",
    "event_triggered",
    "nussbaum",
    "resolve_valve_branch",
    "trigger_thresholds",
]
