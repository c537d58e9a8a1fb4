"""jarc: differentiable simulation of electro-hydraulic systems under Adaptive Robust Control."""

from ._adjoint import rk4_adjoint_integrate as rk4_adjoint_integrate
from ._arc_force import (
    ARCGains as ARCGains,
    ForceModel as ForceModel,
    OneStateARC as OneStateARC,
    one_state_arc_law as one_state_arc_law,
    valve_current as valve_current,
)
from ._batch import batch_map as batch_map
from ._controller import AbstractController as AbstractController
from ._engine import Rollout as Rollout, simulate as simulate
from ._filters import (
    DesiredForceFilter as DesiredForceFilter,
    design_bandpass as design_bandpass,
    rolling_std as rolling_std,
    sos_filter as sos_filter,
    sos_init as sos_init,
    sos_step as sos_step,
    zoh_discretize as zoh_discretize,
)
from ._hardware import CurrentDriver as CurrentDriver, SensorChain as SensorChain
from ._lq import (
    PAPER_LQ_GAIN as PAPER_LQ_GAIN,
    lq_force_demand as lq_force_demand,
    lqr_gain as lqr_gain,
)
from ._metrics import (
    current_saturation_fraction as current_saturation_fraction,
    force_error_std as force_error_std,
    instability_indicator as instability_indicator,
    quarter_car_metrics as quarter_car_metrics,
    rms as rms,
)
from ._plant import AbstractPlant as AbstractPlant
from ._plots import plot_force_tracking as plot_force_tracking
from ._quarter_car import QuarterCar as QuarterCar
from ._roads import (
    ISO8608_CLASSES as ISO8608_CLASSES,
    AbstractRoad as AbstractRoad,
    BumpRoad as BumpRoad,
    ISO8608Road as ISO8608Road,
    PiecewiseRoad as PiecewiseRoad,
    SineRoad as SineRoad,
)
from ._runtime import use_cpu_cores as use_cpu_cores, use_cpu_devices as use_cpu_devices
from ._solver import FusedRK4 as FusedRK4


__version__ = "0.1.0"

# seed 1 remedies
from ._arc_two_state import (
    TwoStateARC as TwoStateARC,
    TwoStateARCGains as TwoStateARCGains,
    TwoStateModel as TwoStateModel,
)
from ._arc_variants import (
    EpsilonAdaptation as EpsilonAdaptation,
    EpsilonAdaptationGains as EpsilonAdaptationGains,
    ValveCancellation as ValveCancellation,
)

# seed 2
from ._cylinder import (  # noqa: E402
    SingleRodCylinder as SingleRodCylinder,
    mismatch_load_force as mismatch_load_force,
)
from ._cylinder_arc import (  # noqa: E402
    PAPER_GAMMA as PAPER_GAMMA,
    TAMED_GAMMA as TAMED_GAMMA,
    CylinderARC as CylinderARC,
    CylinderARCGains as CylinderARCGains,
    CylinderARCState as CylinderARCState,
)
from ._lyapunov import (
    error_system_matrix as error_system_matrix,
    lyapunov_rate_grid as lyapunov_rate_grid,
    plot_lyapunov_rate as plot_lyapunov_rate,
)
from ._network import (  # noqa: E402
    AbstractNetwork as AbstractNetwork,
    CongestionDropout as CongestionDropout,
    IdealNetwork as IdealNetwork,
    OccupationSchedule as OccupationSchedule,
    RateCap as RateCap,
)
from ._references import SCurveReference as SCurveReference, SineReference as SineReference  # noqa: E402

# seed 1 study
from ._seed1 import (  # noqa: E402
    CONTROLLER_KINDS as CONTROLLER_KINDS,
    DEFAULT_SAMPLE_RATES as DEFAULT_SAMPLE_RATES,
    SamplingStudy as SamplingStudy,
    Seed1Scenario as Seed1Scenario,
    Seed1Setup as Seed1Setup,
    candidate_designs as candidate_designs,
    claim_cancellation_smoother as claim_cancellation_smoother,
    claim_epsilon_adaptation as claim_epsilon_adaptation,
    claim_large_input_instability as claim_large_input_instability,
    claim_sampling_order as claim_sampling_order,
    claim_two_state_smoother as claim_two_state_smoother,
    evaluate_designs as evaluate_designs,
    high_frequency_content as high_frequency_content,
    instability_onset as instability_onset,
    run_scenario as run_scenario,
    sampling_study as sampling_study,
    scenario_metrics as scenario_metrics,
    seed1_scenarios as seed1_scenarios,
    select_best as select_best,
)
from ._seed1_report import (  # noqa: E402
    plot_sampling_study as plot_sampling_study,
    reproduce_seed1 as reproduce_seed1,
)


# seed 2 study
# isort: split
from ._networked import (  # noqa: E402
    NetworkedController as NetworkedController,
    NetworkedState as NetworkedState,
    inter_event_times as inter_event_times,
    network_summary as network_summary,
)
from ._seed2 import (  # noqa: E402
    PAPER_TABLE1 as PAPER_TABLE1,
    LoadForce as LoadForce,
    Seed2Setup as Seed2Setup,
    exp1_batch as exp1_batch,
    exp2_batch as exp2_batch,
    tracking_metrics as tracking_metrics,
)
from ._seed2_report import reproduce_seed2 as reproduce_seed2  # noqa: E402
