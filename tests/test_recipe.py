"""Recipe models and ``parse_recipe``: valid edge cases, the cross-field rules, and the messages.

The command-line side (exit codes, one message block per file) is in test_cli_validate.py;
here everything runs in-process and checks the ``(where, what)`` pairs of :class:`RecipeError`.
"""

from __future__ import annotations

import copy
import math
import subprocess
import sys
from pathlib import Path
from typing import Any, get_args

import pytest
import yaml
from pydantic import BaseModel, ValidationError

from blendctl import recipe as rc
from blendctl.errors import BlendctlError, RecipeError
from blendctl.recipe import (
    MODEL_FOR_KIND,
    Pose,
    Recipe,
    load_recipe,
    parse_recipe,
    recipes_dir,
    resolve_process,
)
from blendctl.vocabulary import BO_KINDS

TOUCH_TEXT = (recipes_dir() / "touch.yaml").read_text(encoding="utf-8")
TOUCH: dict[str, Any] = yaml.safe_load(TOUCH_TEXT)
X_A = (0.465, -0.156, 0.094, 0.962, -0.275, -0.002)
"""The paper's execution position x_A (Sec. III.B): position [m] + quaternion vector part."""


def _mutated(path: tuple[str | int, ...], value: object) -> str:
    data = copy.deepcopy(TOUCH)
    node: Any = data  # mappings and lists, indexed by str and int
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None)


def _problems(text: str) -> list[tuple[str, str]]:
    with pytest.raises(RecipeError) as info:
        parse_recipe(text, "r.yaml")
    assert info.value.path == "r.yaml"
    return info.value.problems


def _fields(problems: list[tuple[str, str]]) -> list[str]:
    """The dotted paths of ``problems`` without their ``(line N)``."""
    return [where.split(" (line ")[0] for where, _ in problems]


def _line_with(text: str, fragment: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if fragment in line)


# --- the schema itself -----------------------------------------------------------------------


def _models(root: type[BaseModel]) -> set[type[BaseModel]]:
    """``root`` and every model reachable through its fields' annotations."""
    seen: set[type[BaseModel]] = set()
    todo: list[object] = [root]
    while todo:
        tp = todo.pop()
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            if tp not in seen:
                seen.add(tp)
                todo.extend(f.annotation for f in tp.model_fields.values())
        else:
            todo.extend(get_args(tp))
    return seen


def test_every_field_is_described() -> None:
    """STYLE: a description on every recipe field (units in the name or the description)."""
    bare = [
        f"{m.__name__}.{n}" for m in _models(Recipe) for n, f in m.model_fields.items() if not f.description
    ]
    assert not bare, f"fields without a description: {sorted(bare)}"


def test_bo_kinds_are_the_vocabulary() -> None:
    """The BO union's kinds are vocabulary.BO_KINDS, in Table I's order, and rc re-exports that."""
    (union, *_) = get_args(rc.BO)
    kinds = tuple(str(k) for m in get_args(union) for k in get_args(m.model_fields["kind"].annotation))
    assert kinds == BO_KINDS
    assert rc.BO_KINDS is BO_KINDS


def test_import_loads_nothing_heavy() -> None:
    """``blendctl validate`` must stay instant: the recipe package imports no simulator or learner."""
    heavy = ("numpy", "torch", "mujoco", "pinocchio", "numba")
    probe = f"import sys, blendctl.recipe; print(sorted(m for m in {heavy!r} if m in sys.modules))"
    proc = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=60, check=True
    )
    assert proc.stdout.strip() == "[]"


# --- valid edge cases -------------------------------------------------------------------------


@pytest.mark.parametrize("path", sorted(recipes_dir().glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_recipes_load(path: Path) -> None:
    recipe = load_recipe(path)
    assert recipe.bos
    for bo in recipe.bos:
        model = MODEL_FOR_KIND[bo.kind]
        assert (bo.termination.learned is None) == (model is None)


def test_touch_round_trip(touch_text: str) -> None:
    """The shipped example parses to the values its YAML states."""
    recipe = parse_recipe(touch_text)
    assert recipe.name == "touch"
    assert [bo.kind for bo in recipe.bos] == ["move_to_pose", "establish_contact"]
    learned = recipe.bos[1].termination.learned
    assert learned is not None
    assert (learned.model, learned.threshold, learned.moving_average) == ("establish_contact", 0.90, 2)


def test_damping_critical_by_default_and_explicit() -> None:
    data = copy.deepcopy(TOUCH)
    del data["bos"][0]["gains"]["damping"]
    data["bos"][1]["gains"]["damping"] = [50, 50, 50, 2.5, 2.5, 2.5]
    recipe = parse_recipe(yaml.safe_dump(data))
    assert recipe.bos[0].gains.damping == "critical"
    assert recipe.bos[1].gains.damping == (50.0, 50.0, 50.0, 2.5, 2.5, 2.5)


def test_integers_are_numbers() -> None:
    """A YAML integer is a valid float ([700, ...] stiffness, threshold 1 is still out of range)."""
    recipe = parse_recipe(_mutated(("bos", 0, "timeout_s"), 6))
    assert recipe.bos[0].timeout_s == 6.0
    assert isinstance(recipe.bos[0].gains.stiffness[0], float)


@pytest.mark.parametrize(("cap", "ok"), [(None, True), (1.0, True), (2.0, True), (0.999, False)])
def test_tank_cap_not_below_initial(cap: float | None, ok: bool) -> None:
    text = _mutated(("tank",), {"initial_j": 1.0, "cap_j": cap})
    if ok:
        assert parse_recipe(text).tank.cap_j == cap
    else:
        problems = _problems(text)
        assert _fields(problems) == ["tank.cap_j"]
        assert "at least initial_j" in problems[0][1]


def _rotate_z(wxyz: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """Third column of the rotation matrix of a unit quaternion: the tool z axis in the base frame."""
    w, x, y, z = wxyz
    return (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))


def test_paper_x_a_normalises_to_tool_down() -> None:
    """x_A's vector part has norm ~1.0005 > 1: w clamps to 0, the result is unit, tool z points down."""
    pose = Pose.model_validate(list(X_A))
    q = pose.quaternion_wxyz()
    assert math.isclose(math.fsum(c * c for c in q), 1.0, abs_tol=1e-12)
    assert q[0] == pytest.approx(0.0, abs=1e-9)
    z_axis = _rotate_z(q)
    assert z_axis == pytest.approx((0.0, 0.0, -1.0), abs=0.01)
    # Direction of the vector part is kept.
    n = math.sqrt(sum(c * c for c in X_A[3:]))
    assert q[1:] == pytest.approx(tuple(c / n for c in X_A[3:]), abs=1e-12)


def test_short_vector_part_gets_scalar_part() -> None:
    """|v| = 0.8 is normalisable: w = 0.6."""
    q = Pose.model_validate([0, 0, 0, 0.8, 0, 0]).quaternion_wxyz()
    assert q == pytest.approx((0.6, 0.8, 0.0, 0.0))


@pytest.mark.parametrize("norm", [0.2, 0.49, 1.06, 3.0])
def test_quaternion_far_from_unit_rejected(norm: float) -> None:
    problems = _problems(_mutated(("positions", "A"), [*X_A[:3], norm, 0.0, 0.0]))
    assert _fields(problems) == ["positions.A"]
    assert f"norm {norm:.3f}" in problems[0][1]


def test_training_position_near_b_rejected() -> None:
    near_b = list(TOUCH["positions"]["B"])
    near_b[0] += 0.01  # 10 mm, below the 20 mm minimum separation
    problems = _problems(_mutated(("positions", "training", "T2"), near_b))
    assert _fields(problems) == ["positions.training.T2"]
    assert "10.0 mm from B" in problems[0][1]


# --- errors: where and what -------------------------------------------------------------------


def test_yaml_syntax_error_reports_line_and_column() -> None:
    text = TOUCH_TEXT.replace("tool: peg_6mm", "tool: [peg_6mm")
    (where, what), *_ = _problems(text)
    line = _line_with(text, "fixture: plate")  # the flow sequence runs on into the next key
    assert where.startswith(f"line {line}, column ")
    assert "YAML syntax error" in what
    assert f"starts on line {_line_with(text, 'tool: [peg_6mm')}" in what


def test_mismatched_model_names_the_field_and_its_line() -> None:
    text = TOUCH_TEXT.replace("model: establish_contact", "model: find_hole")
    problems = _problems(text)
    line = _line_with(text, "model: find_hole")
    assert problems == [
        (
            f"bos.1.termination.learned.model (line {line})",
            "model 'find_hole' does not exist for kind 'establish_contact'; "
            "its Table II model is 'establish_contact'",
        )
    ]


def test_model_validate_alone_also_names_the_field() -> None:
    """Without parse_recipe (plain pydantic), the message still names termination.learned.model."""
    data = yaml.safe_load(TOUCH_TEXT.replace("model: establish_contact", "model: plug"))
    with pytest.raises(ValidationError) as info:
        Recipe.model_validate(data)
    (err,) = info.value.errors()
    assert err["loc"][:2] == ("bos", 1)
    assert "termination.learned.model" in err["msg"]


def test_all_problems_reported_at_once() -> None:
    data = copy.deepcopy(TOUCH)
    data["bos"][0]["gains"]["stiffness"] = [1, 2, 3]
    data["bos"][1]["timeout_s"] = -1
    data["tool"] = "hammer"
    fields = _fields(_problems(yaml.safe_dump(data)))
    assert set(fields) == {"tool", "bos.0.gains.stiffness", "bos.1.timeout_s"}


def test_duplicate_key_reported_with_both_lines() -> None:
    text = TOUCH_TEXT.replace("    duration_s: 3.0\n", "    duration_s: 3.0\n    duration_s: 4.0\n")
    ((where, what),) = _problems(text)
    assert where == f"bos.0.duration_s (line {_line_with(text, 'duration_s: 4.0')})"
    assert f"first given on line {_line_with(text, 'duration_s: 3.0')}" in what


def test_yaml_merge_keys_are_not_duplicates() -> None:
    text = TOUCH_TEXT.replace(
        "blending: {duration_s: 0.5, sharpness: 10.0}",
        "defaults: &b {duration_s: 0.5, sharpness: 10.0}\nblending: {<<: *b, sharpness: 8.0}",
    )
    problems = _problems(text)  # 'defaults' is an unknown field, but the merge is fine
    assert _fields(problems) == ["defaults"]


@pytest.mark.parametrize(
    ("value", "words"),
    [("0.5", "expected a number"), (True, "expected a number"), (math.nan, "finite"), (-math.inf, "finite")],
)
def test_numbers_must_be_finite_yaml_numbers(value: object, words: str) -> None:
    problems = _problems(_mutated(("bos", 1, "gains", "force_p"), value))
    assert _fields(problems) == ["bos.1.gains.force_p"]
    assert words in problems[0][1]


def test_damping_union_message() -> None:
    problems = _problems(_mutated(("bos", 1, "gains", "damping"), [1, 2, 3, 4, 5, "x"]))
    assert _fields(problems) == ["bos.1.gains.damping"]
    assert problems[0][1] == "must be 'critical' or a list of 6 numbers; item 5: expected a number, got 'x'"


def test_pose_number_is_pointed_at() -> None:
    """A bad number in [x, y, z, qx, qy, qz] is named by its index in that list."""
    pose = [*X_A[:4], "east", X_A[5]]
    problems = _problems(_mutated(("positions", "B"), pose))
    assert _fields(problems) == ["positions.B.4"]


def test_missing_termination_needs_learned() -> None:
    data = copy.deepcopy(TOUCH)
    del data["bos"][1]["termination"]
    problems = _problems(yaml.safe_dump(data))
    assert _fields(problems) == ["bos.1.termination.learned"]


def test_training_may_not_be_named_a() -> None:
    problems = _problems(_mutated(("positions", "training", "A"), [0.3, 0.3, 0.1, 1.0, 0.0, 0.0]))
    assert _fields(problems) == ["positions.training.A"]


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("", "empty"),
        ("# only a comment\n", "empty"),
        ("just a string\n", "not a str"),
        ("[1, 2]\n", "not a list"),
        ("a: " + "[" * 100 + "]" * 100 + "\n", "nested too deeply"),
        ("a: " + "[" * 600 + "]" * 600 + "\n", "nested too deeply"),
        ("a: &a [*a]\n", "nested too deeply"),
        ("x: 1\n--- \nx: 2\n", "single document"),
        ("x: !!python/object:os.system ls\n", "constructor"),
    ],
    ids=["empty", "comment", "scalar", "list", "deep", "deeper", "self-alias", "two-docs", "python-tag"],
)
def test_not_a_recipe_document(text: str, words: str) -> None:
    problems = _problems(text)
    assert len(problems) == 1
    assert words in problems[0][1]


def test_alias_bomb_is_refused_quickly() -> None:
    """Nested aliases could expand a 300-byte file to 10^8 values; the loader stops early."""
    lines = ["l0: &l0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    lines += [f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * 10)}]" for i in range(1, 8)]
    problems = _problems("\n".join(lines) + "\n")
    assert problems[0][0] == "<file>"
    assert "expands to more than" in problems[0][1]


def test_load_recipe_file_problems(tmp_path: Path) -> None:
    cases = {
        "missing.yaml": "no such file",
        "folder.yaml": "is a directory",
        "latin1.yaml": "not UTF-8",
        "huge.yaml": "too large",
    }
    (tmp_path / "folder.yaml").mkdir()
    (tmp_path / "latin1.yaml").write_bytes(b"name: x\ndescription: caf\xe9\n")
    with (tmp_path / "huge.yaml").open("wb") as f:
        f.truncate(2 << 20)
    for name, words in cases.items():
        with pytest.raises(RecipeError) as info:
            load_recipe(tmp_path / name)
        assert info.value.path == str(tmp_path / name)
        assert words in info.value.problems[0][1]
    with pytest.raises(RecipeError) as info:
        load_recipe(tmp_path / "latin1.yaml")
    assert info.value.problems[0][0] == "line 2"


def test_utf8_bom_is_accepted(tmp_path: Path, touch_text: str) -> None:
    path = tmp_path / "bom.yaml"
    path.write_bytes(b"\xef\xbb\xbf" + touch_text.encode("utf-8"))
    assert load_recipe(path).name == "touch"


def test_resolve_process(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert resolve_process("touch") == recipes_dir() / "touch.yaml"
    monkeypatch.chdir(tmp_path)
    (tmp_path / "touch").mkdir()  # a folder of that name in the working directory does not win
    assert resolve_process("touch") == recipes_dir() / "touch.yaml"
    assert resolve_process("mine.yaml") == Path("mine.yaml")
    with pytest.raises(BlendctlError, match="unknown process 'no_such_process'") as info:
        resolve_process("no_such_process")
    assert "touch" in str(info.value) and "did you mean" not in str(info.value)  # nothing close
    with pytest.raises(BlendctlError, match=r"unknown process 'usv'; did you mean 'usb'\?"):
        resolve_process("usv")
