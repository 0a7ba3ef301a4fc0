"""Reinforcement-learning machinery shared by whsim's labs.

Tabular and sparse Q-learning with Double Q variants
(:mod:`policies.learning.tabular`) and the step-size / exploration schedules
every learner uses (:mod:`policies.learning.schedules`). Deep learners,
replay buffers and HER live in sibling modules; import them from there.
"""

from __future__ import annotations

from policies.learning.schedules import (
    Constant,
    ExponentialEpisode,
    InverseCount,
    Linear,
    Schedule,
    as_schedule,
    schedule_from_config,
)
from policies.learning.tabular import DenseQTable, QLearner, QTable, SparseQTable

__all__ = [
    "Constant",
    "DenseQTable",
    "ExponentialEpisode",
    "InverseCount",
    "Linear",
    "QLearner",
    "QTable",
    "Schedule",
    "SparseQTable",
    "as_schedule",
    "schedule_from_config",
]
