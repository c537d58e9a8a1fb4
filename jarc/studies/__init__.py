"""The two papers' studies, built on jarc's public API: `jarc.studies.quarter_car` (seed 1:
quarter-car active suspension, Chantranuwathana & Peng) and `jarc.studies.cylinder` (seed 2:
single-rod cylinder under event-triggered ARC, Chen et al. 2025). The core never imports them;
`jarc reproduce quarter-car` (also `seed1`) and `jarc reproduce cylinder` (also `seed2`) run
them from the command line."""

from . import cylinder as cylinder, quarter_car as quarter_car
