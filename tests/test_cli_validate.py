"""``blendctl validate`` on malformed recipes: exit 2, the file and field named, never a traceback.

Every malformed recipe is built from ``recipes/touch.yaml`` (load, mutate, dump), so the cases
follow the schema as it grows. One subprocess validates all of them at once (the real CLI, as a
user runs it); each file's message block is then checked on its own. The exit code of each file
alone is checked in-process with typer's runner, which costs milliseconds instead of a
subprocess each.
"""

from __future__ import annotations

import copy
import math
import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import yaml
from typer.testing import CliRunner

from blendctl.cli import app
from blendctl.recipe import recipes_dir

TOUCH_TEXT = (recipes_dir() / "touch.yaml").read_text(encoding="utf-8")
TOUCH: dict[str, Any] = yaml.safe_load(TOUCH_TEXT)

_DIR = object()
"""Content marker: create a directory where the recipe file should be."""
_ABSENT = object()
"""Content marker: create nothing (a file that does not exist)."""


@dataclass(frozen=True)
class Case:
    """One malformed recipe and what the message about it must say."""

    name: str
    content: str | bytes | object
    field: str
    """Field path (``bos.1.gains.stiffness``), ``line N`` or ``<file>`` the message must name."""
    words: str
    """Fragment of the explanation, lower case."""


def _dump(data: object) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None, allow_unicode=True)


def _walk(data: Any, path: tuple[str | int, ...]) -> Any:
    for key in path:
        data = data[key]
    return data


def _with(path: tuple[str | int, ...], value: object) -> str:
    """touch.yaml with the field at ``path`` set to ``value``."""
    data = copy.deepcopy(TOUCH)
    _walk(data, path[:-1])[path[-1]] = value
    return _dump(data)


def _without(path: tuple[str | int, ...]) -> str:
    """touch.yaml without the field at ``path``."""
    data = copy.deepcopy(TOUCH)
    del _walk(data, path[:-1])[path[-1]]
    return _dump(data)


def _renamed(path: tuple[str | int, ...], new_key: str) -> str:
    """touch.yaml with the key at ``path`` renamed (a typo)."""
    data = copy.deepcopy(TOUCH)
    parent = _walk(data, path[:-1])
    parent[new_key] = parent.pop(path[-1])
    return _dump(data)


def _line_with(text: str, fragment: str) -> int:
    """1-based number of the first line of ``text`` containing ``fragment``."""
    return next(i for i, line in enumerate(text.splitlines(), 1) if fragment in line)


def _unplug_without_condition() -> tuple[str, str]:
    """touch.yaml with an unplug BO appended whose termination has no condition."""
    shipped = (yaml.safe_load(p.read_text(encoding="utf-8")) for p in sorted(recipes_dir().glob("*.yaml")))
    unplug = next(
        (bo for r in shipped if isinstance(r, dict) for bo in r.get("bos", []) if bo.get("kind") == "unplug"),
        None,
    )
    if unplug is None:  # no shipped recipe unplugs yet: a minimal one
        unplug = {
            "kind": "unplug",
            "gains": TOUCH["bos"][1]["gains"],
            "pull_force_n": 15.0,
            "period_s": 1.0,
            "duty": 0.6,
            "timeout_s": 5.0,
        }
    unplug = copy.deepcopy(unplug)
    unplug["termination"] = {"baseline": {"axis": "z", "op": "above", "value_m": 0.005}}
    data = copy.deepcopy(TOUCH)
    data["bos"].append(unplug)
    return _dump(data), f"bos.{len(data['bos']) - 1}.termination.condition"


A = TOUCH["positions"]["A"]
STIFFNESS = TOUCH["bos"][1]["gains"]["stiffness"]
UNPLUG_TEXT, UNPLUG_FIELD = _unplug_without_condition()
_TAB_TEXT = TOUCH_TEXT.replace("fixture: plate", "\tfixture: plate")

CASES = [
    Case("yaml_syntax", _TAB_TEXT, f"line {_line_with(_TAB_TEXT, 'fixture: plate')}", "yaml syntax error"),
    Case(
        "duplicate_key",
        TOUCH_TEXT.replace("fixture: plate", "fixture: plate\ntool: peg_3mm"),
        "tool",
        "duplicate",
    ),
    Case(
        "two_documents",
        TOUCH_TEXT + "---\nname: other\n",
        f"line {TOUCH_TEXT.count(chr(10)) + 1}",
        "single document",
    ),
    Case("top_level_list", "- name: touch\n- tool: peg_6mm\n", "<file>", "mapping"),
    Case("empty_file", "", "<file>", "empty"),
    Case("unknown_top_field", _with(("colour",), "red"), "colour", "unknown field"),
    Case("unknown_bo_field", _with(("bos", 1, "gainz"), 1.0), "bos.1.gainz", "did you mean 'gains'"),
    Case(
        "unknown_gains_field",
        _renamed(("bos", 1, "gains", "stiffness"), "stifness"),
        "bos.1.gains.stifness",
        "did you mean 'stiffness'",
    ),
    Case("string_for_number", _with(("bos", 1, "timeout_s"), "five"), "bos.1.timeout_s", "expected a number"),
    Case("quoted_number", _with(("bos", 1, "timeout_s"), "5.0"), "bos.1.timeout_s", "expected a number"),
    Case("bool_for_number", _with(("bos", 1, "gains", "force_p"), True), "bos.1.gains.force_p", "number"),
    Case(
        "five_stiffness_values",
        _with(("bos", 1, "gains", "stiffness"), STIFFNESS[:5]),
        "bos.1.gains.stiffness",
        "6 numbers, got 5",
    ),
    Case(
        "seven_stiffness_values",
        _with(("bos", 1, "gains", "stiffness"), [*STIFFNESS, 1.0]),
        "bos.1.gains.stiffness",
        "6 numbers, got 7",
    ),
    Case(
        "negative_stiffness",
        _with(("bos", 1, "gains", "stiffness"), [-700.0, *STIFFNESS[1:]]),
        "bos.1.gains.stiffness",
        "non-negative",
    ),
    Case(
        "negative_force_gain",
        _with(("bos", 1, "gains", "force_p"), -0.5),
        "bos.1.gains.force_p",
        "at least 0",
    ),
    Case(
        "nan_stiffness",
        _with(("bos", 1, "gains", "stiffness"), [math.nan, *STIFFNESS[1:]]),
        "bos.1.gains.stiffness.0",
        "finite",
    ),
    Case("inf_force_gain", _with(("bos", 1, "gains", "force_i"), math.inf), "bos.1.gains.force_i", "finite"),
    Case(
        "bad_damping",
        _with(("bos", 1, "gains", "damping"), "crit"),
        "bos.1.gains.damping",
        "'critical' or a list of 6 numbers",
    ),
    Case(
        "threshold_zero",
        _with(("bos", 1, "termination", "learned", "threshold"), 0.0),
        "bos.1.termination.learned.threshold",
        "(0, 1)",
    ),
    Case(
        "threshold_above_one",
        _with(("bos", 1, "termination", "learned", "threshold"), 1.2),
        "bos.1.termination.learned.threshold",
        "(0, 1)",
    ),
    Case(
        "moving_average_zero",
        _with(("bos", 1, "termination", "learned", "moving_average"), 0),
        "bos.1.termination.learned.moving_average",
        "at least 1",
    ),
    Case(
        "moving_average_fraction",
        _with(("bos", 1, "termination", "learned", "moving_average"), 2.5),
        "bos.1.termination.learned.moving_average",
        "whole number",
    ),
    Case(
        "unknown_bo_kind",
        _with(("bos", 1, "kind"), "establish_contakt"),
        "bos.1.kind",
        "known kinds: move_to_pose",
    ),
    Case("missing_bo_kind", _without(("bos", 1, "kind")), "bos.1.kind", "missing 'kind'"),
    Case(
        "missing_learned",
        _without(("bos", 1, "termination", "learned")),
        "bos.1.termination.learned",
        "table ii model",
    ),
    Case(
        "missing_baseline",
        _without(("bos", 1, "termination", "baseline")),
        "bos.1.termination.baseline",
        "position-threshold baseline",
    ),
    Case(
        "model_of_other_kind",
        _with(("bos", 1, "termination", "learned", "model"), "plug"),
        "bos.1.termination.learned.model",
        "does not exist for kind 'establish_contact'",
    ),
    Case(
        "model_unknown",
        _with(("bos", 1, "termination", "learned", "model"), "contact_v2"),
        "bos.1.termination.learned.model",
        "does not exist",
    ),
    Case(
        "learned_on_move_to_pose",
        _with(
            ("bos", 0, "termination", "learned"),
            {"model": "establish_contact", "threshold": 0.9, "moving_average": 2},
        ),
        "bos.0.termination.learned",
        "no table ii model",
    ),
    Case(
        "move_to_pose_without_condition",
        _without(("bos", 0, "termination", "condition")),
        "bos.0.termination.condition",
        "needs termination.condition",
    ),
    Case("unplug_without_condition", UNPLUG_TEXT, UNPLUG_FIELD, "needs termination.condition"),
    Case(
        "unknown_condition_kind",
        _with(("bos", 0, "termination", "condition", "kind"), "arrived"),
        "bos.0.termination.condition.kind",
        "known kinds: pose_reached",
    ),
    Case(
        "quaternion_norm_0.2", _with(("positions", "A"), [*A[:3], 0.2, 0.0, 0.0]), "positions.A", "norm 0.200"
    ),
    Case(
        "quaternion_norm_3", _with(("positions", "B"), [*A[:3], 3.0, 0.0, 0.0]), "positions.B", "norm 3.000"
    ),
    Case("pose_five_numbers", _with(("positions", "A"), A[:5]), "positions.A", "6 numbers"),
    Case(
        "training_equals_A",
        _with(("positions", "training", "T1"), A),
        "positions.training.T1",
        "0.0 mm from a",
    ),
    Case("empty_bos", _with(("bos",), []), "bos", "at least 1"),
    Case("unknown_tool", _with(("tool",), "hammer"), "tool", "got 'hammer'"),
    Case("unknown_fixture", _with(("fixture",), "plat"), "fixture", "did you mean 'plate'"),
    Case(
        "missing_timeout", _without(("bos", 1, "timeout_s")), "bos.1.timeout_s", "required field 'timeout_s'"
    ),
    Case("tank_cap_below_initial", _with(("tank", "cap_j"), 0.5), "tank.cap_j", "at least initial_j"),
    Case(
        "non_utf8",
        TOUCH_TEXT.encode("utf-8").replace(b"touch", b"t\xf6uch", 1),
        f"line {_line_with(TOUCH_TEXT, 'touch')}",
        "utf-8",
    ),
    Case(
        "nul_character",
        TOUCH_TEXT.replace("name: touch", "name: to\x00uch"),
        f"line {_line_with(TOUCH_TEXT, 'name: touch')}",
        "not allowed",
    ),
    Case("nonexistent_file", _ABSENT, "<file>", "no such file"),
    Case("directory", _DIR, "<file>", "directory"),
]


def _write(case: Case, folder: Path) -> Path:
    path = folder / f"{case.name}.yaml"
    if case.content is _DIR:
        path.mkdir()
    elif isinstance(case.content, bytes):
        path.write_bytes(case.content)
    elif isinstance(case.content, str):
        path.write_text(case.content, encoding="utf-8")
    return path


def _cli(*args: str | Path) -> subprocess.CompletedProcess[str]:
    """The real command line, as a user runs it."""
    env = {**os.environ, "COLUMNS": "80", "NO_COLOR": "1"}  # narrow: long paths must not wrap
    return subprocess.run(
        [sys.executable, "-m", "blendctl.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
        check=False,
    )


def _blocks(stderr: str) -> dict[str, str]:
    """Split validate's stderr into one message block per file: ``error: PATH: invalid recipe``,
    then one ``PATH[:LINE[:COLUMN]]: [field: ]message`` line per problem, kept without its ``PATH:``."""
    blocks: dict[str, str] = {}
    current = None
    for line in stderr.splitlines():
        if line.startswith("error: ") and line.endswith(": invalid recipe"):
            current = line.removeprefix("error: ").removesuffix(": invalid recipe")
            blocks[current] = ""
        elif current is not None and line.startswith(f"{current}:"):
            blocks[current] += line.removeprefix(f"{current}:") + "\n"
    return blocks


_PROBLEM = re.compile(r"(?:(\d+)(?::\d+)?:)? (.*)")
"""A problem line of a block: ``31: field: message``, `` field: message``, ``3:1: message``."""
_FIELD = re.compile(r"[A-Za-z_]\w*(?:\.\w+)*")


def _where(problem: str) -> str:
    """The ``case.field`` a problem line names: its dotted field, else ``line N``, else ``<file>``."""
    match = _PROBLEM.fullmatch(problem)
    assert match is not None, problem
    line, rest = match.groups()
    head, sep, _ = rest.partition(": ")
    if sep and _FIELD.fullmatch(head):
        return head
    return f"line {line}" if line else "<file>"


@pytest.fixture(scope="module")
def bad_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Every malformed case written under one folder (a long path, deliberately)."""
    folder = tmp_path_factory.mktemp("bad_recipes_with_a_rather_long_folder_name_that_must_not_wrap")
    return {case.name: _write(case, folder) for case in CASES}


@pytest.fixture(scope="module")
def batch(bad_files: dict[str, Path]) -> tuple[subprocess.CompletedProcess[str], dict[str, str]]:
    """One CLI run validating every malformed file at once."""
    proc = _cli("validate", *bad_files.values())
    return proc, _blocks(proc.stderr)


def test_cases_are_distinct_and_many() -> None:
    """The acceptance asks for at least 12 distinct malformed recipes."""
    assert len({c.name for c in CASES}) == len(CASES) >= 12
    contents = [c.content for c in CASES if isinstance(c.content, (str, bytes))]
    assert len(set(contents)) == len(contents)


def test_batch_exits_2_without_traceback(
    batch: tuple[subprocess.CompletedProcess[str], dict[str, str]],
) -> None:
    proc, blocks = batch
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr
    assert proc.stdout == ""  # nothing validated
    assert f"{len(CASES)} of {len(CASES)} recipes are invalid" in proc.stderr
    assert len(blocks) == len(CASES)


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_message_names_file_and_field(
    case: Case,
    bad_files: dict[str, Path],
    batch: tuple[subprocess.CompletedProcess[str], dict[str, str]],
) -> None:
    """Each file's block names the file, the field path (or line), and says what is wrong."""
    _, blocks = batch
    path = str(bad_files[case.name])
    assert path in blocks, f"no message block for {path}"
    block = blocks[path]
    assert case.field in [_where(problem) for problem in block.splitlines()], block
    assert case.words in block.lower(), block


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_each_file_alone_exits_2(case: Case, bad_files: dict[str, Path]) -> None:
    """In-process (typer's runner): exit code 2 and no exception other than the exit."""
    result = CliRunner().invoke(app, ["validate", str(bad_files[case.name])])
    assert result.exit_code == 2, result.output
    assert isinstance(result.exception, SystemExit)
    assert str(bad_files[case.name]) in result.stderr


def test_field_lines_point_at_the_field(tmp_path: Path) -> None:
    """A single-file run of the real CLI: the model/kind mismatch names its field and line."""
    text = TOUCH_TEXT.replace("model: establish_contact", "model: plug")
    path = tmp_path / "mismatch.yaml"
    path.write_text(text, encoding="utf-8")
    proc = _cli("validate", path)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stdout + proc.stderr
    line = _line_with(text, "model: plug")
    assert f"{path}: invalid recipe" in proc.stderr
    assert f"{path}:{line}: bos.1.termination.learned.model: model 'plug' does not exist" in proc.stderr


def test_good_and_bad_together(tmp_path: Path) -> None:
    """Valid files are reported ok even when another file fails; the exit code is still 2."""
    bad = tmp_path / "bad.yaml"
    bad.write_text(_with(("bos", 1, "gains", "stiffness"), STIFFNESS[:5]), encoding="utf-8")
    good = recipes_dir() / "touch.yaml"
    proc = _cli("validate", good, bad)
    assert proc.returncode == 2
    assert f"ok {good}: touch" in proc.stdout
    assert f"{bad}: invalid recipe" in proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr


SHIPPED = sorted(recipes_dir().glob("*.yaml"))


def test_every_shipped_recipe_validates() -> None:
    """Whatever recipes/ holds (touch, usb, peg-*, screw-*, ...), all of it validates: exit 0."""
    assert SHIPPED, "no shipped recipes found"
    proc = _cli("validate", *SHIPPED)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr
    for path in SHIPPED:
        assert f"ok {path}:" in proc.stdout


def test_recipes_command_lists_shipped_processes() -> None:
    result = CliRunner(env={"COLUMNS": "200"}).invoke(app, ["recipes"])
    assert result.exit_code == 0, result.output
    assert "touch" in result.stdout


def _shipped_text(name: str) -> str:
    return (recipes_dir() / f"{name}.yaml").read_text(encoding="utf-8")


@pytest.mark.parametrize(
    ("recipe", "shipped_tool", "tool", "fixture"),
    [
        ("screw-small", "screwdriver", "usb_plug", "screw_m4"),
        ("peg-ht", "peg_3mm", "peg_6mm", "peg_hole_3mm"),
    ],
    ids=["usb_plug_on_screw_m4", "peg_6mm_in_peg_hole_3mm"],
)
def test_tool_that_cannot_serve_the_fixture(
    recipe: str, shipped_tool: str, tool: str, fixture: str, tmp_path: Path
) -> None:
    """A shipped recipe with the wrong tool: exit 2 naming the tool, the fixture and the line of tool."""
    shipped = _shipped_text(recipe)
    assert f"\ntool: {shipped_tool}\n" in shipped and f"\nfixture: {fixture}\n" in shipped
    text = shipped.replace(f"\ntool: {shipped_tool}\n", f"\ntool: {tool}\n")
    path = tmp_path / f"{recipe}-with-{tool}.yaml"
    path.write_text(text, encoding="utf-8")
    proc = _cli("validate", path)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr
    assert proc.stdout == ""
    line = _line_with(text, f"tool: {tool}")
    assert f"{path}: invalid recipe" in proc.stderr
    assert f"{path}:{line}: tool: tool {tool!r} cannot serve fixture {fixture!r}" in proc.stderr


def test_tools_for_fixture_covers_the_schema() -> None:
    """Every fixture of the schema has its tools, every tool serves the plate, shipped pairs are allowed."""
    from typing import get_args

    from blendctl.recipe import TOOLS_FOR_FIXTURE, Recipe, load_recipe

    tools = set(get_args(Recipe.model_fields["tool"].annotation))
    fixtures = set(get_args(Recipe.model_fields["fixture"].annotation))
    assert set(TOOLS_FOR_FIXTURE) == fixtures
    assert all(set(served) <= tools for served in TOOLS_FOR_FIXTURE.values())
    assert set(TOOLS_FOR_FIXTURE["plate"]) == tools
    for path in SHIPPED:  # the real CLI run over them is test_every_shipped_recipe_validates
        recipe = load_recipe(path)
        assert recipe.tool in TOOLS_FOR_FIXTURE[recipe.fixture], path


def test_run_negative_seed_is_a_usage_error(tmp_path: Path) -> None:
    """numpy refuses negative seeds: the CLI says so (exit 2) before any trial or log folder."""
    log_dir = tmp_path / "logs"
    proc = _cli("run", "touch", "--seed", "-1", "--log-dir", log_dir)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr
    assert "--seed" in proc.stderr
    assert not log_dir.exists()


def test_run_unbuildable_fixture_is_a_clear_error(tmp_path: Path) -> None:
    """A screw so low the block under it would be below the table validates, then fails to build: exit 2."""
    shipped = _shipped_text("screw-small")
    a_line = next(line for line in shipped.splitlines() if line.strip().startswith("A: ["))
    a = yaml.safe_load(a_line.strip())["A"]
    text = shipped.replace(a_line, f"  A: {[*a[:2], 0.005, *a[3:]]}")
    path = tmp_path / "screw-too-low.yaml"
    path.write_text(text, encoding="utf-8")
    assert _cli("validate", path).returncode == 0  # the schema cannot see it: the fixture builder does
    log_dir = tmp_path / "logs"
    proc = _cli("run", path, "--log-dir", log_dir, "--json")
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr
    assert proc.stdout == ""  # no trial result
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, proc.stderr
    assert "screw_m4" in errors[0] and "no room" in errors[0], proc.stderr
    assert not list(log_dir.rglob("*.mcap"))  # no half-written log
