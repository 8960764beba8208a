"""The shipped recipes and models travel with the package (issue 7).

``recipes/`` and ``models/`` stay at the repository top level; pyproject's package-dir maps them
into the wheel as ``blendctl/recipes`` and ``blendctl/models``. The end-to-end check builds a wheel
from a copy of the working tree (offline: ``--no-build-isolation --no-index``), installs it without
dependencies into a fresh venv that sees this environment's site-packages through a ``.pth`` path
line (paths only, so this checkout's editable finder is never installed there), and runs the
installed ``blendctl`` from a folder outside the repository. About 10 s.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tarfile
import tomllib
import zipfile
from dataclasses import dataclass
from pathlib import Path

import pytest
from typer.testing import CliRunner

from blendctl.cli import app
from blendctl.errors import BlendctlError
from blendctl.recipe import resolve_process

REPO = Path(__file__).resolve().parents[1]
SIX = {"usb", "peg-lt", "peg-ht", "screw-small", "screw-big", "touch"}
DATA_PACKAGES = {"blendctl.recipes": "recipes", "blendctl.models": "models"}
BUILD_INPUTS = ("pyproject.toml", "README.md", "blendctl", "recipes", "models")
"""What the build reads: copied, so that no build/ or egg-info lands in the shared checkout."""


def _setuptools_table() -> dict[str, object]:
    with (REPO / "pyproject.toml").open("rb") as f:
        table: dict[str, object] = tomllib.load(f)["tool"]["setuptools"]
    return table


def _code_packages(root: Path) -> set[str]:
    """Dotted names of every folder under ``root/blendctl`` with an ``__init__.py``."""
    return {
        ".".join(init.parent.relative_to(root).parts)
        for init in (root / "blendctl").rglob("__init__.py")
        if "__pycache__" not in init.parts
    }


def test_every_code_package_is_listed() -> None:
    """pyproject lists packages (discovery cannot map the data folders): a new one must be added."""
    listed = set(_setuptools_table()["packages"])  # type: ignore[call-overload]
    missing = _code_packages(REPO) - listed
    assert not missing, f"add {sorted(missing)} to [tool.setuptools] packages in pyproject.toml"
    stale = listed - _code_packages(REPO) - DATA_PACKAGES.keys()
    assert not stale, f"{sorted(stale)} listed in pyproject.toml but not a package under blendctl/"
    assert _setuptools_table()["package-dir"] == DATA_PACKAGES
    assert DATA_PACKAGES.keys() <= listed


def test_recipes_command_without_recipes_warns(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """An install without its recipes says so and exits 2 instead of printing an empty table."""
    empty = tmp_path / "recipes"
    empty.mkdir()
    monkeypatch.setattr("blendctl.recipe.recipes_dir", lambda: empty)
    result = CliRunner(env={"COLUMNS": "300"}).invoke(app, ["recipes"])
    assert result.exit_code == 2, result.output
    assert result.stdout == ""
    assert f"no shipped recipes: {empty} holds no *.yaml file" in result.stderr
    monkeypatch.setattr("blendctl.recipe.recipes_dir", lambda: tmp_path / "absent")
    result = CliRunner(env={"COLUMNS": "300"}).invoke(app, ["recipes"])
    assert result.exit_code == 2, result.output
    assert f"{tmp_path / 'absent'} does not exist" in result.stderr


def test_unknown_process_without_recipes_names_the_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr("blendctl.recipe.overrides.recipes_dir", lambda: tmp_path)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(BlendctlError, match=f"no recipe is shipped: {tmp_path} holds no"):
        resolve_process("usb")


def _copy_build_inputs(dest: Path) -> Path:
    dest.mkdir()
    for name in BUILD_INPUTS:
        src = REPO / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(src, dest / name)
    return dest


def _run(*args: str | Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env.update(PIP_DISABLE_PIP_VERSION_CHECK="1", PIP_NO_INPUT="1", COLUMNS="300", PYTHONIOENCODING="utf-8")
    return subprocess.run(
        [str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True, timeout=180, check=False
    )


@dataclass(frozen=True)
class Installed:
    """A wheel built from the working tree, installed without dependencies in a fresh venv."""

    source: Path
    """Copy of the build inputs the wheel was built from."""
    wheel: Path
    venv: Path
    elsewhere: Path
    """An empty folder outside the repository, the cwd of every command."""

    def bin(self, name: str) -> Path:
        return self.venv / "bin" / name


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Installed:
    pytest.importorskip("setuptools", reason="building the wheel offline needs setuptools here")
    pytest.importorskip("pip", reason="building and installing the wheel needs pip here")
    if os.name != "posix":
        pytest.skip("the venv layout (bin/) checked here is POSIX")
    tmp = tmp_path_factory.mktemp("packaging")
    source = _copy_build_inputs(tmp / "source")
    elsewhere = tmp / "elsewhere"
    elsewhere.mkdir()
    dist = tmp / "dist"
    pip = (sys.executable, "-m", "pip")
    build = _run(
        *pip, "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-w", dist, source, cwd=elsewhere
    )
    assert build.returncode == 0, build.stdout + build.stderr
    (wheel,) = dist.glob("blendctl-*.whl")

    venv = tmp / "venv"
    python = venv / "bin" / "python"
    made = _run(sys.executable, "-m", "venv", "--without-pip", venv, cwd=elsewhere)
    assert made.returncode == 0, made.stderr
    # Installed before the .pth exists, so that this pip never sees the checkout's blendctl.
    install = _run(*pip, "--python", python, "install", "--no-deps", "--no-index", wheel, cwd=elsewhere)
    assert install.returncode == 0, install.stdout + install.stderr
    site = _run(python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])", cwd=elsewhere)
    ours = dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib"))
    # Path lines only: the .pth files there (the editable finder among them) are not processed.
    (Path(site.stdout.strip()) / "_blendctl_test_deps.pth").write_text("\n".join(ours) + "\n")
    return Installed(source=source, wheel=wheel, venv=venv, elsewhere=elsewhere)


def test_wheel_carries_code_recipes_and_models(installed: Installed) -> None:
    names = set(zipfile.ZipFile(installed.wheel).namelist())
    src = installed.source
    expected = {
        f"blendctl/{p.relative_to(src / 'blendctl').as_posix()}" for p in (src / "blendctl").rglob("*.py")
    }
    expected |= {"blendctl/py.typed", "blendctl/models/.gitkeep"}
    expected |= {f"blendctl/recipes/{p.name}" for p in (src / "recipes").glob("*.yaml")}
    expected.add("blendctl/recipes/recipe.schema.json")  # the editors' schema ships beside the recipes
    expected |= {
        f"blendctl/models/{p.name}"
        for pattern in ("*.safetensors", "*.json")
        for p in (src / "models").glob(pattern)
    }
    assert {f"blendctl/recipes/{name}.yaml" for name in SIX} <= expected
    assert not expected - names, f"missing from the wheel: {sorted(expected - names)}"
    outside = sorted(n for n in names if not n.startswith(("blendctl/", "blendctl-")))
    assert not outside, f"the wheel installs outside the package: {outside}"


def test_installed_finds_its_own_recipes_and_models(installed: Installed) -> None:
    probe = (
        "import json, blendctl, blendctl.recipe as r; print(json.dumps({'module': blendctl.__file__, "
        "'recipes': str(r.recipes_dir()), 'models': str(r.models_dir()), "
        "'usb': str(r.resolve_process('usb'))}))"
    )
    proc = _run(installed.bin("python"), "-c", probe, cwd=installed.elsewhere)
    assert proc.returncode == 0, proc.stderr
    found = {k: Path(v) for k, v in json.loads(proc.stdout).items()}
    for what, path in found.items():
        assert path.is_relative_to(installed.venv.resolve()), f"{what} comes from {path}, not the new venv"
    assert found["recipes"].name == "recipes" and found["recipes"].parent == found["module"].parent
    assert found["models"].is_dir()
    assert found["usb"] == found["recipes"] / "usb.yaml"


def test_installed_recipes_lists_the_shipped_processes(installed: Installed) -> None:
    proc = _run(installed.bin("blendctl"), "recipes", cwd=installed.elsewhere)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    first_cells = {line.split("│")[1].strip() for line in proc.stdout.splitlines() if line.count("│") > 1}
    listed = first_cells - {"", "process"}
    assert listed == {p.stem for p in (installed.source / "recipes").glob("*.yaml")}
    assert listed >= SIX


def test_installed_validate_on_its_shipped_recipes(installed: Installed) -> None:
    where = _run(
        installed.bin("python"),
        "-c",
        "from blendctl.recipe import recipes_dir; print(recipes_dir())",
        cwd=installed.elsewhere,
    )
    recipes = sorted(Path(where.stdout.strip()).glob("*.yaml"))
    assert {p.stem for p in recipes} >= SIX
    proc = _run(installed.bin("blendctl"), "validate", *recipes, cwd=installed.elsewhere)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for path in recipes:
        assert f"ok {path}:" in proc.stdout


def test_sdist_carries_the_top_level_folders(installed: Installed, tmp_path: Path) -> None:
    """A wheel built from the sdist (PyPI, pipx from an archive) needs both folders, models/ even empty."""
    build = _run(
        sys.executable,
        "-c",
        f"from setuptools import build_meta; print(build_meta.build_sdist({str(tmp_path)!r}))",
        cwd=installed.source,
    )
    assert build.returncode == 0, build.stdout + build.stderr
    with tarfile.open(tmp_path / build.stdout.strip().splitlines()[-1]) as sdist:
        names = {n.split("/", 1)[1] for n in sdist.getnames() if "/" in n}
    expected = {f"recipes/{p.name}" for p in (installed.source / "recipes").glob("*.yaml")} | {
        "models/.gitkeep"
    }
    assert not expected - names, f"missing from the sdist: {sorted(expected - names)}"
