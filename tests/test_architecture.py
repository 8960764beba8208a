"""The package's shape: no import circles, one vocabulary, light rooms that stay light.

Read from the source (``ast``), not from a running import, so a lazy import inside a function
counts like one at the top of the module; imports under ``if TYPE_CHECKING:`` do not.
"""

from __future__ import annotations

import ast
import graphlib
import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from blendctl import vocabulary
from blendctl.vocabulary import PQM_NAMES, EventKind, Method

PACKAGE = Path(vocabulary.__file__).resolve().parent
VOCABULARY = Path(vocabulary.__file__).resolve()


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _runtime_nodes(tree: ast.AST) -> Iterator[ast.AST]:
    """Every node, except what sits under ``if TYPE_CHECKING:``."""
    stack = [tree]
    while stack:
        node = stack.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                stack.extend(child.orelse)
                continue
            stack.append(child)


def _resolve(name: str) -> str | None:
    """The package module ``name`` refers to (a module, or the module holding an attribute)."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def imports_of(module: str) -> set[str]:
    """Package modules that ``module`` imports at run time (with the packages that hold them)."""
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    package = module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in _runtime_nodes(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{anchor}.{base}" if base else anchor
            names = [f"{base}.{a.name}" for a in node.names]
        for name in names:
            target = _resolve(name)
            while target and target != "blendctl":  # importing a.b.c runs a.b's __init__ too
                if target != module and not module.startswith(f"{target}."):  # (unless inside a.b)
                    found.add(target)
                target = target.rpartition(".")[0]
    return found


def test_the_package_has_no_import_circle() -> None:
    graph = {m: imports_of(m) for m in MODULES}
    try:
        graphlib.TopologicalSorter(graph).prepare()
    except graphlib.CycleError as exc:
        pytest.fail(f"import circle: {' -> '.join(exc.args[1])}")


def test_the_walk_sees_lazy_imports() -> None:
    """The walker must see an import inside a function (or a circle could hide there)."""
    assert "blendctl.switching.learned" in imports_of("blendctl.switching")


def _constants(path: Path) -> Iterator[tuple[int, str]]:
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            yield node.lineno, node.value


WORDS = {str(m) for m in Method} | {str(k) for k in EventKind}


def test_method_names_and_event_kinds_are_written_once() -> None:
    """Outside the vocabulary no string literal spells a switching method or an event kind."""
    copies = [
        f"{path.relative_to(PACKAGE.parent)}:{line}: {value!r}"
        for path in MODULES.values()
        if path != VOCABULARY
        for line, value in _constants(path)
        if value in WORDS
    ]
    assert not copies, "use blendctl.vocabulary's Method / EventKind:\n" + "\n".join(copies)


def test_pqm_names_are_listed_once() -> None:
    """No other module lists the PQM names (naming one PQM to look it up is fine)."""
    pqm = set(PQM_NAMES)
    copies = []
    for path in MODULES.values():
        if path == VOCABULARY:
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Tuple | ast.List | ast.Set):
                named = [e.value for e in node.elts if isinstance(e, ast.Constant) and e.value in pqm]
                if len(named) >= 8:
                    copies.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno}")
            if isinstance(node, ast.Assign | ast.AnnAssign):
                targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                if any(isinstance(t, ast.Name) and t.id == "PQM_NAMES" for t in targets):
                    copies.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno} (PQM_NAMES =)")
    assert not copies, "import PQM_NAMES from blendctl.vocabulary:\n" + "\n".join(copies)


def test_the_copy_detector_can_fail(tmp_path: Path) -> None:
    """The literal scan finds a method name written as a string."""
    probe = tmp_path / "probe.py"
    probe.write_text('METHOD = "baseline"\n', encoding="utf-8")
    assert [v for _, v in _constants(probe) if v in WORDS] == ["baseline"]


HEAVY = ("torch", "numba", "mujoco", "pinocchio")


def _loaded_after_import(module: str) -> list[str]:
    code = f"import sys, json, {module}; print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    loaded = set(json.loads(out))
    return [h for h in HEAVY if h in loaded]


@pytest.mark.parametrize(
    "module",
    [
        "blendctl.vocabulary",
        "blendctl.recipe",
        "blendctl.memory.dataset",
        "blendctl.experiments.report",
        "blendctl.foxglove_layout",
    ],
)
def test_light_rooms_load_no_heavy_library(module: str) -> None:
    assert _loaded_after_import(module) == []


def test_the_vocabulary_is_pure_python() -> None:
    code = "import sys, blendctl.vocabulary; print('numpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
