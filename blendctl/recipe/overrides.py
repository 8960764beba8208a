"""Changing and finding recipes: ``--set KEY=VALUE`` overrides, and the folders blendctl ships.

Imports nothing heavy (PyYAML only, besides this package).
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Sequence
from pathlib import Path

import yaml

from blendctl.errors import BlendctlError, RecipeError
from blendctl.recipe.loading import MAX_VALUES, as_json_types, compose_yaml, load_recipe, parse_recipe
from blendctl.recipe.schema import Recipe

MAX_OVERRIDE_BYTES = 64 * 1024
"""Longest ``--set KEY=VALUE`` [bytes, UTF-8]: a recipe is a few kB, one override a line."""

MAX_KEY_PARTS = 16
"""Most dotted parts of an override's KEY: the deepest recipe field is about 6 deep."""


_INDEX = re.compile(r"-?[0-9]{1,9}")
"""A list index in an override's KEY."""


def clip(item: str, limit: int = 100) -> str:
    """An override as a message shows it, on one line: whole up to ``limit`` characters, else its
    start and ``...``; a line break or another control character as its escape (``\\n``)."""
    shown = item if len(item) <= limit else item[: limit - 3] + "..."
    return "".join(c if c.isprintable() else ascii(c)[1:-1] for c in shown)


def parse_override(item: str) -> tuple[list[str | int], object]:
    """Split one ``KEY=VALUE`` override into its key path and its YAML value.

    ``KEY`` is a dotted path into the recipe (``simulation.randomisation.fixture_offset_m``,
    ``bos.2.timeout_s``: a number picks a list item); ``VALUE`` is read as YAML (``0.004``,
    ``[0.7, 1.4]``, ``learned``), within the limits a recipe file has: at most
    :data:`MAX_OVERRIDE_BYTES`, nested at most 32 deep, expanding (YAML aliases) to at most
    100 000 values.

    Raises:
        RecipeError: No ``=``, an empty key part, a key or value past the limits, or a value that
            is not YAML.
    """
    where = f"--set {clip(item)}"
    size = len(item.encode("utf-8", "surrogatepass"))
    if size > MAX_OVERRIDE_BYTES:
        raise RecipeError(
            where, [("<override>", f"{size} bytes is too long for an override (limit {MAX_OVERRIDE_BYTES})")]
        )
    key, sep, raw = item.partition("=")
    parts = key.strip().split(".")
    if not sep or not all(p.strip() for p in parts):
        raise RecipeError(
            where, [("<override>", "expected KEY=VALUE with a dotted KEY, e.g. bos.2.timeout_s=20")]
        )
    if len(parts) > MAX_KEY_PARTS:
        raise RecipeError(
            where,
            [
                (
                    "<override>",
                    f"KEY has {len(parts)} dotted parts; a recipe field has at most {MAX_KEY_PARTS}",
                )
            ],
        )
    try:
        value = as_json_types(yaml.safe_load(raw)) if raw.strip() else None
    except yaml.YAMLError as exc:
        raise RecipeError(where, [("<override>", f"the value is not YAML: {exc}")]) from None
    except RecursionError:
        raise RecipeError(
            where, [("<override>", "the value is nested too deeply to be a recipe field")]
        ) from None
    except OverflowError:
        raise RecipeError(
            where, [("<override>", f"the value expands to more than {MAX_VALUES} values (YAML aliases?)")]
        ) from None
    if value is None:
        raise RecipeError(where, [("<override>", "the value is empty")])
    # a list index is a short ASCII number ('²'.isdigit() too); anything else stays a key
    path: list[str | int] = [int(p) if _INDEX.fullmatch(p.strip()) else p.strip() for p in parts]
    return path, value


def apply_overrides(text: str, overrides: list[str], source: str) -> tuple[Recipe, str]:
    """The recipe ``text`` with ``--set KEY=VALUE`` overrides applied, validated, and its new YAML.

    A missing mapping key is created (the models reject unknown fields by name); a list index
    must exist. Without overrides the text is returned unchanged (comments kept).

    Raises:
        RecipeError: A malformed override, a path through a non-container or past a list's end,
            or an overridden recipe that does not validate (named with the overrides).
    """
    if not overrides:
        return parse_recipe(text, source), text
    _root, data = compose_yaml(text, source)
    for item in overrides:
        path, value = parse_override(item)
        node: object = data
        for depth, part in enumerate(path):
            last = depth == len(path) - 1
            here = ".".join(map(str, path[:depth])) or "<recipe>"
            if isinstance(node, dict) and isinstance(part, str):
                if last:
                    node[part] = value
                else:
                    node = node.setdefault(part, {})
            elif isinstance(node, list) and isinstance(part, int):
                if not -len(node) <= part < len(node):
                    raise RecipeError(
                        f"{source} with --set {clip(item)}",
                        [(here, f"has {len(node)} items; no item {part}")],
                    )
                if last:
                    node[part] = value
                else:
                    node = node[part]
            else:
                kind = "a list (use an index)" if isinstance(node, list) else f"a {type(node).__name__}"
                raise RecipeError(
                    f"{source} with --set {clip(item)}", [(here, f"is {kind}; cannot set {part!r} in it")]
                )
    # one comment line: a line break in an override (a YAML block value) must not end it
    said = f"# {source} with " + " ".join(f"--set {o}" for o in overrides)
    new_text = "".join(c if c.isprintable() else " " for c in said) + "\n"
    new_text += yaml.safe_dump(data, sort_keys=False)
    return parse_recipe(new_text, f"{source} with " + ", ".join(map(clip, overrides))), new_text


def load_with_overrides(path: Path, overrides: Sequence[str]) -> tuple[Recipe, str]:
    """The recipe file ``path`` with ``--set KEY=VALUE`` overrides, and the YAML a run stores.

    The file's own problems come first, with its own line numbers; then :func:`apply_overrides`
    (the same code path as ``campaign --set``). Without overrides the file's text is returned.

    Raises:
        RecipeError: The file, an override, or the overridden recipe is invalid.
    """
    recipe = load_recipe(path)
    text = path.read_text(encoding="utf-8")
    if not overrides:
        return recipe, text
    return apply_overrides(text, list(overrides), path.name)


def _shipped_dir(folder: str) -> Path:
    """A folder shipped with blendctl (``recipes``, ``models``): where the installed package holds it.

    A wheel carries the repository's top-level ``recipes/`` and ``models/`` inside the package
    (``blendctl/recipes``, pyproject's package-dir); a source checkout or an editable install has
    them beside the package. If neither exists, the wheel's place is returned, so that a message
    names where they should have been.
    """
    package = Path(__file__).resolve().parents[1]  # blendctl/, above this package
    candidates = (package / folder, package.parent / folder)
    return next((c for c in candidates if c.is_dir()), candidates[0])


def recipes_dir() -> Path:
    """Folder of the shipped recipes (the repository's ``recipes/``; inside the package once installed)."""
    return _shipped_dir("recipes")


def models_dir() -> Path:
    """Folder of the shipped detector models (``*.safetensors``, ``*.json`` sidecars), as recipes_dir."""
    return _shipped_dir("models")


def resolve_process(process: str) -> Path:
    """Map a process name (``usb``) or a path to a recipe file (a shipped name wins over a folder).

    Raises:
        BlendctlError: No such process or file: ``unknown process 'usv'; did you mean 'usb'?``,
            naming the shipped processes.
    """
    p = Path(process)
    if p.is_file() or p.suffix in (".yaml", ".yml"):
        return p
    folder = recipes_dir()
    candidate = folder / f"{process}.yaml"
    if candidate.is_file():
        return candidate
    if p.exists():
        return p
    known = sorted(f.stem for f in folder.glob("*.yaml"))
    if not known:
        state = "holds no *.yaml file" if folder.is_dir() else "does not exist"
        raise BlendctlError(
            f"unknown process {process!r}, and no recipe is shipped: {folder} {state} (incomplete install?)"
        )
    close = difflib.get_close_matches(process, known, n=1)  # similarity >= 0.6: usv to usb
    guess = f"; did you mean {close[0]!r}?" if close else ""
    raise BlendctlError(
        f"unknown process {process!r}{guess} (shipped: {', '.join(known)}; or give a recipe file)"
    )
