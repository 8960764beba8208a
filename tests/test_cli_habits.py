"""CLI habits (issue 15): no silent oracle fallback, ``--version``, help texts and tables that
survive rich and 80 columns, ``inspect --json``, versioned JSON lines, ``file:line`` errors.

In-process (typer's runner), on real files: the shipped recipes and model sidecars, and logs of
``touch`` runs cut short (the first BO times out after 0.2 s), so that the whole file costs
seconds.
"""

from __future__ import annotations

import io
import json
import re
import shutil
from pathlib import Path

import pytest
import typer
from rich.console import Console
from typer.core import TyperGroup
from typer.testing import CliRunner

from blendctl import code_version
from blendctl import recipe as rc
from blendctl.cli import JSON_SCHEMA_VERSION, app, train_tables
from blendctl.runlog import read_run

WIDTH = 80
NARROW = CliRunner(env={"COLUMNS": str(WIDTH), "NO_COLOR": "1"})
BRACKETED = re.compile(r"\[[^\[\]]*\]|<[^<>]*>")
"""A bracketed word of a help text: ``[s]``, ``[default: 140]``, ``<log>``."""


@pytest.fixture(scope="module")
def short_recipe(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """touch.yaml whose first BO times out after 0.2 s: a real run that ends at once (exit 1)."""
    text = (rc.recipes_dir() / "touch.yaml").read_text(encoding="utf-8")
    _, effective = rc.apply_overrides(text, ["bos.0.timeout_s=0.2"], "touch.yaml")
    path = tmp_path_factory.mktemp("recipe") / "touch-short.yaml"
    path.write_text(effective, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def json_lines(short_recipe: Path, tmp_path_factory: pytest.TempPathFactory) -> list[dict[str, object]]:
    """``run --json`` of two oracle trials."""
    logs = tmp_path_factory.mktemp("json")
    args = ["run", str(short_recipe), "--switch", "oracle", "--trials", "2", "--log-dir", str(logs)]
    result = NARROW.invoke(app, [*args, "--json"])
    assert result.exit_code == 1, result.output  # ran, and the trials failed as meant
    return [json.loads(line) for line in result.stdout.splitlines()]


def _partial_models(folder: Path) -> Path:
    """A models folder with only establish_contact (usb needs find_socket and plug too)."""
    folder.mkdir()
    for name in ("establish_contact.safetensors", "establish_contact.json"):
        shutil.copy(rc.models_dir() / name, folder / name)
    return folder


def test_models_without_the_needed_models_is_exit_2_naming_them(tmp_path: Path) -> None:
    models = _partial_models(tmp_path / "models")
    logs = tmp_path / "logs"
    result = NARROW.invoke(app, ["run", "usb", "--models", str(models), "--log-dir", str(logs)])
    assert result.exit_code == 2, result.output
    message = " ".join(result.stderr.split())
    assert f"no trained model find_socket, plug in {models}" in message
    assert "--switch oracle" in message and "Traceback" not in result.output
    assert not logs.exists()  # refused before anything ran
    for switch in ([], ["--switch", "learned"]):  # learned, by default or by name
        args = ["run", "touch", *switch, "--models", str(tmp_path), "--log-dir", str(logs)]
        result = NARROW.invoke(app, args)
        assert result.exit_code == 2 and "no trained model establish_contact" in result.stderr
    out = tmp_path / "campaign"
    result = NARROW.invoke(app, ["campaign", "--variants", "usb", "--models", str(models), "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert "no trained model find_socket, plug" in " ".join(result.stderr.split())
    assert not out.exists()


def test_no_shipped_models_is_exit_2_and_oracle_runs_only_when_asked_for(
    short_recipe: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    empty = tmp_path / "no-models"
    empty.mkdir()
    monkeypatch.setattr("blendctl.recipe.models_dir", lambda: empty)
    logs = tmp_path / "logs"
    result = NARROW.invoke(app, ["run", str(short_recipe), "--log-dir", str(logs)])
    assert result.exit_code == 2, result.output
    assert "no trained model establish_contact" in result.stderr and "(the shipped models)" in result.stderr
    assert not logs.exists()
    result = NARROW.invoke(app, ["run", str(short_recipe), "--switch", "oracle", "--log-dir", str(logs)])
    assert result.exit_code == 1, result.output  # it ran (and timed out, as meant)
    (log,) = logs.glob("touch/*.mcap")
    assert read_run(log).metadata["method"] == "oracle"


def test_version_and_completion() -> None:
    result = NARROW.invoke(app, ["--version"])
    assert result.exit_code == 0 and result.stdout == f"blendctl {code_version()}\n"
    assert re.fullmatch(r"\d+\.\d+\.\d+\+\S+", code_version())  # a commit or a source hash
    help_text = NARROW.invoke(app, ["--help"]).stdout
    assert "--install-completion" in help_text and "--show-completion" in help_text


def _commands() -> dict[str, typer.main.TyperCommand]:
    group = typer.main.get_command(app)
    assert isinstance(group, TyperGroup)
    return dict(group.commands)


@pytest.mark.parametrize("name", ["", *_commands()])
def test_help_keeps_every_bracketed_word_at_80_columns(name: str) -> None:
    """``--help`` prints what the source says: rich markup would swallow ``[s]`` (and strike out
    the rest); every line fits 80 columns."""
    command = _commands()[name] if name else typer.main.get_command(app)
    result = NARROW.invoke(app, [name, "--help"] if name else ["--help"])
    assert result.exit_code == 0, result.output
    shown = " ".join(result.stdout.split())
    sources = [command.help or ""] + [getattr(p, "help", None) or "" for p in command.params]
    words = [w for text in sources for w in BRACKETED.findall(text)]
    for word in words:
        assert " ".join(word.split()) in shown, f"{name} --help lost {word!r}"
    assert all(len(line) <= WIDTH for line in result.stdout.splitlines()), result.stdout
    if name == "train":
        assert "[s]" in words  # the case that rich used to swallow


def _cells_intact(text: str, words: list[str]) -> None:
    """No cell of the tables in ``text`` is cut, each of ``words`` is whole, the tables fit 80 columns."""
    assert "…" not in text, text
    flat = " ".join(text.replace("│", " ").replace("┃", " ").split())
    for word in words:
        assert word in flat, f"{word!r} cut in\n{text}"
    rows = [line for line in text.splitlines() if set(line) & set("│┃━─")]
    assert rows and all(len(line) <= WIDTH for line in rows), text


def test_run_table_keeps_headers_and_log_paths_whole(short_recipe: Path, tmp_path: Path) -> None:
    logs = tmp_path / "a-log-folder-with-a-name-long-enough-to-have-been-cut-by-the-table"
    result = NARROW.invoke(
        app, ["run", str(short_recipe), "--switch", "oracle", "--trials", "2", "--log-dir", str(logs)]
    )
    assert result.exit_code == 1, result.output
    paths = sorted(str(p) for p in logs.glob("touch/*.mcap"))
    assert len(paths) == 2
    _cells_intact(result.stdout, ["seed", "outcome", "reason", "duration [s]", "tank min [J]", "bo_timeout"])
    lines = result.stdout.splitlines()
    for path in paths:  # each on one line of its own, whole
        assert any(line.endswith(f": {path}") for line in lines), result.stdout


def test_train_and_recipes_tables_fit_80_columns() -> None:
    sidecars = [json.loads(p.read_text(encoding="utf-8")) for p in sorted(rc.models_dir().glob("*.json"))]
    assert len(sidecars) == 6  # the shipped Table II models
    console = Console(width=WIDTH, record=True, file=io.StringIO())
    for table in train_tables(sidecars, 0, rc.models_dir()):
        console.print(table)
    headers = ["model", "runs", "positions", "epoch (of)", "held-out loss", "time [s]", "fired", "early"]
    headers += ["missed", "Δt median [ms]", "Δt p95 [ms]"]
    _cells_intact(console.export_text(), headers + [s["model"] for s in sidecars])
    result = NARROW.invoke(app, ["recipes"])
    assert result.exit_code == 0, result.output
    shipped = [rc.load_recipe(p) for p in sorted(rc.recipes_dir().glob("*.yaml"))]
    words = [w for r in shipped for w in (r.name, r.tool, r.fixture, *(bo.label for bo in r.bos))]
    _cells_intact(result.stdout, words)


def test_json_lines_carry_schema_and_code_version(json_lines: list[dict[str, object]]) -> None:
    assert [line["seed"] for line in json_lines] == [1, 2]
    for line in json_lines:
        assert list(line)[:2] == ["schema_version", "code_version"]
        assert line["schema_version"] == JSON_SCHEMA_VERSION and line["code_version"] == code_version()
        assert line["reason"] == "bo_timeout" and Path(str(line["log"])).is_file()


def test_inspect_json_and_a_truncated_log(json_lines: list[dict[str, object]], tmp_path: Path) -> None:
    log = Path(str(json_lines[0]["log"]))
    result = NARROW.invoke(app, ["inspect", "--json", str(log)])
    assert result.exit_code == 0, result.output
    (line,) = result.stdout.splitlines()
    summary, run = json.loads(line), read_run(log)
    assert summary["schema_version"] == JSON_SCHEMA_VERSION and summary["code_version"] == code_version()
    assert summary["metadata"] == run.metadata
    assert summary["n_steps"] == run.n_steps
    assert (summary["outcome"], summary["reason"]) == ("failure", "bo_timeout")
    assert summary["truncated"] is False
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(log.read_bytes()[:-200])  # the end of the file lost: a killed run
    result = NARROW.invoke(app, ["inspect", str(cut)])
    assert result.exit_code == 2, result.output
    assert "--allow-truncated" in result.stderr and "allow_truncated=True" not in result.stderr
    result = NARROW.invoke(app, ["inspect", "--allow-truncated", "--json", str(cut)])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["truncated"] is True


def test_a_recipe_problem_reads_file_line_message(tmp_path: Path) -> None:
    text = (rc.recipes_dir() / "touch.yaml").read_text(encoding="utf-8")
    lines = text.splitlines()
    n = next(i for i, line in enumerate(lines) if line.strip().startswith("timeout_s:"))
    lines[n] = lines[n].split(":")[0] + ": -1.0"
    path = tmp_path / "bad.yaml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    result = NARROW.invoke(app, ["run", str(path), "--log-dir", str(tmp_path / "logs")])
    assert result.exit_code == 2, result.output
    where = rf"^{re.escape(str(path))}:{n + 1}: bos\.0\.timeout_s: "  # file:line: field: message
    assert re.search(where, result.stderr, re.MULTILINE), result.stderr
