"""Every run log says what produced it (issue 15), and ``report`` refuses to pool different models.

Real runs of the cheapest process, ``touch``, cut short: its first BO times out after 0.2 s (the
metadata is written before the loop starts, so a short run's is a whole run's). The learned runs
load copies of the shipped ``establish_contact`` model: one folder as shipped, one whose sidecar
holds the same JSON written with another indent, so that it loads alike and hashes differently.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import platform
import shutil
import sys
from pathlib import Path

import mujoco
import numba
import numpy as np
import pytest
from typer.testing import CliRunner

import blendctl
from blendctl import code_dirty, code_state, code_version, provenance, source_hash
from blendctl import recipe as rc
from blendctl.cli import app
from blendctl.executor import run_trial
from blendctl.experiments.report import ReportError, collect
from blendctl.runlog import read_run
from blendctl.vocabulary import Method

pytestmark = pytest.mark.slow  # every test here runs whole trials (or trains)

MODEL = "establish_contact"
FILES = (f"{MODEL}.safetensors", f"{MODEL}.json")
SHORT = ["bos.0.timeout_s=0.2"]
"""The override that ends a touch run after 0.2 s simulated (a BO timeout)."""
TRIAL_KEYS = ("process", "position", "method", "seed", "code_version", "recipe_yaml", "bo_labels", "dt_s")
"""Entries the metadata had before provenance: they stay."""


@pytest.fixture(scope="module")
def short_touch() -> tuple[rc.Recipe, str]:
    text = (rc.recipes_dir() / "touch.yaml").read_text(encoding="utf-8")
    return rc.apply_overrides(text, SHORT, "touch.yaml")


def _models(folder: Path, reindent: bool) -> Path:
    """A models folder with a copy of the shipped model; ``reindent``: its sidecar rewritten."""
    folder.mkdir()
    for name in FILES:
        shutil.copy(rc.models_dir() / name, folder / name)
    if reindent:
        sidecar = folder / f"{MODEL}.json"
        sidecar.write_text(json.dumps(json.loads(sidecar.read_text(encoding="utf-8")), indent=1))
    return folder


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory, short_touch: tuple[rc.Recipe, str]) -> dict[str, Path]:
    """Logs of three short runs: learned on models ``a`` (seed 1), on models ``b`` (seed 2), oracle;
    each run's models folder is ``models-NAME`` beside its ``runs-NAME``."""
    root = tmp_path_factory.mktemp("provenance")
    recipe, text = short_touch
    logs: dict[str, Path] = {}
    trials = (("a", Method.LEARNED, 1), ("b", Method.LEARNED, 2), ("oracle", Method.ORACLE, 1))
    for name, method, seed in trials:
        models = _models(root / f"models-{name}", reindent=name == "b")
        log = root / f"runs-{name}" / "touch" / f"A-{method}-s{seed}.mcap"
        result = run_trial(recipe, text, "A", method, seed, log, models_dir=models)
        assert result.reason == "bo_timeout", result  # the short run it is meant to be
        logs[name] = log
    return logs


def _models_of(log: Path) -> Path:
    return log.parents[1].with_name(log.parents[1].name.replace("runs-", "models-"))


def test_a_learned_runs_log_says_what_produced_it(runs: dict[str, Path], short_touch) -> None:
    meta = read_run(runs["a"]).metadata
    assert set(provenance.KEYS) | set(TRIAL_KEYS) <= meta.keys()
    assert all(isinstance(v, str) for v in meta.values())
    assert meta["code_version"] == code_version()
    assert meta["code_dirty"] == {None: "unknown", True: "true", False: "false"}[code_dirty()]
    import pinocchio
    import torch

    assert json.loads(meta["versions"]) == {
        "python": platform.python_version(),
        "mujoco": mujoco.__version__,
        "pin": pinocchio.__version__,
        "torch": torch.__version__,
        "numpy": np.__version__,
        "numba": numba.__version__,
    }
    assert meta["platform"] == platform.platform()
    assert json.loads(meta["command_line"]) == [Path(sys.argv[0]).name, *sys.argv[1:]]
    digest = hashlib.sha256(short_touch[1].encode("utf-8")).hexdigest()
    assert meta["recipe_sha256"] == digest == hashlib.sha256(meta["recipe_yaml"].encode()).hexdigest()
    models = json.loads(meta["models"])
    folder = _models_of(runs["a"])
    assert sorted(models) == sorted(FILES)
    for name, entry in models.items():
        assert entry["path"] == str((folder / name).resolve())
        assert entry["sha256"] == hashlib.sha256((folder / name).read_bytes()).hexdigest()


def test_other_methods_record_no_model_and_the_same_keys(runs: dict[str, Path]) -> None:
    learned, oracle = read_run(runs["a"]).metadata, read_run(runs["oracle"]).metadata
    assert oracle.keys() == learned.keys()
    assert json.loads(oracle["models"]) == {}
    # the same sidecar, written another way: the files' own hashes tell the models apart
    b = json.loads(read_run(runs["b"]).metadata["models"])
    a = json.loads(learned["models"])
    assert a[f"{MODEL}.safetensors"]["sha256"] == b[f"{MODEL}.safetensors"]["sha256"]
    assert a[f"{MODEL}.json"]["sha256"] != b[f"{MODEL}.json"]["sha256"]


def test_report_refuses_to_pool_runs_of_different_models(runs: dict[str, Path], tmp_path: Path) -> None:
    same = tmp_path / "same"
    for name in ("a", "oracle"):
        shutil.copytree(runs[name].parent, same / name)
    assert len(collect(same).records) == 2  # one set of models (and runs without any) pool
    mixed = tmp_path / "mixed"
    for name in ("a", "b"):
        shutil.copytree(runs[name].parent, mixed / name)
    with pytest.raises(ReportError, match="different models") as refused:
        collect(mixed)
    for name in ("a", "b"):
        sha = json.loads(read_run(runs[name]).metadata["models"])[f"{MODEL}.json"]["sha256"]
        assert f"{MODEL}.json sha256 {sha[:12]}" in str(refused.value)
    assert f"{MODEL}.safetensors" not in str(refused.value)  # the same weights are not named
    result = CliRunner().invoke(app, ["report", str(mixed), "--out", str(tmp_path / "rep"), "--no-plots"])
    assert result.exit_code == 2, result.output
    assert "different models" in result.stderr and "Traceback" not in result.output
    assert not (tmp_path / "rep").exists()


def test_code_version_without_git_tells_two_builds_apart(tmp_path: Path) -> None:
    """A wheel or pipx install has no git: the version carries a hash of the package's sources."""
    package = Path(blendctl.__file__).parent
    ignore = shutil.ignore_patterns("__pycache__")
    one, two = tmp_path / "one" / "blendctl", tmp_path / "two" / "blendctl"
    shutil.copytree(package, one, ignore=ignore)
    shutil.copytree(package, two, ignore=ignore)
    version, dirty = code_state(one)
    assert (version, dirty) == (f"{blendctl.__version__}+src.{source_hash(one)}", None)
    assert code_state(two) == (version, None)  # the same sources: the same build
    (two / "executor.py").write_text((two / "executor.py").read_text() + "\n# another build\n")
    assert code_state(two)[0] != version
    assert importlib.metadata.version("blendctl") == blendctl.__version__
