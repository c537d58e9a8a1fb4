"""The core of `tuning`, which knows no paper, no estimator and no search: gain spaces,
objectives, problems and their loss, the checks every layer shares, checkpoint and gain files."""

from .checkpoint import (
    clear_checkpoints as clear_checkpoints,
    load_checkpoint as load_checkpoint,
    problem_fingerprint as problem_fingerprint,
    save_checkpoint as save_checkpoint,
    share_checkpoint as share_checkpoint,
    tree_fingerprint as tree_fingerprint,
)
from .checks import (
    ConfigError as ConfigError,
    as_key as as_key,
    check_int as check_int,
    check_nonnegative as check_nonnegative,
    check_positive as check_positive,
    is_int as is_int,
    is_number as is_number,
    member_indices as member_indices,
)
from .gains import GainSpace as GainSpace, get_gain as get_gain, set_gain as set_gain
from .gains_io import load_gains as load_gains, save_gains as save_gains
from .objective import (
    CERTIFICATION_STREAM as CERTIFICATION_STREAM,
    Barrier as Barrier,
    Certification as Certification,
    Constraint as Constraint,
    Objective as Objective,
    parse_risk as parse_risk,
    risk_statistic as risk_statistic,
    risk_weights as risk_weights,
)
from .problem import (
    Loss as Loss,
    Problem as Problem,
    make_loss as make_loss,
    split_key as split_key,
)
