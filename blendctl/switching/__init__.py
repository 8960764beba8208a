"""Switching policies: when is the current BO done?

* ``oracle``: the simulator's ground truth (the upper bound);
* ``delayed_oracle``: the ground truth plus a random hold after each true end (recording);
* ``baseline``: the paper's position thresholds with a hard switch (Sec. III.B.4);
* ``learned``: BiLSTM detectors with the moving average and threshold of Table II
  (:mod:`blendctl.switching.learned`, imported on demand: it brings torch).

BOs without a Table II model end on their recipe condition under every policy.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from blendctl import recipe as rc
from blendctl.errors import BlendctlError
from blendctl.sim.truth import GroundTruth
from blendctl.switching.base import SwitchingPolicy, SwitchInput
from blendctl.switching.baseline import BaselinePolicy
from blendctl.switching.oracle import DelayedOraclePolicy, OraclePolicy
from blendctl.vocabulary import Method

__all__ = ["SwitchInput", "SwitchingPolicy", "make_policy"]

RECORD_HOLD_S = (0.1, 0.6)
"""Range of the delayed oracle's hold after each true end [s] (windows after the end)."""


def make_policy(
    method: str,
    truth: GroundTruth,
    seed: int = 0,
    recipe: rc.Recipe | None = None,
    models_dir: Path | None = None,
) -> SwitchingPolicy:
    """The switching policy called ``method``; only the oracles are handed the world's ``truth``.

    Args:
        seed: The trial's seed (the delayed oracle draws its holds from it).
        recipe: The process (the learned policy loads its BOs' models).
        models_dir: Where the learned models are (default: the shipped ``models/``).

    Raises:
        ModelError: ``learned`` and a model is missing or does not fit.
    """
    if method == Method.LEARNED:
        from blendctl.switching.learned import LearnedPolicy  # torch: only when asked for

        if recipe is None:
            raise BlendctlError("learned switching needs the recipe (its BOs name their models)")
        return LearnedPolicy.for_recipe(recipe, models_dir or rc.models_dir())
    if method == Method.ORACLE:
        return OraclePolicy(truth)
    if method == Method.DELAYED_ORACLE:
        return DelayedOraclePolicy(truth, np.random.default_rng([seed, 2]), RECORD_HOLD_S)
    if method == Method.BASELINE:
        return BaselinePolicy()
    raise BlendctlError(f"unknown switching method {method!r}; choose one of {', '.join(Method)}")
