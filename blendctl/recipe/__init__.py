"""Process recipes: the schema, reading it from YAML, and overrides and paths.

Three rooms, one public face (``from blendctl import recipe as rc``; ``rc.Recipe``,
``rc.load_recipe``):

- :mod:`~blendctl.recipe.schema`: the pydantic models, the one source of truth for a recipe,
  and the JSON Schema derived from them for editors (:func:`json_schema`);
- :mod:`~blendctl.recipe.loading`: YAML text or file to a validated recipe, every problem in
  words naming the file, the field and its line;
- :mod:`~blendctl.recipe.overrides`: ``--set KEY=VALUE`` overrides, the shipped ``recipes/``
  and ``models/`` folders and the lookup of a process by name.

Imports nothing heavy (pydantic and PyYAML only): ``blendctl validate`` never touches MuJoCo,
pinocchio, numba or torch.
"""

from __future__ import annotations

from blendctl.recipe.loading import load_recipe, parse_recipe
from blendctl.recipe.overrides import (
    apply_overrides,
    load_with_overrides,
    models_dir,
    parse_override,
    recipes_dir,
    resolve_process,
)
from blendctl.recipe.schema import (
    BO,
    SCHEMA_FILE,
    TOOLS_FOR_FIXTURE,
    Axis,
    Blending,
    Condition,
    Disturbance,
    EstablishContact,
    FindHole,
    FindScrew,
    FindSocket,
    FixtureShift,
    Gains,
    Insert,
    LearnedTermination,
    MoveToPose,
    Noise,
    NoProgress,
    Plug,
    Pose,
    PoseReached,
    Positions,
    PositionThreshold,
    Push,
    Randomisation,
    Recipe,
    Recovery,
    Reflex,
    RisenAbove,
    Screw,
    Settled,
    Simulation,
    Tank,
    Termination,
    Unplug,
    Vec3,
    Vec6,
    disturbance_bo,
    json_schema,
)
from blendctl.vocabulary import BO_KINDS, MODEL_FOR_KIND

__all__ = [
    "BO",
    "BO_KINDS",
    "MODEL_FOR_KIND",
    "SCHEMA_FILE",
    "TOOLS_FOR_FIXTURE",
    "Axis",
    "Blending",
    "Condition",
    "Disturbance",
    "EstablishContact",
    "FindHole",
    "FindScrew",
    "FindSocket",
    "FixtureShift",
    "Gains",
    "Insert",
    "LearnedTermination",
    "MoveToPose",
    "NoProgress",
    "Noise",
    "Plug",
    "Pose",
    "PoseReached",
    "PositionThreshold",
    "Positions",
    "Push",
    "Randomisation",
    "Recipe",
    "Recovery",
    "Reflex",
    "RisenAbove",
    "Screw",
    "Settled",
    "Simulation",
    "Tank",
    "Termination",
    "Unplug",
    "Vec3",
    "Vec6",
    "apply_overrides",
    "disturbance_bo",
    "json_schema",
    "load_recipe",
    "load_with_overrides",
    "models_dir",
    "parse_override",
    "parse_recipe",
    "recipes_dir",
    "resolve_process",
]
