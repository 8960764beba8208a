"""The recipe JSON Schema that editors check recipe YAML with (``blendctl schema``).

Every shipped recipe names ``recipes/recipe.schema.json`` on its first line (the
``# yaml-language-server`` comment that VS Code's YAML extension reads). These tests validate the
shipped recipes, as ``yaml.safe_load`` reads them, against that committed copy with the
``jsonschema`` package; check that the copy is what ``blendctl schema`` prints now; and check on
malformed recipes that the schema rejects what the loader rejects, so that it can fail.
"""

from __future__ import annotations

import copy
import json
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import jsonschema
import pytest
import yaml
from typer.testing import CliRunner

from blendctl.cli import app
from blendctl.errors import RecipeError
from blendctl.recipe import SCHEMA_FILE, json_schema, parse_recipe, recipes_dir

COMMITTED = recipes_dir() / SCHEMA_FILE
RECIPES = sorted(recipes_dir().glob("*.yaml"))
FIRST_LINE = f"# yaml-language-server: $schema=./{SCHEMA_FILE}"
REGENERATE = f"blendctl schema --out recipes/{SCHEMA_FILE}"


@pytest.fixture(scope="module")
def validator() -> jsonschema.Draft202012Validator:
    """A validator of the committed copy, the file editors read."""
    schema = json.loads(COMMITTED.read_text(encoding="utf-8"))
    assert jsonschema.validators.validator_for(schema) is jsonschema.Draft202012Validator
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def _errors(validator: jsonschema.Draft202012Validator, data: object) -> list[tuple[str, str]]:
    """Every ``(json path, message)``, with those of each union member a ``oneOf`` tried."""
    found: list[tuple[str, str]] = []
    stack = list(validator.iter_errors(data))
    while stack:
        error = stack.pop()
        found.append((error.json_path, error.message))
        stack.extend(error.context or ())
    return found


def test_shipped_recipes_exist() -> None:
    assert len(RECIPES) >= 6


@pytest.mark.parametrize("path", RECIPES, ids=[p.stem for p in RECIPES])
def test_shipped_recipe_names_the_schema_and_validates_against_it(
    path: Path, validator: jsonschema.Draft202012Validator
) -> None:
    text = path.read_text(encoding="utf-8")
    assert text.splitlines()[0] == FIRST_LINE
    assert (path.parent / SCHEMA_FILE).is_file()
    assert _errors(validator, yaml.safe_load(text)) == []


def test_committed_copy_is_what_blendctl_schema_prints() -> None:
    result = CliRunner().invoke(app, ["schema"])
    assert result.exit_code == 0, result.output
    assert result.stdout == COMMITTED.read_text(encoding="utf-8"), (
        f"recipes/{SCHEMA_FILE} is stale (the recipe models changed); regenerate it: {REGENERATE}"
    )


def test_blendctl_schema_prints_a_draft_2020_12_schema(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["schema"])
    assert result.exit_code == 0, result.output
    schema = json.loads(result.stdout)
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert schema["title"] == "blendctl recipe"
    assert schema == json_schema()
    out = tmp_path / "sub" / SCHEMA_FILE
    written = CliRunner().invoke(app, ["schema", "--out", str(out)])
    assert written.exit_code == 0, written.output
    assert out.read_text(encoding="utf-8") == result.stdout


SIX = [0.465, -0.156, 0.094, 0.962, -0.275, -0.002]
"""The paper's x_A (Sec. III.B): position [m] + quaternion vector part [-]."""
USB: dict[str, Any] = yaml.safe_load((recipes_dir() / "usb.yaml").read_text(encoding="utf-8"))
SHIFT = {
    "kind": "fixture_shift",
    "during": "find_socket",
    "after_s": [0.5, 1.0],
    "distance_m": [0.001, 0.002],
}


def _with(path: tuple[str | int, ...], value: object) -> dict[str, Any]:
    """The usb recipe with the value at ``path`` set (a new key where the mapping lacks it)."""
    data = copy.deepcopy(USB)
    node: Any = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return data


def _without(path: tuple[str | int, ...]) -> dict[str, Any]:
    data = copy.deepcopy(USB)
    node: Any = data
    for key in path[:-1]:
        node = node[key]
    del node[path[-1]]
    return data


REJECTED = {
    "pose_of_five_numbers": (_with(("positions", "A"), SIX[:5]), "$.positions.A", "is too short"),
    "pose_of_seven_numbers": (_with(("positions", "B"), [*SIX, 1.0]), "$.positions.B", "is too long"),
    "pose_of_text": (
        _with(("positions", "training", "T1"), "above A"),
        "$.positions.training.T1",
        "not of type 'array'",
    ),
    "pose_as_fields": (  # the models' own fields: strict loading takes the six numbers only
        _with(("positions", "A"), {"xyz_m": SIX[:3], "quat_xyz": SIX[3:]}),
        "$.positions.A",
        "is not of type 'array'",
    ),
    "unknown_bo_kind": (_with(("bos", 1, "kind"), "establish_contac"), "$.bos[1].kind", "was expected"),
    "bo_without_kind": (_without(("bos", 2, "kind")), "$.bos[2]", "'kind' is a required property"),
    "condition_without_kind": (
        _without(("bos", 0, "termination", "condition", "kind")),
        "$.bos[0].termination.condition",
        "'kind' is a required property",
    ),
    "unknown_disturbance_kind": (
        _with(("simulation", "disturbances"), [{**SHIFT, "kind": "shove"}]),
        "$.simulation.disturbances[0].kind",
        "'fixture_shift' was expected",
    ),
    "typo_in_a_field": (_with(("bos", 0, "timeout_sec"), 6.0), "$.bos[0]", "'timeout_sec' was unexpected"),
    "stiffness_of_five": (
        _with(("bos", 0, "gains", "stiffness"), [700, 700, 700, 50, 50]),
        "$.bos[0].gains.stiffness",
        "is too short",
    ),
    "quoted_number": (_with(("bos", 0, "timeout_s"), "6.0"), "$.bos[0].timeout_s", "not of type 'number'"),
    "negative_timeout": (_with(("bos", 0, "timeout_s"), -1.0), "$.bos[0].timeout_s", "minimum of 0"),
    "empty_during": (
        _with(("simulation", "disturbances"), [{**SHIFT, "during": []}]),
        "$.simulation.disturbances[0].during",
        "should be non-empty",
    ),
}
"""Malformed recipes the loader refuses, and where and why the schema must refuse them."""

ACCEPTED = {
    "during_one_label": _with(("simulation", "disturbances"), [SHIFT]),
    "during_a_list": _with(("simulation", "disturbances"), [{**SHIFT, "during": ["find_socket", "plug"]}]),
    "damping_of_six_numbers": _with(("bos", 0, "gains", "damping"), [50, 50, 50, 3, 3, 3]),
    "tank_with_a_cap": _with(("tank", "cap_j"), 5),
    "condition_settled": _with(
        ("bos", 4, "termination", "condition"), {"kind": "settled", "duration_s": 2.0}
    ),
}
"""Other forms the loader accepts, which the schema must accept too."""


@pytest.mark.parametrize(("data", "where", "why"), REJECTED.values(), ids=REJECTED.keys())
def test_schema_rejects_what_the_loader_rejects(
    data: dict[str, Any], where: str, why: str, validator: jsonschema.Draft202012Validator
) -> None:
    with pytest.raises(RecipeError):
        parse_recipe(yaml.safe_dump(data), "bad.yaml")
    errors = _errors(validator, data)
    assert errors, "the schema accepts a recipe that blendctl validate refuses"
    assert any(path == where and why in message for path, message in errors), errors


@pytest.mark.parametrize("data", ACCEPTED.values(), ids=ACCEPTED.keys())
def test_schema_accepts_what_the_loader_accepts(
    data: dict[str, Any], validator: jsonschema.Draft202012Validator
) -> None:
    parse_recipe(yaml.safe_dump(data), "good.yaml")
    assert _errors(validator, data) == []


def _subschemas(node: object) -> Iterator[dict[str, Any]]:
    if isinstance(node, dict):
        yield node
        for value in node.values():
            yield from _subschemas(value)
    elif isinstance(node, list):
        for value in node:
            yield from _subschemas(value)


def test_every_tagged_union_member_requires_its_tag() -> None:
    """A ``oneOf`` picks by ``kind`` only if every member requires it (as pydantic's union does)."""
    schema = json_schema()
    unions = [s for s in _subschemas(schema) if "discriminator" in s]
    assert len(unions) == 3  # BOs, termination conditions, disturbances
    for union in unions:
        tag = union["discriminator"]["propertyName"]
        for member in union["oneOf"]:
            target = schema["$defs"][member["$ref"].removeprefix("#/$defs/")]
            assert tag in target["required"], f"{member['$ref']} does not require {tag!r}"
            assert "const" in target["properties"][tag]


def _is_numeric(prop: dict[str, Any]) -> bool:
    if prop.get("type") in ("number", "integer"):
        return True
    if prop.get("type") == "array" and "prefixItems" in prop:
        return all(item.get("type") == "number" for item in prop["prefixItems"])
    return any(_is_numeric(alt) for alt in prop.get("anyOf", []))


def test_every_number_carries_its_unit_into_the_schema() -> None:
    """Each number a recipe holds is described with its unit in brackets: [m], [N/m, Nm/rad], [-]."""
    schema = json_schema()
    defs = schema["$defs"]
    checked = 0
    for name, model in [("Recipe", schema), *defs.items()]:
        for field, prop in model.get("properties", {}).items():
            # pydantic leaves out a field's description where it repeats its model's docstring
            target = defs.get(prop.get("$ref", "").removeprefix("#/$defs/"), {})
            assert prop.get("description") or target.get("description"), f"{name}.{field}: no description"
            if _is_numeric(prop):
                assert re.search(r"\[[^\]]+\]", prop["description"]), f"{name}.{field}: no [unit]"
                checked += 1
    pose = schema["$defs"]["Pose"]
    assert [item["description"] for item in pose["prefixItems"]] == [
        "x [m]",
        "y [m]",
        "z [m]",
        "qx [-]",
        "qy [-]",
        "qz [-]",
    ]
    assert checked > 50
