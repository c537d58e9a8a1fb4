"""The two papers' tuning problems, each in its own namespace (`tuning.papers.quarter_car`,
`tuning.papers.cylinder`): spaces, objectives, uncertainties, held-out and stress sets,
constants and report rows, and a validated study config (`Config`) that `jarc tune` builds
from its flags. `Study` is the race's settings both share. The generic core of `tuning` knows
no paper."""

from . import cylinder as cylinder, quarter_car as quarter_car
from ._study import BASELINES as BASELINES, METHODS as METHODS, Study as Study


__all__ = ["BASELINES", "METHODS", "Study", "cylinder", "quarter_car"]
