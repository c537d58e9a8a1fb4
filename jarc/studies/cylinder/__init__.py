"""Seed 2 (Chen et al., IEEE TSMC 2025): Exp. 1 (C1 vs C2 over a congested network), Exp. 2
(Table I: RC, ARC, ET-ARC with unlimited and rate-capped bandwidth), the Zeno check, the
paper's claims as checks and the reproduction (`jarc reproduce seed2`); plus what a user needs
to build the experiments (references, initial state, sensor, driver, substeps rule).

The modules, in the paper's order: `_setup` (the calibration and the building blocks),
`_scenarios` (the Exp. 1 and Exp. 2 batches, the Monte Carlo scenario and its uncertainty sets),
`_measures`, `_claims`, `_figures` and `_report` (`reproduce`)."""

from ._claims import (
    DECIDING_METRICS as DECIDING_METRICS,
    PAPER_TABLE1 as PAPER_TABLE1,
    better as better,
    claim_etarc_below_cap as claim_etarc_below_cap,
    claim_exp1_congested as claim_exp1_congested,
    claim_exp1_idle as claim_exp1_idle,
    claim_limited_arc_beats_rc as claim_limited_arc_beats_rc,
    claim_limited_etarc_beats_arc as claim_limited_etarc_beats_arc,
    claim_limited_order as claim_limited_order,
    claim_no_zeno as claim_no_zeno,
    claim_unlimited_arc_beats_rc as claim_unlimited_arc_beats_rc,
    claim_unlimited_arc_best as claim_unlimited_arc_best,
)
from ._measures import metrics_dict as metrics_dict
from ._report import CLAIM_KEYS as CLAIM_KEYS, reproduce as reproduce
from ._scenarios import (
    MONTECARLO_CONTROLLERS as MONTECARLO_CONTROLLERS,
    UNLIMITED_RATE as UNLIMITED_RATE,
    default_uncertainty as default_uncertainty,
    exp1_batch as exp1_batch,
    exp2_batch as exp2_batch,
    make_network as make_network,
    make_scenario as make_scenario,
    member as member,
    out_of_bounds_uncertainty as out_of_bounds_uncertainty,
)
from ._setup import (
    CylinderSetup as CylinderSetup,
    initial_state as initial_state,
    make_controller as make_controller,
    make_driver as make_driver,
    make_plant as make_plant,
    make_reference as make_reference,
    make_sensor as make_sensor,
    substeps_for as substeps_for,
    substeps_record as substeps_record,
)
