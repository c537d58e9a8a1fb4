"""The calibration evidence of the quarter car study: one batched run over the calibration knobs
(`calibration_table`) and every calibration choice beside the paper's value
(`CALIBRATION_CHOICES`)."""

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jarc import ARCGains, FixedStep, SineRoad, batch_map, simulate
from jarc.metrics import force_error_std, instability_indicator, masked_mean

from ._setup import QuarterCarSetup, make_controller, make_plant, make_sensor


def calibration_table(setup: QuarterCarSetup, key, horizon: float = 1.0, settle: float = 0.5):
    """One batched (`jarc.batch_map`) run of the one-state ARC at `setup.sample_rate` over the
    calibration knobs (road amplitude, eps, k1/k3 mismatch, noise, F_d' corner, valve time
    constant), common random numbers from `key`; each row changes one knob from `setup`.
    **Returns:** list of dicts (knob, value, metrics)."""
    rows = []

    def add(knob, value, **changes):
        rows.append((knob, value, dataclasses.replace(setup, **changes)))

    for amp in (0.001, 0.00254, 0.005, 0.01, 0.02, 0.03, 0.1):
        for eps in (setup.eps_design, setup.eps_conservative):
            add(f"road amplitude (eps={eps:.0f})", amp, road_amplitude=amp, eps_design=eps)
    add("k1/k3 factors exact", "1.0/1.0", k1_factor=1.0, k3_factor=1.0)
    add("noise off", 0.0, noise_scale=0.0)
    add("F_d' corner", 15.0, filter_frequency=15.0)
    add("F_d' corner", 60.0, filter_frequency=60.0)
    add("valve time constant", 0.0046 / 3, valve_time_constant=0.0046 / 3)
    add("bulk modulus", 4.4e8, bulk_modulus=4.4e8)

    fields = ("road_amplitude", "eps_design", "k1_factor", "k3_factor", "noise_scale")
    fields += ("filter_frequency", "valve_time_constant", "bulk_modulus")
    batch = {f: jnp.array([float(getattr(s, f)) for _, _, s in rows]) for f in fields}
    rate = setup.sample_rate
    controller0 = make_controller("one_state", setup, rate)
    sensor0 = make_sensor(dataclasses.replace(setup, noise_scale=1.0))
    substeps = max(1, math.ceil((1.0 / rate) / setup.substep - 1e-9))

    def one(key, p):
        plant = eqx.tree_at(
            lambda q: (q.servo_valve_time_constant, q.bulk_modulus),
            make_plant(setup),
            (p["valve_time_constant"], p["bulk_modulus"]),
        )
        model = eqx.tree_at(
            lambda m: (m.k1, m.k3, m.theta1_min, m.theta1_max),
            controller0.model,
            (
                p["k1_factor"] * plant.k1,
                p["k3_factor"] * plant.k3,
                0.9 * plant.theta1,
                1.05 * plant.theta1,
            ),
        )
        controller = eqx.tree_at(lambda c: c.model, controller0, model)
        gains = ARCGains(
            p1=140.0,
            eps11=p["eps_design"],
            eps12=p["eps_design"],
            filter_frequency=p["filter_frequency"],
            theta1_hat0=0.95 * plant.theta1,
        )
        sensor = eqx.tree_at(lambda s: s.noise_std, sensor0, sensor0.noise_std * p["noise_scale"])
        road = SineRoad(amplitude=p["road_amplitude"], frequency=setup.road_frequency)
        r = simulate(
            plant,
            controller,
            gains,
            road,
            horizon=horizon,
            key=key,
            sensor=sensor,
            integrator=FixedStep(substeps=substeps),
            validate=False,
        )
        ind = instability_indicator(r)
        after = r.ts >= settle
        return {
            "std_N": force_error_std(r, horizon - settle),
            "indicator_mean_N": masked_mean(ind, after),
            "indicator_max_N": jnp.max(jnp.where(after, ind, 0.0)),
            "max_current_mA": 1e3 * jnp.max(jnp.abs(r.commands)),
            "force_demand_max_N": jnp.max(jnp.abs(r.signals["force_demand"])),
            "ok": r.ok,
        }

    out = jax.jit(lambda batch: batch_map(one, key, batch))(batch)
    table = []
    for i, (knob, value, _) in enumerate(rows):
        table.append(
            {"knob": knob, "value": value, **{k: float(np.asarray(v)[i]) for k, v in out.items()}}
        )
    return table


#: Every calibration choice next to the paper's value (the report's table).
CALIBRATION_CHOICES = (
    (
        "road amplitude, Figs. 7-9, 16, Fig. 12 after 1 s",
        "0.1 m ('0.1sin(10πt)')",
        "0.01 m",
        "literal needs ~10 kN > A_pP_s = 7.6 kN; 0.01 m gives ~1.1 kN of F_d",
    ),
    (
        "large road amplitude, Figs. 10, 12 (0-1 s)",
        "not given ('more intense')",
        "0.03 m",
        "3x Fig. 7 (top of a 2-3x range); chosen before the claims were checked",
    ),
    ("road frequency", "5 Hz", "5 Hz", "paper"),
    ("controller k1, k3", "1.05 k1, 0.95 k3", "1.05 k1, 0.95 k3", "paper"),
    (
        "sensor noise",
        "'level of our experiment'",
        "2 N, 1e-4 m, 2e-3 m/s (x1)",
        "ours, docs/models/quarter_car.md#7-sensors-and-driver",
    ),
    (
        "F_d' filter",
        "not given",
        "30 Hz, zeta 0.707",
        "ours, docs/models/quarter_car.md#3-one-state-arc",
    ),
    ("valve time constant", "0.0046 s", "0.0046 s", "paper"),
    ("bulk modulus", "4.4e7 Pa", "4.4e7 Pa", "paper (4.4e8 as sensitivity row)"),
    ("eps, p1", "15000 N^2/s, 140 1/s", "15000, 140", "paper"),
    (
        "'unstable'",
        "not defined",
        "Ind (measured e1) > 20 N after 0.1 s",
        "2x the 10 N design error",
    ),
    (
        "high-frequency content",
        "not defined",
        "RMS of F_a above 30 Hz (4-pole HP), t >= settle",
        "also 70-150 Hz band reported",
    ),
    (
        "Fig. 16 Ind < 2.5 N",
        "statistic not given",
        "time-mean of online Ind, t >= 0.5 s",
        "max is noise-dominated (~2.5 N on a quiet run)",
    ),
    ("Fig. 16 horizon", "not given", "1.0 s (stats over 0.5-1.0 s)", "fits the 5 min budget"),
    ("Fig. 16 sweep", "not given", "400-4000 Hz, 8 rates", "Ind band needs f_s > 300 Hz"),
    (
        "Fig. 16 search",
        "'a number of controllers'",
        "64 log-uniform designs (p1, eps; p2, delta)",
        "same draw at every rate",
    ),
)
