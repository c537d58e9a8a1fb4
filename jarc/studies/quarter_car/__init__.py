"""Seed 1 (Chantranuwathana & Peng): the quarter car's scenarios of Figs. 7-15, the
sampling-frequency study of Fig. 16, the paper's claims as measurable checks and the
reproduction (`jarc reproduce seed1`).

The modules, in the paper's order: `_setup` (the calibration and the building blocks),
`_scenarios` (the figure runs, the Monte Carlo scenario and its default uncertainty), `_measures`,
`_claims` (Figs. 7-15), `_sampling` (Fig. 16), `_calibration`, `_figures` and `_report`
(`reproduce`)."""

from ._claims import (
    claim_cancellation_smoother as claim_cancellation_smoother,
    claim_epsilon_adaptation as claim_epsilon_adaptation,
    claim_large_input_instability as claim_large_input_instability,
    claim_two_state_smoother as claim_two_state_smoother,
)
from ._figures import plot_sampling_study as plot_sampling_study
from ._measures import (
    high_frequency_content as high_frequency_content,
    instability_onset as instability_onset,
    scenario_metrics as scenario_metrics,
)
from ._report import CLAIM_KEYS as CLAIM_KEYS, reproduce as reproduce
from ._sampling import (
    DEFAULT_SAMPLE_RATES as DEFAULT_SAMPLE_RATES,
    SEARCH_RANGES as SEARCH_RANGES,
    SamplingStudy as SamplingStudy,
    candidate_designs as candidate_designs,
    claim_sampling_order as claim_sampling_order,
    evaluate_designs as evaluate_designs,
    sampling_study as sampling_study,
    select_best as select_best,
)
from ._scenarios import (
    MONTECARLO_CONTROLLERS as MONTECARLO_CONTROLLERS,
    FigureRun as FigureRun,
    default_uncertainty as default_uncertainty,
    make_scenario as make_scenario,
    run_scenario as run_scenario,
    scenarios as scenarios,
)
from ._setup import (
    CHECKED_SUBSTEPS as CHECKED_SUBSTEPS,
    CONTROLLER_KINDS as CONTROLLER_KINDS,
    SUBSTEP_CHECK as SUBSTEP_CHECK,
    QuarterCarSetup as QuarterCarSetup,
    make_controller as make_controller,
    make_plant as make_plant,
    make_sensor as make_sensor,
    substeps_for as substeps_for,
    substeps_record as substeps_record,
    with_design as with_design,
)
