"""Experiments that reproduce the seed documents' results (``whsim experiment ...``).

Each experiment is a module exposing an :class:`~whsim.experiments.base.Experiment`
named ``EXPERIMENT``; :data:`EXPERIMENTS` maps CLI names to those modules, which
are imported only when asked for. Reports go under ``reports/runs/experiments/``
unless ``--out`` says otherwise.
"""

from __future__ import annotations

import importlib

from whsim.errors import WhsimError, did_you_mean
from whsim.experiments.base import Experiment, ExperimentReport, Section, write_experiment

__all__ = [
    "EXPERIMENTS",
    "Experiment",
    "ExperimentReport",
    "Section",
    "get_experiment",
    "write_experiment",
]

EXPERIMENTS: dict[str, str] = {
    "nav-sensor-q": "whsim.experiments.nav_sensor_q",
    "nav-hyperparams": "whsim.experiments.nav_hyperparams",
    "nav-generalize": "whsim.experiments.nav_generalize",
    "nav-dynamic": "whsim.experiments.nav_dynamic",
    "nav-sensor-fault": "whsim.experiments.nav_sensor_fault",
    "hospital-dqn": "whsim.experiments.hospital_dqn",
    "her-bitflip": "whsim.experiments.her_bitflip",
    "cartpole-sensitivity": "whsim.experiments.cartpole_sensitivity",
    "maze": "whsim.experiments.maze",
    "arm-rewards": "whsim.experiments.arm_rewards",
    "arm-kuka": "whsim.experiments.arm_kuka",
}
"""CLI name -> module defining ``EXPERIMENT``."""


def get_experiment(name: str) -> Experiment:
    """The registered experiment ``name``.

    Raises:
        WhsimError: No experiment has that name (the message lists close names).
    """
    module = EXPERIMENTS.get(name)
    if module is None:
        raise WhsimError(
            f"unknown experiment {name!r}.{did_you_mean(name, EXPERIMENTS)} "
            f"Known: {', '.join(EXPERIMENTS)}"
        )
    return importlib.import_module(module).EXPERIMENT
