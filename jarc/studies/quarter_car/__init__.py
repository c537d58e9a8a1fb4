"""Seed 1 (Chantranuwathana & Peng): the quarter car's scenarios of Figs. 7-15, the
sampling-frequency study of Fig. 16, the paper's claims as measurable checks and the
reproduction (`jarc reproduce seed1`)."""

from ._report import (
    CLAIM_KEYS as CLAIM_KEYS,
    plot_sampling_study as plot_sampling_study,
    reproduce as reproduce,
)
from ._study import (
    CONTROLLER_KINDS as CONTROLLER_KINDS,
    DEFAULT_SAMPLE_RATES as DEFAULT_SAMPLE_RATES,
    MONTECARLO_CONTROLLERS as MONTECARLO_CONTROLLERS,
    SEARCH_RANGES as SEARCH_RANGES,
    FigureRun as FigureRun,
    QuarterCarSetup as QuarterCarSetup,
    SamplingStudy as SamplingStudy,
    candidate_designs as candidate_designs,
    claim_cancellation_smoother as claim_cancellation_smoother,
    claim_epsilon_adaptation as claim_epsilon_adaptation,
    claim_large_input_instability as claim_large_input_instability,
    claim_sampling_order as claim_sampling_order,
    claim_two_state_smoother as claim_two_state_smoother,
    default_uncertainty as default_uncertainty,
    evaluate_designs as evaluate_designs,
    high_frequency_content as high_frequency_content,
    instability_onset as instability_onset,
    make_controller as make_controller,
    make_plant as make_plant,
    make_scenario as make_scenario,
    make_sensor as make_sensor,
    run_scenario as run_scenario,
    sampling_study as sampling_study,
    scenario_metrics as scenario_metrics,
    scenarios as scenarios,
    select_best as select_best,
    substeps_for as substeps_for,
    with_design as with_design,
)
