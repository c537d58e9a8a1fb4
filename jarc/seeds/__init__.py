"""The two seed papers' studies, built on jarc's public API: `jarc.seeds.seed1` (quarter-car
active suspension, Chantranuwathana & Peng) and `jarc.seeds.seed2` (single-rod cylinder under
event-triggered ARC, Chen et al. 2025). The core never imports them."""

from . import seed1 as seed1, seed2 as seed2
