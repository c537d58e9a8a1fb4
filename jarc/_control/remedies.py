"""Remedies that wrap an ARC controller: servo-valve cancellation (seed 1, Section 4.3) and
epsilon adaptation driven by the online instability indicator (Section 4.4)."""

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._core.custom_types import Array, Float, Int, Scalar, ScalarLike
from .._core.numerics import leaf, safe_sqrt
from .._core.units import unit_text
from .._core.validation import (
    _concrete,
    check_finite,
    check_nonnegative,
    check_positive,
    check_tree_finite,
)
from .base import AbstractController
from .filters import design_bandpass, sos_init, sos_step
from .one_state import ARCGains, ForceModel, OneStateARC, valve_current
from .two_state import TwoStateARC, TwoStateARCGains


def _force_model(controller: AbstractController) -> ForceModel:
    """The `jarc.control.ForceModel` of a one-state (`.model`) or two-state (`.model.force`) ARC."""
    if isinstance(controller, OneStateARC):
        return controller.model
    if isinstance(controller, TwoStateARC):
        return controller.model.force
    raise ValueError(
        f"placement='flow' needs an inner ARC with a ForceModel (OneStateARC or TwoStateARC), "
        f"got {type(controller).__name__}"
    )


class ValveCancellationState(eqx.Module):
    """Explicit state of `ValveCancellation`.

    - `inner`: the wrapped controller's state (e.g. `jarc.extend.OneStateARCState`).
    - `cancellation`: the state of the Tustin section of $C(z)$ (transposed direct form II),
      in the units of the filtered command: A (`placement="current"`) or N^0.5
      (`placement="flow"`); 0 at the first sample (the loop starts at rest).
    """

    inner: eqx.Module
    cancellation: Scalar


class ValveCancellation(AbstractController):
    """Servo-valve dynamics cancellation, Eq. (4.7) of seed 1:
    $C(s) = (\\tau s + 1)/((\\tau/r)s + 1)$ with speed-up $r$ (the paper's 3), "at the output of
    the one-state ARC controller", so the valve behaves as $K_{sv}/((\\tau/r)s + 1)$.

    $C$ is discretised by Tustin at the controller rate (first-order section, zero initial
    state: the loop starts at rest). `placement`:

    - `"current"` (default, `docs/models/quarter_car.md#6-servo-valve-cancellation`): filter the
      inner controller's current command (after Eq. 3.9, before the driver's 30 mA saturation).
    - `"flow"`: filter the inner ARC's flow command $u_d$ (signal `flow_command`) and redo
      Eq. (3.9) from it with the measured force; the inner must be a one- or two-state ARC.

    The high-frequency gain of $C$ is $r$, which amplifies noise and reaches the saturation
    sooner. Gains are the inner controller's gains, unchanged; `time_constant` (s) and
    `speedup` are leaves of the wrapper (so they are differentiable, but not part of the gains).
    """

    inner: AbstractController
    time_constant: ScalarLike = leaf(0.0046)  # s
    speedup: ScalarLike = leaf(3.0)
    placement: str = eqx.field(static=True, default="current")

    def __check_init__(self):
        if self.placement not in ("current", "flow"):
            raise ValueError(
                f"ValveCancellation.placement must be 'current' or 'flow', got {self.placement!r}"
            )
        if self.placement == "flow":
            _force_model(self.inner)

    @property
    def sample_period(self) -> float:
        return self.inner.sample_period

    def default_gains(self):
        return self.inner.default_gains()

    def coefficients(self):
        """Tustin $(b_0, b_1, a_1)$ of $C(z) = (b_0 + b_1z^{-1})/(1 + a_1z^{-1})$."""
        c = 2.0 / self.sample_period
        tau, tau_fast = self.time_constant, self.time_constant / self.speedup
        den = c * tau_fast + 1.0
        return (c * tau + 1.0) / den, (1.0 - c * tau) / den, (1.0 - c * tau_fast) / den

    def init(self, gains, measurement, reference) -> ValveCancellationState:
        return ValveCancellationState(
            inner=self.inner.init(gains, measurement, reference),
            cancellation=jnp.asarray(0.0 * measurement[0]),
        )

    def step(self, gains, state: ValveCancellationState, measurement, reference, key):
        command, inner_state, signals = self.inner.step(
            gains, state.inner, measurement, reference, key
        )
        b0, b1, a1 = self.coefficients()
        x = command[0] if self.placement == "current" else signals["flow_command"]
        y = b0 * x + state.cancellation  # transposed direct form II
        new_filter = b1 * x - a1 * y
        if self.placement == "current":
            out = y[None]
        else:
            fm = _force_model(self.inner)
            out = valve_current(
                y, measurement[4], fm.servo_valve_gain, fm.supply_pressure, fm.piston_area
            )[None]
        signals = dict(signals, uncancelled_command=x, cancelled_command=y)
        new_state = ValveCancellationState(inner=inner_state, cancellation=new_filter)
        return out, new_state, signals

    def validate(self, gains) -> None:
        check_positive("ValveCancellation.time_constant", self.time_constant, "s")
        check_positive("ValveCancellation.speedup", self.speedup, "(dimensionless)")
        self.inner.validate(gains)


class EpsilonAdaptationGains(eqx.Module):
    """Gains of the epsilon adaptation (seed 1, Section 4.4; the law of
    `docs/models/quarter_car.md#9-epsilon-adaptation`).

    **Fields** (each field's unit is also its metadata, `jarc.extend.unit_of(gains, name)`):

    - `inner`: the wrapped controller's gains, `jarc.ARCGains` or `jarc.TwoStateARCGains`. The
      adaptation drives their $\\varepsilon_{11}$, $\\varepsilon_{12}$ (`eps11`, `eps12`, or
      `one_state.eps11`, `one_state.eps12`): both are replaced by $\\varepsilon_k$ every sample,
      so those two leaves have no effect and get a zero gradient. Every other inner leaf is used.
    - `eta1`, `eta2` (1/s^2, i.e. (N^2/s)/(N^2 s)): the rates of increase / decrease of
      $\\dot\\varepsilon = \\pm\\eta s_k^2$ (`docs/models/quarter_car.md#9-epsilon-adaptation`), $s_k$ in N.
    - `force_offset` (N): $F_{offset}$.
    - `eps_min`, `eps_max` (N^2/s): the clip of $\\varepsilon$.
    - `eps0` (N^2/s): the initial $\\varepsilon$.

    Defaults are the paper's: 1000, 1000, 10 N, [15000, 100000], 15000. The adaptation's own
    tunables are these six; $\\varepsilon$ is tuned through them, not through the inner gains.
    """

    inner: ARCGains | TwoStateARCGains
    eta1: ScalarLike = leaf(1000.0, unit="1/s^2")
    eta2: ScalarLike = leaf(1000.0, unit="1/s^2")
    force_offset: ScalarLike = leaf(10.0, unit="N")
    eps_min: ScalarLike = leaf(15000.0, unit="N^2/s")
    eps_max: ScalarLike = leaf(100000.0, unit="N^2/s")
    eps0: ScalarLike = leaf(15000.0, unit="N^2/s")

    def validate(self) -> None:
        name = "EpsilonAdaptationGains"
        check_tree_finite(name, self)
        for field in ("eta1", "eta2", "force_offset"):
            check_nonnegative(f"{name}.{field}", getattr(self, field), unit_text(self, field))
        for field in ("eps_min", "eps_max", "eps0"):
            check_positive(f"{name}.{field}", getattr(self, field), unit_text(self, field))
        lo, hi, e0 = (_concrete(v) for v in (self.eps_min, self.eps_max, self.eps0))
        if lo is None or hi is None or e0 is None:
            return  # traced: no checks inside jit/vmap/grad
        unit = unit_text(self, "eps0")  # eps_min, eps_max and eps0 share it
        if np.any(lo > hi):
            raise ValueError(
                f"{name}.eps_min must be <= eps_max, got eps_min={lo} {unit}, eps_max={hi} {unit}"
            )
        if np.any((e0 < lo) | (e0 > hi)):
            raise ValueError(
                f"{name}.eps0 must lie in [eps_min, eps_max] = [{lo}, {hi}] {unit}, got {e0} {unit}"
            )


def _driven_eps(inner_gains):
    """The two leaves `EpsilonAdaptation` drives in the inner gains, by their type."""
    if isinstance(inner_gains, ARCGains):
        return lambda g: (g.eps11, g.eps12)
    if isinstance(inner_gains, TwoStateARCGains):
        return lambda g: (g.one_state.eps11, g.one_state.eps12)
    raise TypeError(
        "EpsilonAdaptation drives eps11/eps12 of the inner gains, so they must be ARCGains "
        f"(OneStateARC) or TwoStateARCGains (TwoStateARC), got {type(inner_gains).__name__}"
    )


def _with_eps(inner_gains, eps):
    """The inner gains with $\\varepsilon_{11} = \\varepsilon_{12} = \\varepsilon$ (N^2/s)."""
    return eqx.tree_at(_driven_eps(inner_gains), inner_gains, (eps, eps))


def indicator_step(sos: np.ndarray, window: int, state, force_error):
    """One sample of the online instability indicator of seed 1, Section 4.4: band-pass $e_1$
    (`sos`, transposed direct form II), write it into the ring of the last `window` samples
    and take their population std (fewer while the ring fills, as
    `jarc.metrics.instability_indicator`).

    `state` carries `bandpass`, `ring` and `count` as `EpsilonAdaptationState` does.

    **Returns:** `(indicator, bandpass, ring, count)`: $Ind_k$ (N) and the next state's parts.
    """
    y, bandpass = sos_step(jnp.asarray(sos), state.bandpass, force_error)
    count = state.count
    ring = state.ring.at[count % window].set(y)
    filled = jnp.minimum(count + 1, window)
    valid = jnp.arange(window) < filled
    mean = jnp.sum(jnp.where(valid, ring, 0.0)) / filled
    var = jnp.sum(jnp.where(valid, (ring - mean) ** 2, 0.0)) / filled
    # Bounded counter, same residue mod n: the ring order survives any horizon.
    count = jnp.where(count + 1 >= 2 * window, count + 1 - window, count + 1)
    return safe_sqrt(var), bandpass, ring, count


class EpsilonAdaptationState(eqx.Module):
    """Explicit state of `EpsilonAdaptation`.

    - `inner`: the wrapped controller's state (`jarc.extend.OneStateARCState` or
      `jarc.extend.TwoStateARCState`).
    - `bandpass` (sections, 2): the indicator band-pass's state (transposed direct form II, N).
    - `ring` (window,): the last `window` band-passed $e_1$ samples, N (a ring buffer).
    - `count`: samples seen, kept below `2 * window` with the same residue mod `window` (the
      ring's write position is `count % window`, the number of filled slots
      `min(count, window)`).
    - `eps` (N^2/s): $\\varepsilon_k$, used by the inner controller at this sample.
    """

    inner: eqx.Module
    bandpass: Float[Array, "sections 2"]
    ring: Float[Array, " window"]
    count: Int[Array, ""]
    eps: Scalar


def adaptation_init(
    controller, inner_gains, eps0, measurement, reference
) -> EpsilonAdaptationState:
    """The state of an eps-driven controller (`EpsilonAdaptation`, `EpsilonSchedule`) at the
    start: the inner ARC's with `eps0`, the indicator's band-pass and ring buffer empty, in the
    measurement's dtype."""
    zero = 0.0 * measurement[0]
    return EpsilonAdaptationState(
        inner=controller.inner.init(_with_eps(inner_gains, eps0), measurement, reference),
        bandpass=sos_init(controller.bandpass_sos()) + zero,
        ring=jnp.zeros(controller.window) + zero,
        count=jnp.asarray(0),
        eps=eps0,
    )


class EpsilonAdaptation(AbstractController):
    """Epsilon adaptation (seed 1, Section 4.4): raise $\\varepsilon$ when the online
    instability indicator sees the onset of vibration, lower it slowly otherwise.

    Every sample $k$ (`docs/models/quarter_car.md#9-epsilon-adaptation`): run the inner controller
    with $\\varepsilon_{11} = \\varepsilon_{12} = \\varepsilon_k$; band-pass its $e_1$ (Butterworth
    `band`, `order` in scipy's convention, at the controller rate; `sos_step`); $Ind_k$ = the
    population std of the last `window` band-passed samples (ring buffer; fewer while it fills, as
    `jarc.metrics.instability_indicator`); $s_k = 2Ind_k - F_{offset}$, $\\dot\\varepsilon = +\\eta_1s_k^2$
    if $s_k > 0$ else $-\\eta_2s_k^2$, $\\varepsilon_{k+1} = \\mathrm{clip}(\\varepsilon_k +
    T_s\\dot\\varepsilon, \\varepsilon_{min}, \\varepsilon_{max})$.

    The law itself was lost in the paper's text; this is jarc's reconstruction
    (`docs/models/quarter_car.md#9-epsilon-adaptation`).
    Signals add `epsilon` ($\\varepsilon_k$ used at sample $k$) and `indicator` ($Ind_k$);
    state: `jarc.extend.EpsilonAdaptationState`.

    `inner` must be a `jarc.OneStateARC` or `jarc.TwoStateARC` (or a wrapper of one, such as
    `jarc.ValveCancellation`, whose gains are theirs): the adaptation writes $\\varepsilon_k$
    into the inner gains' `eps11` and `eps12` (see `jarc.EpsilonAdaptationGains`); inner gains
    of another type raise `TypeError` at the first `init`, `step` or `validate`.
    """

    inner: AbstractController
    window: int = eqx.field(static=True, default=20)
    band: tuple[float, float] = eqx.field(static=True, default=(70.0, 150.0))
    order: int = eqx.field(static=True, default=2)

    def __check_init__(self):
        if int(self.window) != self.window or self.window < 2:
            raise ValueError(
                f"EpsilonAdaptation.window must be an integer >= 2, got {self.window} samples"
            )
        self.bandpass_sos()  # raises ValueError naming band edges / order (Hz)

    @property
    def sample_period(self) -> float:
        return self.inner.sample_period

    def bandpass_sos(self) -> np.ndarray:
        """The indicator's band-pass as second-order sections at the controller rate."""
        low, high = self.band
        return design_bandpass(float(low), float(high), 1.0 / self.sample_period, self.order)

    def default_gains(self) -> EpsilonAdaptationGains:
        return EpsilonAdaptationGains(inner=self.inner.default_gains())

    def init(self, gains: EpsilonAdaptationGains, measurement, reference) -> EpsilonAdaptationState:
        eps0 = jnp.asarray(gains.eps0, dtype=float)
        return adaptation_init(self, gains.inner, eps0, measurement, reference)

    def step(
        self,
        gains: EpsilonAdaptationGains,
        state: EpsilonAdaptationState,
        measurement,
        reference,
        key,
    ):
        eps = state.eps
        inner_gains = _with_eps(gains.inner, eps)
        command, inner_state, signals = self.inner.step(
            inner_gains, state.inner, measurement, reference, key
        )
        indicator, bandpass, ring, count = indicator_step(
            self.bandpass_sos(), self.window, state, signals["force_error"]
        )
        s = 2.0 * indicator - gains.force_offset
        rate = jnp.where(s > 0, gains.eta1, -gains.eta2) * s**2
        eps_next = jnp.clip(eps + self.sample_period * rate, gains.eps_min, gains.eps_max)
        new_state = EpsilonAdaptationState(
            inner=inner_state, bandpass=bandpass, ring=ring, count=count, eps=eps_next
        )
        signals = dict(signals, epsilon=eps, indicator=indicator)
        return command, new_state, signals

    def validate(self, gains: EpsilonAdaptationGains) -> None:
        gains.validate()
        _driven_eps(gains.inner)  # TypeError naming the type of unsupported inner gains
        self.inner.validate(gains.inner)
        check_finite("EpsilonAdaptation.band", np.asarray(self.band, dtype=float), "Hz")
