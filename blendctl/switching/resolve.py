"""Which switching method a run gets: the one asked for, learned by default, never a silent fallback.

One rule for ``blendctl run`` and a campaign's plan. Learned switching (the default) needs every
Table II model the recipe names in the models folder; where one is missing the run is refused,
naming it. Oracle switching uses the simulator's ground truth, a result no real robot could have,
so it runs only when asked for by name. Imports no torch: it only looks whether the models are
on disk (:func:`~blendctl.switching.base.missing_models`).
"""

from __future__ import annotations

from pathlib import Path

from blendctl import recipe as rc
from blendctl.errors import BlendctlError
from blendctl.switching.base import missing_models
from blendctl.vocabulary import Method


def resolve_method(recipe: rc.Recipe, requested: Method | None, models_dir: Path, remedy: str) -> Method:
    """The switching method for runs of ``recipe``: ``requested``, or learned when it is ``None``.

    Learned switching needs all the recipe's models in ``models_dir``, whether that folder was
    given or is the shipped one; any other method is taken as asked.

    Args:
        recipe: The process to run.
        requested: The method asked for; ``None``: learned.
        models_dir: Folder of the learned models (``NAME.safetensors`` + ``NAME.json``).
        remedy: Appended to the refusal: what the user can do, in the caller's options.

    Raises:
        BlendctlError: Learned switching and a model is missing (each named, with ``remedy``).
    """
    method = Method.LEARNED if requested is None else requested
    if method != Method.LEARNED:
        return method
    if models_dir.exists() and not models_dir.is_dir():
        raise BlendctlError(
            f"{models_dir}: is a file, not a folder; the models are a folder of NAME.safetensors + "
            f"NAME.json{remedy}"
        )
    missing = missing_models(recipe, models_dir)
    if missing:
        names = ", ".join(missing)
        raise BlendctlError(f"{recipe.name}: no trained model {names} in {models_dir}{remedy}")
    return method
