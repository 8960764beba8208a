"""A CLI that guides (issue 29): help in workflow order with whole summaries, ``--set`` on run and
validate, stable log names and the next commands, ``--log``, the first-run notice, what ended
each BO in ``inspect`` and ``plot``, the closest process name, one ``error:`` prefix, and
``train`` that leaves the shipped models alone.

In-process (typer's runner) on the shipped recipes; the runs are touch trials cut short by
``--set bos.0.timeout_s=0.2`` (a fraction of a second each), and one whole oracle touch trial
(a few seconds) for the BO ends.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import typer
from matplotlib.figure import Figure
from typer.testing import CliRunner

from blendctl import recipe as rc
from blendctl.cli import COMMAND_ORDER, WorkflowGroup, app
from blendctl.control import kernel_cache
from blendctl.experiments.plot import _mark_events, end_label
from blendctl.runlog import read_run
from blendctl.timeline import bo_timeline
from blendctl.vocabulary import EndCause, EventKind

NARROW = CliRunner(env={"COLUMNS": "80", "NO_COLOR": "1"})
SHORT = ["--switch", "oracle", "--set", "bos.0.timeout_s=0.2"]
"""A touch trial whose first BO times out after 0.2 s: a real run that ends at once (exit 1)."""


def _errors(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if "error:" in line.lower()]


# --- help --------------------------------------------------------------------------------------


def test_help_lists_the_commands_in_workflow_order_with_whole_one_line_summaries() -> None:
    result = NARROW.invoke(app, ["--help"])
    assert result.exit_code == 0, result.output
    listed = result.stdout.split("Commands:\n", 1)[1].splitlines()
    names = [line.split()[0] for line in listed if line.strip()]
    group = typer.main.get_command(app)
    assert isinstance(group, typer.core.TyperGroup)
    assert names == [c for c in COMMAND_ORDER if c in group.commands]  # render: once it is there
    assert len(names) >= 11
    for line in listed:
        name, summary = line.split(maxsplit=1)
        first = (group.commands[name].help or "").strip().splitlines()[0]
        assert summary == first, f"{name}: the summary is cut or is not the docstring's first line"
        assert not summary.endswith("..."), line


def test_the_order_survives_commands_it_does_not_name_and_names_it_lacks() -> None:
    demo = typer.Typer(cls=WorkflowGroup)
    for name in ("zeta", "schema", "alpha", "run"):  # no render, two unknown
        demo.command(name)(lambda: None)
    group = typer.main.get_command(demo)
    assert group.list_commands(typer.Context(group)) == ["run", "schema", "alpha", "zeta"]  # type: ignore[attr-defined]


# --- one error: prefix -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["run", "touch", "--seed", "-1"], "Invalid value for '--seed'"),
        (["nosuchcommand"], "No such command 'nosuchcommand'"),
        (["run", "usv"], "unknown process 'usv'; did you mean 'usb'?"),
        (["validate", "no/such/recipe.yaml"], "no/such/recipe.yaml: invalid recipe"),
    ],
)
def test_every_error_reads_one_lowercase_error_prefix(args: list[str], words: str) -> None:
    result = NARROW.invoke(app, args)
    assert result.exit_code == 2, result.output
    (line,) = _errors(result.stderr)
    assert line == f"error: {words}" or line.startswith(f"error: {words}"), result.stderr
    assert "Error:" not in result.stderr and "error: error:" not in result.stderr
    assert "Traceback" not in result.output


def test_a_mistyped_process_is_offered_the_closest_and_is_not_an_invalid_recipe() -> None:
    result = NARROW.invoke(app, ["run", "peg-tl"])
    assert result.exit_code == 2
    message = " ".join(result.stderr.split())
    assert message.startswith("error: unknown process 'peg-tl'; did you mean 'peg-lt'?")
    assert "invalid recipe" not in message and "usb" in message  # the shipped ones are named
    far = NARROW.invoke(app, ["record", "xyzzy"])  # the same lookup everywhere, nothing close
    assert far.exit_code == 2 and "unknown process 'xyzzy' (shipped:" in " ".join(far.stderr.split())


# --- --set on run and validate -----------------------------------------------------------------


def test_validate_set_applies_overrides_and_names_a_bad_key() -> None:
    touch = str(rc.recipes_dir() / "touch.yaml")
    ok = NARROW.invoke(app, ["validate", touch, "--set", "bos.1.timeout_s=2"])
    assert ok.exit_code == 0, ok.output
    assert "ok" in ok.stdout and "--set bos.1.timeout_s=2" in ok.stdout
    for item, words in (
        ("bos.0.nosuch=1", "bos.0.nosuch: unknown field 'nosuch'"),
        ("bos.9.timeout_s=1", "has 2 items; no item 9"),
        ("bos.1.timeout_s=-3", "bos.1.timeout_s"),
        ("timeout_s", "--set timeout_s"),  # no '='
    ):
        bad = NARROW.invoke(app, ["validate", touch, "--set", item])
        assert bad.exit_code == 2, (item, bad.output)
        assert words in " ".join(bad.stderr.split()), (item, bad.stderr)
        assert bad.stderr.startswith("error: ") and "Traceback" not in bad.output


@pytest.mark.slow
def test_run_set_is_campaigns_code_path_and_is_written_into_the_log(tmp_path: Path) -> None:
    bad = NARROW.invoke(app, ["run", "touch", "--set", "bos.0.nosuch=1", "--log-dir", str(tmp_path / "x")])
    assert bad.exit_code == 2 and "bos.0.nosuch" in bad.stderr
    assert not (tmp_path / "x").exists()  # refused before anything ran
    result = NARROW.invoke(app, ["run", "touch", *SHORT, "--log-dir", str(tmp_path)])
    assert result.exit_code == 1, result.output  # it ran, and the first BO timed out as asked
    run = read_run(tmp_path / "touch" / "A-oracle-s1.mcap")
    text = (rc.recipes_dir() / "touch.yaml").read_text(encoding="utf-8")
    _, effective = rc.apply_overrides(text, ["bos.0.timeout_s=0.2"], "touch.yaml")
    assert run.metadata["recipe_yaml"] == effective  # what campaign --set would have run
    assert json.loads(run.metadata["overrides"]) == ["bos.0.timeout_s=0.2"]
    assert run.outcome is not None and run.outcome["reason"] == "bo_timeout"


# --- log names, next steps, --log -------------------------------------------------------------


@pytest.mark.slow
def test_run_names_its_log_predictably_prints_the_next_commands_and_keeps_an_earlier_log(
    tmp_path: Path,
) -> None:
    args = ["run", "touch", *SHORT, "--log-dir", str(tmp_path)]
    first = NARROW.invoke(app, args)
    log = tmp_path / "touch" / "A-oracle-s1.mcap"
    assert first.exit_code == 1 and log.is_file(), first.output
    lines = [line.strip() for line in first.stdout.splitlines()]
    assert f"log of seed 1: {log}" in lines
    assert f"blendctl inspect {log}" in lines and f"blendctl plot {log}" in lines
    before = log.read_bytes()
    second = NARROW.invoke(app, args)
    assert second.exit_code == 1, second.output
    kept = [p for p in (tmp_path / "touch").iterdir() if p != log]
    assert len(kept) == 1 and re.fullmatch(r"A-oracle-s1\.\d{8}-\d{6}\.mcap", kept[0].name), kept
    assert kept[0].read_bytes() == before  # the earlier run, whole
    assert f"kept the earlier A-oracle-s1.mcap as {kept[0]}" in " ".join(second.stderr.split())
    assert read_run(log).metadata["seed"] == "1" and log.stat().st_mtime >= kept[0].stat().st_mtime


@pytest.mark.slow
def test_log_names_the_file_of_a_single_trial(tmp_path: Path) -> None:
    target = tmp_path / "mine" / "first.mcap"
    result = NARROW.invoke(app, ["run", "touch", *SHORT, "--log", str(target)])
    assert result.exit_code == 1 and target.is_file(), result.output
    assert f"blendctl plot {target}" in result.stdout
    for extra, words in (
        (["--trials", "2"], "--log names one log file; --trials 2 needs --log-dir"),
        (["--log-dir", str(tmp_path)], "give one of them"),
    ):
        refused = NARROW.invoke(app, ["run", "touch", *SHORT, "--log", str(tmp_path / "b.mcap"), *extra])
        assert refused.exit_code == 2 and words in " ".join(refused.stderr.split()), refused.output
    (tmp_path / "folder.mcap").mkdir()
    for bad in ("b.txt", "folder.mcap"):
        refused = NARROW.invoke(app, ["run", "touch", *SHORT, "--log", str(tmp_path / bad)])
        assert refused.exit_code == 2 and "ends in .mcap" in refused.stderr, refused.output
    assert sorted(p.name for p in tmp_path.rglob("*.mcap") if p.is_file()) == ["first.mcap"]


# --- the first-run notice ----------------------------------------------------------------------


@pytest.mark.slow
def test_first_run_notice_while_the_kernels_compile(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    empty = tmp_path / "no-models"
    empty.mkdir()  # learned switching without models: exit 2 right after the kernels' import
    args = ["run", "touch", "--models", str(empty), "--log-dir", str(tmp_path / "logs")]
    monkeypatch.setattr(kernel_cache, "kernels_cached", lambda: False)
    cold = NARROW.invoke(app, args)
    assert cold.exit_code == 2
    assert cold.stderr.startswith("compiling the control kernels (first run only, about 15 s)")
    monkeypatch.undo()
    warm = NARROW.invoke(app, args)
    assert warm.exit_code == 2 and "compiling" not in warm.stderr


def test_kernels_cached_looks_for_numbas_index_of_every_kernel_module(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    assert kernel_cache.kernels_cached()  # this checkout ran its kernels (the tests import them)
    monkeypatch.setattr(kernel_cache, "_cache_dir", lambda source: tmp_path)
    assert not kernel_cache.kernels_cached()  # a fresh install: no index anywhere
    tag = f"py{kernel_cache.sys.version_info.major}{kernel_cache.sys.version_info.minor}"
    stems = [Path(rel).stem for rel in kernel_cache.KERNEL_SOURCES]
    for stem in stems[:-1]:
        (tmp_path / f"{stem}.some_kernel-10.{tag}.nbi").touch()
    assert not kernel_cache.kernels_cached()  # one module still to compile
    (tmp_path / f"{stems[-1]}.other-3.{tag}.nbi").touch()
    assert kernel_cache.kernels_cached()


# --- train leaves the shipped models alone -----------------------------------------------------


def test_train_writes_models_trained_by_default_and_the_shipped_models_only_when_asked(
    tmp_path: Path,
) -> None:
    out = {p.name: p for p in typer.main.get_command(app).commands["train"].params}  # type: ignore[attr-defined]
    assert out["out_dir"].default == Path("models-trained")
    shipped = {p.name: p.stat().st_mtime_ns for p in rc.models_dir().iterdir()}
    refused = NARROW.invoke(app, ["train", "--logs", str(tmp_path), "--out", str(rc.models_dir())])
    assert refused.exit_code == 2
    assert "--overwrite-shipped" in refused.stderr and refused.stderr.startswith("error: ")
    asked = NARROW.invoke(
        app, ["train", "--logs", str(tmp_path), "--out", str(rc.models_dir()), "--overwrite-shipped"]
    )
    assert asked.exit_code == 2 and "--overwrite-shipped" not in asked.stderr  # past the check: no logs
    assert {p.name: p.stat().st_mtime_ns for p in rc.models_dir().iterdir()} == shipped


# --- what ended each BO: inspect and plot ------------------------------------------------------


@pytest.fixture(scope="module")
def oracle_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A whole oracle touch trial: move-to-pose reaches its pose, the truth ends establish_contact."""
    folder = tmp_path_factory.mktemp("oracle")
    result = NARROW.invoke(app, ["run", "touch", "--switch", "oracle", "--log-dir", str(folder)])
    assert result.exit_code == 0, result.output
    return folder / "touch" / "A-oracle-s1.mcap"


@pytest.mark.slow
def test_inspect_names_each_events_bo_and_what_ended_it(oracle_log: Path) -> None:
    result = NARROW.invoke(app, ["inspect", "--json", str(oracle_log)])
    assert result.exit_code == 0, result.output
    events = json.loads(result.stdout)["events"]
    ends = [(e["bo"], e["cause"]) for e in events if e["kind"] == EventKind.BO_END]
    assert ends == [("move_to_pose", EndCause.POSE_REACHED), ("establish_contact", EndCause.TRUE_END)]
    assert all(e["bo"] for e in events)  # every event of this run names its BO (or the hold)
    table = NARROW.invoke(app, ["inspect", str(oracle_log)])
    rows = [" ".join(line.replace("│", " ").split()) for line in table.stdout.splitlines()]
    assert any(r.endswith("bo_end move_to_pose pose_reached") for r in rows), table.stdout
    assert any(r.endswith("bo_end establish_contact true_end") for r in rows), table.stdout


@pytest.mark.slow
def test_plot_labels_each_bo_end_by_its_cause(oracle_log: Path) -> None:
    run = read_run(oracle_log)
    labels = [h.get_label() for h in _mark_events([Figure().add_subplot()], run, bo_timeline(run))]
    assert "BO end: pose reached" in labels and "BO end: true end (oracle)" in labels
    assert not any("detector" in str(label) for label in labels)  # move-to-pose has no detector
    assert end_label(EndCause.DETECTOR) == "BO end: detector fire"
    assert end_label(None) == "BO end (cause not logged)"  # a log written before bo_end said
