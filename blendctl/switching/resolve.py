"""Which switching method a run gets: the one asked for, or oracle when learned models are missing.

One rule for ``blendctl run`` and a campaign's plan. Imports no torch: it only looks whether the
recipe's Table II models are on disk (:func:`~blendctl.switching.base.missing_models`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from blendctl import recipe as rc
from blendctl.errors import BlendctlError
from blendctl.switching.base import missing_models
from blendctl.vocabulary import Method


@dataclass(frozen=True)
class MethodChoice:
    """The method a run gets, and a note for the user when it is not the one asked for."""

    method: Method
    note: str | None = None
    """Why learned switching fell back to the oracle (``None``: no fallback)."""


def resolve_method(
    recipe: rc.Recipe, requested: Method | None, models_dir: Path, remedy: str
) -> MethodChoice:
    """The switching method for runs of ``recipe``.

    Asked for learned switching, the recipe's models must all be in ``models_dir``. Asked for
    nothing, it is learned where they are and oracle where one is missing (with a note). Any
    other method is taken as asked.

    Args:
        recipe: The process to run.
        requested: The method asked for; ``None``: the default just described.
        models_dir: Folder of the learned models (``NAME.safetensors``).
        remedy: Appended to the refusal: what the user can do, in the caller's options.

    Raises:
        BlendctlError: Learned switching was asked for and a model is missing (named, with ``remedy``).
    """
    if requested is not None and requested != Method.LEARNED:
        return MethodChoice(requested)
    missing = missing_models(recipe, models_dir)
    if not missing:
        return MethodChoice(Method.LEARNED)
    names = ", ".join(missing)
    if requested == Method.LEARNED:
        raise BlendctlError(f"{recipe.name}: no trained model {names} in {models_dir}{remedy}")
    return MethodChoice(
        Method.ORACLE, f"no trained model {names} in {models_dir}: using {Method.ORACLE} switching"
    )
