"""Issue 30, hardening: no input hangs a run, escapes its folder or ends in a traceback.

One test per defect the issue found (each failed before the fix), driven through the real CLI
(typer's runner, in-process; a subprocess where a terminal's bytes matter), and a fuzz test of
recipe fields and ``--set`` values through ``validate``-level code. Nothing here runs a trial:
the whole-run checks (the resume of a campaign with a broken log) live in test_campaign.py.
"""

from __future__ import annotations

import copy
import json
import math
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path
from typing import Any, get_args

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner, Result

from blendctl.cli import _message, app
from blendctl.errors import BlendctlError, RecipeError, printable
from blendctl.files import inside, read_json, write_atomic
from blendctl.recipe import apply_overrides, models_dir, parse_recipe, recipes_dir
from blendctl.runlog import RunLogWriter

TOUCH_TEXT = (recipes_dir() / "touch.yaml").read_text(encoding="utf-8")
TOUCH: dict[str, Any] = yaml.safe_load(TOUCH_TEXT)
USB_TEXT = (recipes_dir() / "usb.yaml").read_text(encoding="utf-8")
USB: dict[str, Any] = yaml.safe_load(USB_TEXT)
RUNNER = CliRunner(env={"COLUMNS": "250", "NO_COLOR": "1"})


def _cli(*args: str | Path) -> Result:
    return RUNNER.invoke(app, [str(a) for a in args])


def _recipe(tmp_path: Path, data: dict[str, Any], name: str = "bad.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False, allow_unicode=True), encoding="utf-8")
    return path


def _with(base: dict[str, Any], path: tuple[str | int, ...], value: object) -> dict[str, Any]:
    data = copy.deepcopy(base)
    node = data
    for key in path[:-1]:
        node = node.setdefault(key, {}) if isinstance(node, dict) else node[key]
    node[path[-1]] = value
    return data


def _refused(result: Result, *words: str) -> str:
    """Exit 2, no traceback, and each of ``words`` in what the user reads; that text."""
    text = result.stdout + result.stderr
    assert result.exit_code == 2, text
    assert isinstance(result.exception, SystemExit), result.exception
    assert "Traceback" not in text
    for w in words:
        assert w in text, (w, text)
    return text


# --- 1. names used in paths ---------------------------------------------------------------------


@pytest.mark.parametrize("name", ["../ESCAPED", "/tmp/abs", "a/b", "..", ".hidden", "a b", ""])
def test_recipe_name_that_is_no_safe_file_name_is_refused(tmp_path: Path, name: str) -> None:
    path = _recipe(tmp_path, _with(TOUCH, ("name",), name))
    _refused(_cli("validate", path), "name", "safe file name" if name else "")


def test_run_with_an_escaping_name_writes_nothing_outside_its_log_dir(tmp_path: Path) -> None:
    path = _recipe(tmp_path, _with(TOUCH, ("name",), "../ESCAPED"))
    _refused(_cli("run", path, "--switch", "oracle", "--log-dir", tmp_path / "L" / "d"), "safe file name")
    assert not (tmp_path / "L" / "ESCAPED").exists() and not list(tmp_path.rglob("*.mcap"))


def test_campaign_name_override_that_escapes_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "X"
    args = ("campaign", "--variants", "touch", "--methods", "oracle", "--trials", "1", "--out", out)
    _refused(_cli(*args, "--set", "name=../../ESC2"), "name", "safe file name")
    assert not list(tmp_path.rglob("*.mcap")) and not (tmp_path / "ESC2").exists()


def test_training_position_names_are_file_names(tmp_path: Path) -> None:
    bad = _with(TOUCH, ("positions", "training", "../T9"), [0.42, 0.08, 0.04, 0.955, -0.297, -0.003])
    _refused(_cli("validate", _recipe(tmp_path, bad)), "positions.training", "'../T9'", "safe file name")


def test_inside_refuses_a_path_that_climbs_out_or_follows_a_link_out(tmp_path: Path) -> None:
    folder = tmp_path / "out"
    folder.mkdir()
    assert inside(folder, folder / "a" / "b.mcap", "--out") == folder / "a" / "b.mcap"
    with pytest.raises(BlendctlError, match="outside"):
        inside(folder, folder / ".." / "x.mcap", "--out")
    (folder / "link").symlink_to(tmp_path)
    with pytest.raises(BlendctlError, match="outside"):
        inside(folder, folder / "link" / "x.mcap", "--out")


# --- 2. runs that never end, 3. impossible setups -------------------------------------------------

_PUSH = {"kind": "push", "during": "establish_contact", "after_s": [0.1, 0.2], "duration_s": [0.1, 0.2]}
_SHIFT = {"kind": "fixture_shift", "during": "establish_contact", "after_s": [0.1, 0.2]}
_A = TOUCH["positions"]["A"]

BOUNDS = [
    ("dt_1e-9", ("simulation", "dt_s"), 1.0e-9, "simulation.dt_s", "at least 0.0005"),
    ("dt_1", ("simulation", "dt_s"), 1.0, "simulation.dt_s", "at most 0.002"),
    ("timeout_1e12", ("bos", 1, "timeout_s"), 1.0e12, "bos.1.timeout_s", "at most 120"),
    ("post_roll_1e9", ("simulation", "post_roll_s"), 1.0e9, "simulation.post_roll_s", "at most 5"),
    ("move_1e9", ("bos", 0, "duration_s"), 1.0e9, "bos.0.duration_s", "at most 120"),
    ("pos_2m", ("positions", "A"), [2.0, 0.0, 0.1, *_A[3:]], "positions.A", "beyond its 0.855 m reach"),
    ("fixture_below_table", ("positions", "B"), [0.4, 0.0, -0.5, *_A[3:]], "positions.B", "below the table"),
    ("over_the_base", ("positions", "A"), [0.05, 0.0, 0.1, *_A[3:]], "positions.A", "own base"),
    (
        "training_far",
        ("positions", "training", "T1"),
        [0.0, 1.5, 0.1, *_A[3:]],
        "positions.training.T1",
        "reach",
    ),
    (
        "push_1e6_n",
        ("simulation", "disturbances"),
        [{**_PUSH, "force_n": [1.0e6, 1.0e6]}],
        "simulation.disturbances.0.force_n",
        "within [0, 60]",
    ),
    (
        "push_100_s",
        ("simulation", "disturbances"),
        [{**_PUSH, "force_n": [10.0, 20.0], "duration_s": [100.0, 100.0]}],
        "simulation.disturbances.0.duration_s",
        "within [0, 2]",
    ),
    (
        "elevation_100_rad",
        ("simulation", "disturbances"),
        [{**_PUSH, "force_n": [10.0, 20.0], "elevation_rad": [-100.0, 100.0]}],
        "simulation.disturbances.0.elevation_rad",
        "within [-1.5708, 1.5708]",
    ),
    (
        "shift_10_m",
        ("simulation", "disturbances"),
        [{**_SHIFT, "distance_m": [10.0, 10.0]}],
        "simulation.disturbances.0.distance_m",
        "within [0, 0.02]",
    ),
    (
        "shift_direction_100_rad",
        ("simulation", "disturbances"),
        [{**_SHIFT, "distance_m": [0.001, 0.002], "direction_rad": [-100.0, 100.0]}],
        "simulation.disturbances.0.direction_rad",
        "within [-6.28319, 6.28319]",
    ),
    (
        "shift_after_1e9_s",
        ("simulation", "disturbances"),
        [{**_SHIFT, "distance_m": [0.001, 0.002], "after_s": [0.0, 1.0e9]}],
        "simulation.disturbances.0.after_s",
        "within [0, 120]",
    ),
    (
        "offset_1_m",
        ("simulation", "randomisation", "fixture_offset_m"),
        1.0,
        "fixture_offset_m",
        "at most 0.02",
    ),
    ("max_tries_1e6", ("bos", 3, "recover", "max_tries"), 1000000, "bos.3.recover.max_tries", "at most 10"),
]


@pytest.mark.parametrize(
    ("path", "value", "field", "words"), [b[1:] for b in BOUNDS], ids=[b[0] for b in BOUNDS]
)
def test_physical_bounds_are_checked_at_validation(
    tmp_path: Path, path: tuple[str | int, ...], value: object, field: str, words: str
) -> None:
    base = USB if path[:2] == ("bos", 3) else TOUCH
    text = _refused(_cli("validate", _recipe(tmp_path, _with(base, path, value))), field, words)
    assert "ok " not in text


def test_a_run_that_could_last_past_the_wall_is_refused(tmp_path: Path) -> None:
    """Every BO within its bound, but the sum past MAX_RUN_S: a run must end."""
    data = copy.deepcopy(TOUCH)
    data["bos"] = [dict(copy.deepcopy(TOUCH["bos"][0]), name=f"m{i}", timeout_s=110.0) for i in range(6)]
    _refused(_cli("validate", _recipe(tmp_path, data)), "bos", "600 s (MAX_RUN_S)")


def test_each_bound_has_its_reason_in_the_field_description() -> None:
    from blendctl.recipe import BO, FixtureShift, Positions, Push, Recipe, Simulation

    fields = {
        Simulation: ("dt_s", "post_roll_s"),
        Push: ("force_n", "duration_s", "elevation_rad", "direction_rad", "after_s"),
        FixtureShift: ("distance_m", "direction_rad", "after_s", "duration_s"),
        Recipe: ("name", "bos"),
        Positions: ("A", "B", "training"),
    }
    for model, names in fields.items():
        for name in names:
            desc = (model.model_fields[name].description or "").lower()
            assert any(w.lower() in desc for w in ("at most", "within", "SAFE_NAME", "1-32", "workspace")), (
                name,
                desc,
            )
    for member in get_args(get_args(BO)[0]):
        assert "at most 120 s" in (member.model_fields["timeout_s"].description or "").lower()


def test_every_shipped_recipe_and_scenario_still_validates() -> None:
    from blendctl.experiments.scenarios import SCENARIOS

    for path in sorted(recipes_dir().glob("*.yaml")):
        text = path.read_text(encoding="utf-8")
        recipe = parse_recipe(text, str(path))  # A, B and the training positions among its fields
        if not any(bo.kind in ("find_socket", "find_hole", "find_screw") for bo in recipe.bos):
            continue  # touch: the scenarios disturb search and push-in BOs it does not have
        for overrides in SCENARIOS.values():
            apply_overrides(text, list(overrides), path.name)


def test_position_out_of_the_tools_reach_is_refused_before_the_first_step(tmp_path: Path) -> None:
    """Inside the cheap bound of the schema (0.2 m from the axis), but the kinematics with the
    tool cannot get there pointing down: exit 2 naming the position, no log."""
    path = _recipe(tmp_path, _with(TOUCH, ("positions", "A"), [0.2, 0.0, 0.05, *_A[3:]]), "near.yaml")
    assert _cli("validate", path).exit_code == 0
    log_dir = tmp_path / "logs"
    text = _refused(
        _cli("run", path, "--switch", "oracle", "--log-dir", log_dir), "position A", "cannot reach"
    )
    assert "positions.A" in text and not list(log_dir.rglob("*.mcap"))


def test_the_run_has_a_wall_on_simulated_time_and_log_size() -> None:
    from blendctl.executor import LOG_ALLOWANCE_BYTES, _Trial

    recipe = parse_recipe(TOUCH_TEXT)
    trial = _Trial.build(recipe, "A", "oracle", 1, None, None)
    wall_s = recipe.longest_run_s() + recipe.simulation.post_roll_s
    assert trial.n_steps == math.ceil(wall_s / recipe.simulation.dt_s) + 1
    assert LOG_ALLOWANCE_BYTES < trial.max_log_bytes < LOG_ALLOWANCE_BYTES + 8 * trial.n_steps * 1000


def test_the_walls_end_a_run_with_a_clear_reason_in_a_valid_log(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Each wall met on purpose (made tiny): the run ends with its reason, the log closes and reads."""
    from blendctl import executor
    from blendctl.recipe import Recipe
    from blendctl.runlog import read_run

    recipe = parse_recipe(TOUCH_TEXT)
    with monkeypatch.context() as patch:  # simulated time: 0.2 s of BOs and the post-roll
        patch.setattr(Recipe, "longest_run_s", lambda self: 0.2)
        result = executor.run_trial(recipe, TOUCH_TEXT, "A", "oracle", 1, tmp_path / "time.mcap")
    assert (result.reason, result.success) == ("bo_timeout", False)
    assert "wall of 701 steps" in result.detail
    log = read_run(tmp_path / "time.mcap")
    assert log.outcome is not None and log.outcome["reason"] == "bo_timeout" and log.n_steps == 701
    with monkeypatch.context() as patch:  # log size: nothing allowed beyond the rows
        patch.setattr(executor, "LOG_ALLOWANCE_BYTES", -(10**9))
        result = executor.run_trial(recipe, TOUCH_TEXT, "A", "oracle", 1, tmp_path / "size.mcap")
    assert (result.reason, result.success) == ("log_limit", False) and "bytes" in result.detail
    assert read_run(tmp_path / "size.mcap").outcome["reason"] == "log_limit"  # type: ignore[index]


# --- 4. --set within limits, and every file blendctl reads -------------------------------------------

_BOMB = (
    "["
    + ",".join(
        ["&a0 [x,x,x,x,x,x,x,x,x,x]"]
        + [f"&a{i} [" + ",".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 8)]
    )
    + "]"
)

OVERRIDES = [
    ("nested_40", "description=" + "[" * 40 + "]" * 40, "nested too deeply"),
    ("nested_5000", "description=" + "[" * 5000 + "]" * 5000, "nested too deeply"),
    ("alias_bomb", "description=" + _BOMB, "more than 100000 values"),
    ("too_long", "description=" + "x" * 70000, "too long for an override"),
    ("key_41_deep", "a." * 40 + "b=1", "41 dotted parts"),
    ("huge_index", "bos.99999999999999999999.timeout_s=1", "is a list"),
    ("control_char", "name=\x1b[31mred", "not YAML"),
]


@pytest.mark.parametrize(("item", "words"), [o[1:] for o in OVERRIDES], ids=[o[0] for o in OVERRIDES])
def test_bad_overrides_exit_2_through_the_campaign(tmp_path: Path, item: str, words: str) -> None:
    args = (
        "campaign",
        "--variants",
        "touch",
        "--methods",
        "oracle",
        "--trials",
        "1",
        "--out",
        tmp_path / "c",
    )
    text = _refused(_cli(*args, "--set", item), words)
    assert len(text) < 3000, "a message must not repeat a huge override"
    assert "\x1b" not in text


def test_json_files_are_read_within_size_and_depth(tmp_path: Path) -> None:
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100000 + "]" * 100000)
    with pytest.raises(ValueError, match="nested too deeply"):
        read_json(deep)
    big = tmp_path / "big.json"
    big.write_bytes(b" " * 2048 + b"{}")
    with pytest.raises(OSError, match="larger than"):
        read_json(big, max_bytes=1024)
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    with pytest.raises(OSError, match="not a regular file"):
        read_json(fifo)  # and does not block


# --- 5. campaign.json, 6. (resume: test_campaign.py), 7. models checked first ------------------------

CAMPAIGN_FILES = [
    ("missing_created", lambda d: d.pop("created"), "created"),
    ("invocations_5", lambda d: d.update(invocations=5), "invocations"),
    ("spec_trials_text", lambda d: d["spec"].update(trials="ten"), "spec.trials"),
    ("not_an_object", lambda d: d.clear() or d.update(id=None), "id"),
]


def _campaign_args(out: Path) -> tuple[str | Path, ...]:
    return (
        "campaign",
        "--variants",
        "touch",
        "--positions",
        "A",
        "--methods",
        "oracle",
        "--trials",
        "1",
        "--out",
        out,
    )


@pytest.mark.parametrize(("edit", "key"), [c[1:] for c in CAMPAIGN_FILES], ids=[c[0] for c in CAMPAIGN_FILES])
def test_malformed_campaign_file_is_exit_2_naming_the_key(tmp_path: Path, edit: Any, key: str) -> None:
    out = tmp_path / "c"
    out.mkdir()
    spec = {"variants": ["touch"], "positions": ["A"], "methods": ["oracle"], "trials": 1, "seed_start": 1}
    data: dict[str, Any] = {
        "id": "abc",
        "created": "2026-12-23T00:00:00+00:00",
        "spec": {**spec, "overrides": [], "models_dir": None},
        "code_version": "x",
        "invocations": [],
    }
    edit(data)
    (out / "campaign.json").write_text(json.dumps(data))
    _refused(_cli(*_campaign_args(out)), "campaign.json", key, "not a blendctl campaign file")
    assert not (out / "runs").exists()


@pytest.mark.parametrize("content", ["{not json", "[" * 100000 + "]" * 100000], ids=["not_json", "deep"])
def test_unreadable_campaign_file_is_exit_2(tmp_path: Path, content: str) -> None:
    out = tmp_path / "c"
    out.mkdir()
    (out / "campaign.json").write_text(content)
    _refused(_cli(*_campaign_args(out)), "campaign.json", "not a readable campaign file")


def _models_copy(tmp_path: Path) -> Path:
    folder = tmp_path / "models"
    shutil.copytree(models_dir(), folder)
    return folder


def test_campaign_with_a_corrupt_model_exits_2_before_any_run(tmp_path: Path) -> None:
    models = _models_copy(tmp_path)
    weights = models / "establish_contact.safetensors"
    weights.write_bytes(weights.read_bytes()[:1000])
    out = tmp_path / "c"
    args = ("campaign", "--variants", "touch", "--methods", "learned", "--trials", "1", "--out", out)
    _refused(_cli(*args, "--models", models), "establish_contact.safetensors", "truncated or corrupt")
    assert not out.exists()


def test_model_files_have_a_size_check(tmp_path: Path) -> None:
    models = _models_copy(tmp_path)
    sidecar = models / "establish_contact.json"
    sidecar.write_bytes(sidecar.read_bytes() + b" " * (2 << 20))
    _refused(
        _cli("run", "touch", "--models", models, "--log-dir", tmp_path / "L"),
        "establish_contact.json",
        "larger than",
    )


def test_models_option_naming_a_file_says_so(tmp_path: Path) -> None:
    file = tmp_path / "establish_contact.safetensors"
    shutil.copy(models_dir() / "establish_contact.safetensors", file)
    text = _refused(
        _cli("run", "touch", "--models", file, "--log-dir", tmp_path / "L"), "is a file, not a folder"
    )
    assert "no trained model" not in text
    out = tmp_path / "c"
    args = ("campaign", "--variants", "touch", "--methods", "learned", "--trials", "1", "--out", out)
    _refused(_cli(*args, "--models", file), "is a file, not a folder")


# --- 8. messages ---------------------------------------------------------------------------------------


def test_when_with_a_wrong_entry_says_only_that(tmp_path: Path) -> None:
    path = _recipe(tmp_path, _with(USB, ("bos", 3, "recover", "when"), ["nonsense"]))
    text = _refused(_cli("validate", path), "bos.3.recover.when.0", "got 'nonsense'")
    assert "at least 1" not in text
    empty = _recipe(tmp_path, _with(USB, ("bos", 3, "recover", "when"), []), "empty.yaml")
    _refused(_cli("validate", empty), "bos.3.recover.when", "at least 1 entry, got 0")  # still said when true


def test_unknown_disturbance_kind_names_a_disturbance(tmp_path: Path) -> None:
    path = _recipe(tmp_path, _with(TOUCH, ("simulation", "disturbances"), [{"kind": "earthquake"}]))
    text = _refused(_cli("validate", path), "unknown disturbance kind 'earthquake'", "fixture_shift, push")
    assert "unknown 0 kind" not in text


def _truncated_log(path: Path) -> Path:
    rows = np.random.default_rng(0).standard_normal((6000, 100)).astype(np.float32)
    with RunLogWriter(path, {"process": "touch"}, {"pqm": 32, "rest": 68}) as log:
        for k, row in enumerate(rows):
            log.step((k + 1) * 1e-3, row)
        log.close("success", "done")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


def test_label_and_report_name_the_cli_flag_for_a_truncated_log(tmp_path: Path) -> None:
    folder = tmp_path / "logs"
    folder.mkdir()
    log = _truncated_log(folder / "cut.mcap")
    for args in (("label", log), ("report", folder, "--out", tmp_path / "rep", "--no-plots")):
        text = _refused(_cli(*args), "--allow-truncated")
        assert "allow_truncated=True" not in text


def test_duplicate_bo_labels_are_refused(tmp_path: Path) -> None:
    path = _recipe(tmp_path, _with(TOUCH, ("bos", 1, "name"), "move_to_pose"))
    _refused(_cli("validate", path), "bos.1.name", "also BO 0's")


# --- 9. control characters ------------------------------------------------------------------------------


TEXTS = {"esc": "to\x1b[31mred", "rlo": "to\u202euch", "bel": "a\x07b"}


def test_control_characters_never_reach_the_terminal_raw(tmp_path: Path) -> None:
    """ESC, U+202E and BEL in a recipe's name, description, BO label and in a file's name: the real
    CLI (a subprocess: the bytes a terminal gets) refuses or shows them as escapes, never raw."""
    env = {**os.environ, "COLUMNS": "250"}
    fields = [("name",), ("description",), ("bos", 0, "name")]
    paths = [
        _recipe(tmp_path, _with(TOUCH, field, text), f"{key}{i}.yaml")
        for key, text in TEXTS.items()
        for i, field in enumerate(fields)
    ]
    named = [
        tmp_path / f"file{text}.yaml" for text in TEXTS.values()
    ]  # valid, with the character in the file name
    for path in named:
        path.write_text(TOUCH_TEXT, encoding="utf-8")
    runs = [paths[0], "--switch", "oracle", "--log-dir", tmp_path / "L"]
    for args in (["validate", *paths, *named], ["run", *runs]):
        proc = subprocess.run(
            [sys.executable, "-m", "blendctl.cli", *map(str, args)],
            capture_output=True,
            text=True,
            timeout=120,
            env=env,
        )
        out = proc.stdout + proc.stderr
        assert proc.returncode == 2 and "Traceback" not in out, out
        assert not any(c in out for c in "\x1b\u202e\x07"), out
        assert "\\x1b" in out  # shown as its escape
        if args[0] == "validate":
            assert "\\u202e" in out and "\\x07" in out
            assert f"{len(paths)} of {len(paths) + len(named)} recipes are invalid" in out
    assert printable("ok\n\tline") == "ok\n\tline"


# --- 10. file modes ------------------------------------------------------------------------------------


@pytest.mark.parametrize("umask", [0o022, 0o027, 0o077])
def test_write_atomic_creates_files_with_the_umask(tmp_path: Path, umask: int) -> None:
    before = os.umask(umask)
    try:
        write_atomic(tmp_path / "f.json", "{}")
        write_atomic(tmp_path / "g.bin", b"x", scratch=tmp_path)
    finally:
        os.umask(before)
    for name in ("f.json", "g.bin"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o666 & ~umask
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.json", "g.bin"]  # no temporary left


# --- fuzz: recipe fields and --set values through validate-level code ------------------------------------
# 300 cases in all (200 overrides, 100 field values), about 15 s on two shared cores: the time goes to
# PyYAML's pure-Python composer (line numbers), ~45 ms a recipe. No deadline per case; the budget is
# the example counts. Each case ends in a validated recipe or in a RecipeError the CLI prints.


FUZZ: dict[str, Any] = {
    "deadline": None,
    "derandomize": True,  # the same cases every run: a failure here is reproducible, the time fixed
    "database": None,  # nothing written into the checkout
    "suppress_health_check": [HealthCheck.too_slow],
}


def _leaf_paths(data: object, prefix: tuple[str | int, ...] = ()) -> list[tuple[str | int, ...]]:
    if isinstance(data, dict):
        return [p for k, v in data.items() for p in _leaf_paths(v, (*prefix, k))] or [prefix]
    if isinstance(data, list):
        return [prefix, *(p for i, v in enumerate(data) for p in _leaf_paths(v, (*prefix, i)))]
    return [prefix]


KEYS = [
    *sorted({".".join(map(str, p)) for p in _leaf_paths(TOUCH) if p}),
    "bos.1.recover",
    "simulation.disturbances",
    "simulation.disturbances.0",
    "x.y",
]

_NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.sampled_from([0, -1, 1e-300, 1e300, 0.001, 120.0, 120.0001]),
)
_YAML_TEXT = st.one_of(
    _NUMBERS.map(lambda v: yaml.safe_dump(v).removesuffix("\n...\n").strip()),
    st.text(max_size=40),
    st.sampled_from(
        ["[", "{a: 1", "&a [1, *a]", "*nope", "!!python/object:os.system ls", "[[[[[[]]]]]]", "~"]
    ),
    st.recursive(
        st.one_of(_NUMBERS, st.text(max_size=8), st.booleans(), st.none()),
        lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
        max_leaves=12,
    ).map(lambda v: json.dumps(v, allow_nan=True)),
)


def _validate_level(text: str, overrides: list[str]) -> None:
    """What ``blendctl validate`` / ``--set`` run: a recipe, or a RecipeError the CLI can print."""
    try:
        apply_overrides(text, overrides, "usb.yaml")
    except RecipeError as exc:
        message = _message(exc)
        assert message and not any(c in message for c in "\x1b\u202e")


@settings(max_examples=200, **FUZZ)
@given(key=st.sampled_from(KEYS) | st.text(max_size=30), value=_YAML_TEXT)
@example(key="²", value="0.0")  # found by this test: '²'.isdigit() is true, int('²') raised
@example(key="description", value="[" * 40 + "]" * 40)  # the RecursionError
@example(key="description", value=_BOMB)  # the alias bomb (OverflowError)
def test_fuzz_set_values_end_in_a_recipe_or_a_clear_error(key: str, value: str) -> None:
    _validate_level(TOUCH_TEXT, [f"{key}={value}"])


@settings(max_examples=100, **FUZZ)
@given(
    path=st.sampled_from([p for p in _leaf_paths(TOUCH) if p]),
    value=st.recursive(
        st.one_of(_NUMBERS, st.text(max_size=12), st.booleans(), st.none()),
        lambda inner: st.lists(inner, max_size=7) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
        max_leaves=10,
    ),
)
def test_fuzz_recipe_fields_end_in_a_recipe_or_a_clear_error(
    path: tuple[str | int, ...], value: object
) -> None:
    data = _with(TOUCH, path, value)
    try:
        text = yaml.safe_dump(data, sort_keys=False, allow_unicode=True)
    except yaml.YAMLError:
        return
    _validate_level(text, [])
