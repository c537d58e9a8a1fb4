"""The seed-2 cylinder under ET-ARC (Chen et al. 2025, Exp. 2) over a 250 updates/s network.

The adjustable event trigger (Eqs. 33-37) sees an 80 % occupied bus (epsilon_j = 0.8) and sends
its valve command through a `RateCap` that drops packets above 250 updates/s. The plant brings
its own sensors and driver (`SingleRodCylinder.default_sensor`: ideal, `default_driver`: +-10 V).
Run: `python examples/cylinder_etarc_network.py [--horizon 2.0]`.
"""

import argparse

import jax

import jarc
from jarc.studies import cylinder


jax.config.update("jax_enable_x64", True)
parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--horizon", type=float, default=2.0, help="simulated time (s)")
horizon = parser.parse_args().horizon

setup = cylinder.CylinderSetup()
plant, load = jarc.SingleRodCylinder.true_plant(), jarc.signals.LoadForce()
reference = cylinder.make_reference(2)
controller = jarc.NetworkedController(
    jarc.CylinderARC(trigger=jarc.AdjustableTrigger()),
    jarc.RateCap(max_rate=250.0),
    occupation_schedule=jarc.signals.OccupationSchedule((0.0,), (80.0,)),
)
rollout = jarc.simulate(
    plant,
    controller,
    jarc.CylinderARCGains.exp2(),
    load,
    horizon=horizon,
    key=jax.random.key(0),
    reference=reference,
    y0=cylinder.initial_state(plant, reference, load),
    integrator=jarc.FixedStep(
        substeps=cylinder.substeps_for(setup.sample_period, setup.plant_step)
    ),
)
metrics = jarc.cylinder_metrics(rollout, reference)
for name in ("l1_mm_s", "l2sq_mm2_s", "max_mm", "mean_abs_mm", "max_abs_u_V"):
    print(f"{name:>20}: {float(metrics[name]):.4f}")
print(
    f"{'transmissions/s':>20}: {float(metrics['transmissions_per_s']):.1f} "
    f"(dropped {float(metrics['drop_fraction']):.1%})"
)
