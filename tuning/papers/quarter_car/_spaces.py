"""Seed 1's gain spaces: which gains of each controller move, within which physical bounds (each
bound's reason in its docstring)."""

import jarc

from ..._core import GainSpace


def one_state_space() -> GainSpace:
    """The one-state ARC's robust-control gains of seed 1, in log coordinates:

    - `p1` in [20, 2000] 1/s: the pole of the force-error dynamics $\\dot z = -p_1 z + ...$ (Eq.
      (3.7), `docs/models/quarter_car.md#3-one-state-arc`). Below 20 1/s (a 50 ms time constant)
      the force loop is slower than the body mode's ~1.2 Hz and the LQ outer loop's demand is
      not tracked at all; 2000 1/s is $p_1 T_s = 1$ at 2 kHz, the dead-beat limit of the sampled
      error dynamics, beyond which the sampled law overshoots itself. What limits p1 inside the
      box is the valve lag, and the constraints say where: measured on the default uncertainty
      (32 members, 1 s), p1 = 800 1/s with eps = 1e6 passes the paper's indicator test on the
      sine road (mean 2.29 N) and p1 = 1000 fails it (2.86 N); at 1500 1/s every design tried is
      unstable (sine-road indicator 89-650 N). (An earlier bound of 600 1/s, the valve's
      $1/\\tau_{sv}$, was where a random search's best p1 sat: the bound, not the physics, chose
      it.) The paper's 140 1/s sits well inside.
    - `eps11`, `eps12` in [1e3, 1e6] N^2/s: the robust term's $\\varepsilon$ of Eq. (3.8)
      (its gain is $h^2/(4\\varepsilon)$). Below 1e3 the robust gain is 15x the paper's
      15000 and chatters against the valve lag; above 1e6 (66x the paper's) the robust
      term is negligible and the design is plain feedback linearisation.

    The LQ gain is left out on purpose: with force tracking as the loss, shrinking $K$
    shrinks the demanded force and the "best" gains are no suspension at all.
    """
    return GainSpace.from_bounds(
        {"p1": (20.0, 2000.0), "eps11": (1e3, 1e6), "eps12": (1e3, 1e6)},
        like=jarc.ARCGains,
    )


def two_state_space() -> GainSpace:
    """The two-state ARC's gains of seed 1 (`jarc.TwoStateARCGains`, 2 kHz), in log
    coordinates:

    - `one_state.p1`, `one_state.eps11`, `one_state.eps12`: the first backstepping step
      ($\\alpha_1$ is the one-state law), with the bounds and reasons of
      `one_state_space`: [20, 2000] 1/s ($p_1 T_s = 1$ at 2 kHz) and [1e3, 1e6] N^2/s.
    - `p2` in [20, 2000] 1/s: the pole of $z_2 = u - \\alpha_1$
      (`docs/models/quarter_car.md#5-two-state-arc`). 2000 1/s is $p_2 T_s = 1$ at 2 kHz, the
      dead-beat limit of the sampled $z_2$ dynamics, as for $p_1$; 20 1/s (a 50 ms time
      constant) is ten times slower than the open valve's own lag ($1/\\tau$ = 217 1/s): below
      it the second step asks the valve to follow $\\alpha_1$ more slowly than it does unaided.
      The default 400 1/s ($\\approx 2/\\tau$) sits inside.
    - `delta` in [2e4, 1e8] N: the weight of $z_2$ in $V_2 = V_1 + \\frac{\\delta}{2}z_2^2$.
      Its cross term couples the two errors: $\\dot e_1 = -p_1e_1 + \\theta_1k_3z_2$,
      $\\dot z_2 = -p_2z_2 - (\\theta_1k_3/\\delta)e_1$, a mode at
      $\\omega^2 = p_1p_2 + (\\theta_1k_3)^2/\\delta$ with $\\theta_1k_3 \\approx$ 8.7e5
      N^0.5/s (the geometric mean of the plant's 9.2e5 and the controller model's 8.3e5).
      At 2e4 N the coupling alone puts that mode at 980 Hz, the 1 kHz Nyquist frequency of
      2 kHz sampling: below, the designed loop cannot be sampled. At 1e8 N it is 87 rad/s,
      $(\\theta_1k_3)^2/\\delta$ = 7.6e3 1/s^2 against $p_1p_2$ = 5.6e4 1/s^2 at the
      defaults: above, $\\delta$ no longer shapes the linear loop and acts only through the
      robust gain $\\delta h_2^2/(4\\varepsilon_2)$, which $\\varepsilon_2$ spans already.
      The default 1e6 N (a 139 Hz coupled mode) sits inside.
    - `eps2` in [1e3, 1e6] N^2/s: the second step's robust tolerance; its gain
      $\\delta h_2^2/(4\\varepsilon_2)$ goes as $1/\\varepsilon_2$. Measured on the sine road
      (1 s, one member) it is 1430 1/s at the median with the default 15000 (5-95 %:
      550-5200 1/s), already near the sampled limit $1/T_s$ = 2000 1/s: 1e3 N^2/s makes it
      15 times that (chatter against the sampling), 1e6 N^2/s makes it ~20 1/s, negligible
      against $p_2$ (the design is plain backstepping). The default 15000 sits inside.

    `valve_time_constant` (the controller's $\\tau$, the plant's by default) is a model
    number, not a gain, and the LQ gain is left out as in `one_state_space`.
    """
    return GainSpace.from_bounds(
        {
            "one_state.p1": (20.0, 2000.0),
            "one_state.eps11": (1e3, 1e6),
            "one_state.eps12": (1e3, 1e6),
            "p2": (20.0, 2000.0),
            "delta": (2e4, 1e8),
            "eps2": (1e3, 1e6),
        },
        like=jarc.TwoStateARCGains,
    )


def eps_adaptive_space() -> GainSpace:
    """The epsilon adaptation's gains of seed 1 (`jarc.EpsilonAdaptationGains` around the
    one-state ARC, 1 kHz as in Figs. 12-15), in log coordinates. The inner `eps11` and
    `eps12` are left out: the adaptation overwrites them with $\\varepsilon_k$ every sample,
    so they have no effect; $\\varepsilon$ is tuned through the adaptation's own gains.

    - `inner.p1` in [20, 1000] 1/s: as `one_state_space`'s p1, with the dead-beat limit
      $p_1 T_s = 1$ at the adaptation's 1 kHz.
    - `eta1`, `eta2` in [30, 3e4] 1/s^2: the rates of
      $\\dot\\varepsilon = \\pm\\eta s_k^2$, $s_k = 2Ind_k - F_{offset}$
      (`docs/models/quarter_car.md#9-epsilon-adaptation`).
      With $|s_k|$ = 10 N (Ind = 10 N rising, Ind = 0 falling, at the paper's offset) the
      rate $\\eta \\cdot$ 100 N^2 crosses the clip [15000, 100000] N^2/s in 85000 /
      ($100\\eta$) s: 28 s at 30 1/s^2, far longer than the 3 s runs of Figs. 12-15 (the
      adaptation is off), and 28 ms at 3e4 1/s^2, about the indicator's own 20-sample
      (20 ms) window: faster, the adaptation outruns its measurement and swings between the
      clip's edges. The paper's 1000 sits inside (0.85 s).
    - `force_offset` in [2, 40] N: the adaptation raises $\\varepsilon$ while
      $Ind > F_{offset}/2$. At 2 N that is 1 N, the sensor noise's own indicator (~0.8 N,
      `docs/models/quarter_car.md#7-sensors-and-driver`): below, the adaptation reads noise as
      instability and rides at $\\varepsilon_{max}$. At 40 N it is 20 N, the study's instability
      threshold (`QuarterCarSetup.unstable_threshold`): above, it waits until the run counts as
      unstable. The paper's 10 N sits inside.
    - `eps0` in [15000, 60000] N^2/s: the initial $\\varepsilon$. The adaptation clips
      $\\varepsilon$ to [`eps_min`, `eps_max`] = [15000, 100000] after the first sample (and
      `jarc.EpsilonAdaptationGains.validate` rejects an `eps0` outside it), so a lower start
      is the same design; 60000 is the paper's conservative constant $\\varepsilon$ (Fig. 15),
      stable on the large road: a start above it is more cautious than any road of the
      study asks. The paper's 15000 is the lower bound: the tuner may only raise it. (The
      round trip through log coordinates gives 15000.000000000004, inside the clip.)
    """
    return GainSpace.from_bounds(
        {
            "inner.p1": (20.0, 1000.0),
            "eta1": (30.0, 3e4),
            "eta2": (30.0, 3e4),
            "force_offset": (2.0, 40.0),
            "eps0": (15000.0, 60000.0),
        },
        like=jarc.EpsilonAdaptationGains,
    )


def eps_schedule_space(knots=None) -> GainSpace:
    """The learned eps schedule's gains (`jarc.control.EpsilonScheduleGains` around the
    one-state ARC, 1 kHz as the eps adaptation it replaces, the default knots
    `jarc.control.DEFAULT_INDICATOR_KNOTS` = 0, 2.5, 5, 7.5, 10, 20 N of the indicator),
    7 gains in log coordinates; with `knots` (N, strictly increasing), one increment per
    segment of those: `len(knots) + 1` gains. The inner `eps11`, `eps12` are left out: the
    schedule overwrites them every sample.

    - `inner.p1` in [20, 1000] 1/s: as `eps_adaptive_space`'s (the dead-beat limit
      $p_1T_s = 1$ at 1 kHz).
    - `eps_start` in [1e3, 1e6] N^2/s: $\\varepsilon$ at a quiet indicator, the bounds of
      `one_state_space`'s `eps11` and for its reasons (below 1e3 the robust gain chatters
      against the valve lag, above 1e6 it is negligible).
    - `eps_increments[0]` ... `eps_increments[4]` in [10, 1e6] N^2/s: the rise of
      $\\varepsilon$ over each segment between knots. Log coordinates keep every increment
      positive, so every point of the box is a non-decreasing schedule (monotone by
      construction). 10 N^2/s is a flat segment (under 0.1 % of the paper's 15000); 1e6 lets
      one segment span the whole `eps_start` range, and the five together reach 6e6 (400x
      the paper's 15000), where the robust term is off. The defaults (500, 500, 42000,
      42000, 500) sit inside.
    """
    knots = jarc.control.DEFAULT_INDICATOR_KNOTS if knots is None else knots
    knots = jarc.control.check_knots("knots", knots, "N")
    bounds = {"inner.p1": (20.0, 1000.0), "eps_start": (1e3, 1e6)}
    for i in range(len(knots) - 1):
        bounds[f"eps_increments[{i}]"] = (10.0, 1e6)
    return GainSpace.from_bounds(bounds, like=jarc.control.EpsilonScheduleGains)


def lq_arc_space() -> GainSpace:
    """The LQ weights with the one-state ARC (`jarc.control.LQRDesignGains`, 2 kHz), 8
    gains in log coordinates. The weights' bounds are Bryson's rule $q_i = 1/x_{i,max}^2$
    over the excursions a quarter car may be designed for:

    - `state_weights[0]` in [1e2, 1e6] 1/m^2: tyre deflection of 1 mm to 10 cm (the static
      deflection is 1.2 cm);
    - `state_weights[1]` in [1e-2, 1e2] s^2/m^2: wheel velocity of 0.1 to 10 m/s;
    - `state_weights[2]` in [1e2, 1e6] 1/m^2: suspension travel of 1 mm to 10 cm (the
      ride limit is 5 cm, `SUSPENSION_TRAVEL_LIMIT`);
    - `state_weights[3]` in [1, 1e4] s^2/m^2: body velocity of 1 cm/s to 1 m/s;
    - `force_weight` in [1.7e-8, 1e-4] 1/N^2: $r = 1/F_{max}^2$ for an actuator force of
      100 N (below, the outer loop is almost passive) to $A_pP_s$ = 7584 N, the largest force
      the actuator can make.

    The LQ gain depends on $Q/R$ only, so one direction of these five (all scaled
    together) leaves the design unchanged: a flat direction of the loss, which the
    bounds close.

    - `p1`, `eps11`, `eps12`: the one-state ARC's, with the bounds and reasons of
      `one_state_space`, addressed as `inner.p1`, `inner.eps11`, `inner.eps12`.
    """
    return GainSpace.from_bounds(
        {
            "state_weights[0]": (1e2, 1e6),
            "state_weights[1]": (1e-2, 1e2),
            "state_weights[2]": (1e2, 1e6),
            "state_weights[3]": (1.0, 1e4),
            "force_weight": (1.7e-8, 1e-4),
            "inner.p1": (20.0, 2000.0),
            "inner.eps11": (1e3, 1e6),
            "inner.eps12": (1e3, 1e6),
        },
        like=jarc.control.LQRDesignGains,
    )
