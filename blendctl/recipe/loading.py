"""Reading a recipe: YAML text to a validated :class:`~blendctl.recipe.schema.Recipe`, or words.

Every problem becomes one ``(where, what)`` pair of a :class:`~blendctl.errors.RecipeError`:
``where`` is the dotted field path the user wrote with its line (``bos.1.gains.stiffness
(line 31)``), or a line and column for YAML that does not parse; ``what`` says what is wrong in
words (a typo's closest field, a union's alternatives, a bound). PyYAML composes the document
first, so that line numbers and keys given twice are known before it is constructed.

Imports nothing heavy (PyYAML and pydantic only).
"""

from __future__ import annotations

import datetime
import difflib
import json
import types
from pathlib import Path
from typing import Annotated, Any, Literal, Union, get_args, get_origin

import yaml
from pydantic import BaseModel, ValidationError

from blendctl.errors import RecipeError
from blendctl.recipe.schema import PRINTABLE, SAFE_NAME, Pose, Recipe

_MAX_BYTES = 1 << 20
"""Largest recipe file read [bytes]; a recipe is a few kB."""

MAX_VALUES = 100_000
"""Most values a recipe may expand to: YAML aliases can make a small file enormous."""

_MAX_DEPTH = 32
"""Deepest nesting of a recipe's YAML; a real recipe is about 6 deep."""

_MISSING = object()

_PATTERN_WORDS = {
    SAFE_NAME: "must be a safe file name (it names log files and folders): 1-64 letters, digits, '_', "
    "'.' or '-', starting with a letter or digit; no '/', no '..', no spaces or control characters",
    PRINTABLE: "must be printable text: no control character (ESC, NUL, ...), line break or "
    "bidirectional override (U+202E)",
}
"""What a pattern of the recipe models asks for, in words."""

_SHAPE_ERRORS = (
    "literal_error",
    "model_type",
    "model_attributes_type",
    "dict_type",
    "list_type",
    "tuple_type",
)


def _shape(tp: Any) -> tuple[str, Any]:
    """Classify an annotation: model, tagged (discriminated) or plain union, list, dict, tuple or leaf."""
    origin = get_origin(tp)
    if origin is Annotated:
        inner, *meta = get_args(tp)
        if any(getattr(m, "discriminator", None) for m in meta):
            return "tagged", tuple(a for a in get_args(inner) if a is not type(None))
        return _shape(inner)
    if origin in (Union, types.UnionType):
        members = tuple(a for a in get_args(tp) if a is not type(None))
        return _shape(members[0]) if len(members) == 1 else ("union", members)
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return "model", tp
    if origin is list:
        return "list", get_args(tp)[0]
    if origin is dict:
        return "dict", get_args(tp)[1]
    if origin is tuple:
        return "tuple", tuple(a for a in get_args(tp) if a is not Ellipsis)
    return "leaf", tp


def _tags_of(tp: Any) -> tuple[str, ...]:
    """Values of a union member's ``kind`` literal (its discriminator tags)."""
    field = getattr(tp, "model_fields", {}).get("kind")
    return tuple(str(a) for a in get_args(field.annotation)) if field is not None else ()


def _describe(tp: Any) -> str:
    """An annotation in words: ``'critical'``, ``a list of 6 numbers``, ``Pose``."""
    origin = get_origin(tp)
    if origin is Literal:
        return " or ".join(repr(a) for a in get_args(tp))
    if origin is tuple:
        args = [a for a in get_args(tp) if a is not Ellipsis]
        what = "numbers" if all(a is float for a in args) else "values"
        return f"a list of {len(args)} {what}"
    return getattr(tp, "__name__", str(tp))


class _Loc:
    """A pydantic error location translated to the field path the user wrote.

    Pydantic inserts union tags (``bos.1.establish_contact.gains``) and union-member labels
    (``damping.literal['critical']``); this walks the recipe models alongside the location,
    drops both, and remembers what it passed (the model owning the last field, the union).
    """

    def __init__(self, raw: tuple[int | str, ...]) -> None:
        self.path: list[int | str] = []
        self.owner: type[BaseModel] | None = None
        self.union: tuple[Any, ...] = ()
        self.union_at = -1
        tp: Any = Recipe
        for seg in raw:
            shape, arg = _shape(tp)
            if shape == "tagged" and isinstance(seg, str):
                tp = next((m for m in arg if seg in _tags_of(m)), None)
                continue
            if shape == "union" and isinstance(seg, str) and not self.union:
                self.union, self.union_at = arg, len(self.path)
                tp = next((m for m in arg if _is_label_of(seg, m)), None)
                continue
            if shape == "model" and isinstance(seg, str):
                self.owner = arg
                field = arg.model_fields.get(seg)
                tp = field.annotation if field is not None else None
            elif shape in ("list", "dict"):
                tp = arg
            elif shape == "tuple" and isinstance(seg, int) and arg:
                tp = arg[min(seg, len(arg) - 1)]
            else:
                tp = None
            self.path.append(seg)
        self.target: Any = tp

    def dotted(self) -> str:
        """The path as ``bos.1.gains.stiffness``."""
        return ".".join(str(p) for p in self.path) or "<recipe>"


def _is_label_of(label: str, tp: Any) -> bool:
    """Whether pydantic's union-member label (``literal['critical']``, ``tuple[...]``) names ``tp``."""
    origin = get_origin(tp)
    if origin is Literal:
        return label.startswith("literal[")
    if origin is not None:
        return label.startswith(f"{origin.__name__}[")
    return label == getattr(tp, "__name__", None)


def _short(value: object) -> str:
    """A value for an error message, about 60 characters at most."""
    try:
        text = json.dumps(value) if isinstance(value, (list, dict)) else repr(value)
    except ValueError:
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _num(value: object) -> str:
    """A bound from pydantic's error context, without a trailing ``.0``."""
    return f"{value:g}" if isinstance(value, float) else str(value)


def _value_at(data: object, path: list[int | str]) -> object:
    """The input value at ``path``, or ``_MISSING``."""
    for seg in path:
        if isinstance(data, dict) and seg in data:
            data = data[seg]
            continue
        if isinstance(data, list) and isinstance(seg, int) and 0 <= seg < len(data):
            data = data[seg]
            continue
        return _MISSING
    return data


def _parses_as_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _closest(word: object, choices: list[str]) -> str:
    """`` (did you mean 'x'?)`` when ``word`` looks like a typo of one of ``choices``."""
    close = difflib.get_close_matches(str(word), choices, n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _explain(err: Any, loc: _Loc, data: object) -> str:
    """One pydantic error in words a user understands; may shorten ``loc.path`` (tuple items)."""
    kind, ctx = err["type"], err.get("ctx") or {}
    for k, seg in enumerate(loc.path):
        # A pose written the paper's way, [x, y, z, qx, qy, qz]: point at the number, not at xyz_m.
        if seg in ("xyz_m", "quat_xyz") and isinstance(_value_at(data, loc.path[:k]), list):
            rest = loc.path[k + 1 :]
            if rest and isinstance(rest[0], int):
                rest[0] += 3 if seg == "quat_xyz" else 0
            loc.path[k:] = rest
            break
    value = _value_at(data, loc.path)
    got = f", got {_short(value)}" if value is not _MISSING else ""
    last = loc.path[-1] if loc.path else None
    if kind == "recipe_field":
        return str(ctx["reason"])
    if kind == "extra_forbidden":
        allowed = list(loc.owner.model_fields) if loc.owner is not None else []
        hint = _closest(last, allowed) or (f"; allowed here: {', '.join(allowed)}" if allowed else "")
        return f"unknown field {last!r}{hint}"
    if kind == "missing" and isinstance(last, int):
        # A fixed-length vector (Vec3, Vec6) with too few numbers: report it at the vector.
        loc.path.pop()
        value = _value_at(data, loc.path)
        n = len(value) if isinstance(value, list) else "fewer"
        return f"expected {_describe(_Loc(tuple(err['loc'])[:-1]).target)}, got {n}"
    if kind == "too_long" and get_origin(loc.target) is tuple:
        return f"expected {_describe(loc.target)}, got {ctx.get('actual_length')}"
    if kind == "missing":
        field = loc.owner.model_fields.get(str(last)) if loc.owner is not None else None
        desc = f" ({field.description})" if field is not None and field.description else ""
        return f"required field {last!r} is missing{desc}"
    if kind in ("too_short", "too_long"):
        bound = ctx.get("min_length") if kind == "too_short" else ctx.get("max_length")
        word = "at least" if kind == "too_short" else "at most"
        return f"needs {word} {bound} entr{'y' if bound == 1 else 'ies'}, got {ctx.get('actual_length')}"
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        shape, members = _shape(loc.target)
        tags = [t for m in (members if shape == "tagged" else ()) for t in _tags_of(m)]
        noun = _union_noun(loc.path)
        loc.path.append("kind")
        if kind == "union_tag_not_found":
            return f"missing 'kind'; a {noun} needs one of: {', '.join(tags)}"
        tag = ctx.get("tag")
        return f"unknown {noun} kind {tag!r}{_closest(tag, tags)}; known kinds: {', '.join(tags)}"
    if kind == "literal_error":
        choices = [str(a) for a in get_args(loc.target)] if get_origin(loc.target) is Literal else []
        return f"expected {ctx.get('expected')}{got}{_closest(value, choices) if got else ''}"
    if kind in ("model_type", "model_attributes_type", "dict_type"):
        if ctx.get("class_name") == "Pose" or loc.target is Pose:
            return f"expected a pose: 6 numbers [x, y, z, qx, qy, qz]{got}"
        return f"expected a mapping of fields (key: value){got}"
    words = {
        "float_type": "expected a number",
        "float_parsing": "expected a number",
        "int_type": "expected a whole number",
        "int_parsing": "expected a whole number",
        "int_from_float": "expected a whole number",
        "string_type": "expected text",
        "bool_type": "expected true or false",
        "list_type": "expected a list",
        "tuple_type": "expected a list",
        "finite_number": "must be a finite number",
    }
    if kind in words:
        if kind.startswith(("float", "int")) and isinstance(value, str) and _parses_as_float(value):
            # Quoted numbers, and PyYAML reading 1e3 (YAML 1.1: no dot, no sign) as text.
            return (
                f"{words[kind]}{got}, which YAML reads as text: write a plain number without quotes "
                "(exponents as 1.0e+3)"
            )
        return words[kind] + got
    bounds = {
        "greater_than": ("greater than", "gt"),
        "greater_than_equal": ("at least", "ge"),
        "less_than": ("less than", "lt"),
        "less_than_equal": ("at most", "le"),
    }
    if kind in bounds:
        word, key = bounds[kind]
        return f"must be {word} {_num(ctx.get(key))}{got}"
    if kind == "string_pattern_mismatch":
        what = _PATTERN_WORDS.get(str(ctx.get("pattern")), f"must match {ctx.get('pattern')}")
        if last == "[key]":  # a mapping's key (a training position's name), not a value
            loc.path.pop()
            return f"the name {loc.path[-1]!r} {what}"
        return f"{what}{got}"
    if kind in ("value_error", "assertion_error") and "error" in ctx:
        return str(ctx["error"])
    return str(err["msg"]) + got


def _union_noun(path: list[int | str]) -> str:
    """What one item of a tagged union is called in messages, from the field that holds it: ``BO``
    for ``bos.1``, ``condition`` for ``termination.condition``, the singular of a list's name
    (``simulation.disturbances.0``), never a list index."""
    name = next((str(p) for p in reversed(path) if isinstance(p, str)), "")
    if name == "bos":
        return "BO"
    return (name[:-1] if isinstance(path[-1], int) and name.endswith("s") else name) or "item"


def _drop_follow_ups(errors: list[Any]) -> list[Any]:
    """Errors without the ``too_short`` pydantic adds to a list whose items failed (``when:
    [nonsense]`` has one entry, a wrong one: "needs at least 1 entry, got 0" would be false)."""
    failed_inside = {tuple(e["loc"][:k]) for e in errors for k in range(len(e["loc"]))}
    return [e for e in errors if not (e["type"] == "too_short" and tuple(e["loc"]) in failed_inside)]


def _problems(exc: ValidationError, data: object, root: yaml.Node | None) -> list[tuple[str, str]]:
    """``(where, what)`` per problem: dotted field path with its line, and the message in words."""
    found: dict[tuple[int | str, ...], list[str]] = {}
    unions: dict[tuple[int | str, ...], tuple[tuple[Any, ...], list[str]]] = {}
    for err in _drop_follow_ups(exc.errors(include_url=False)):
        raw = tuple(err["loc"])
        if err["type"] == "recipe_field":
            # list indices in a dotted field path (bos.3.recover.back_to) are ints, as pydantic's own
            raw += tuple(int(p) if p.isdigit() else p for p in str(err["ctx"]["field"]).split("."))
        loc = _Loc(raw)
        text = _explain(err, loc, data)
        if not loc.union:
            found.setdefault(tuple(loc.path), []).append(text)
            continue
        # Members of a plain union (damping: 'critical' | 6 numbers) fail one by one: merge them.
        key = tuple(loc.path[: loc.union_at])
        found.setdefault(key, [])
        details = unions.setdefault(key, (loc.union, []))[1]
        inner = loc.path[loc.union_at :]
        if inner or not (err["type"] in _SHAPE_ERRORS or err["type"].endswith(("_type", "_parsing"))):
            details.append(f"item {'.'.join(map(str, inner))}: {text}" if inner else text)
    problems: list[tuple[str, str]] = []
    for path, texts in found.items():
        if path in unions:
            members, details = unions[path]
            value = _value_at(data, list(path))
            alternatives = " or ".join(_describe(m) for m in members)
            got = f", got {_short(value)}" if value is not _MISSING else ""
            texts = [*texts, f"must be {alternatives}" + (f"; {'; '.join(details)}" if details else got)]
        dotted = ".".join(str(p) for p in path) or "<recipe>"
        line = _line_of(root, path)
        where = f"{dotted} (line {line})" if line is not None else dotted
        for text in dict.fromkeys(texts):
            problems.append((where, text))
    return problems


def _line_of(root: yaml.Node | None, loc: tuple[int | str, ...]) -> int | None:
    """Line (1-based) of the deepest node of the field path ``loc`` found in the composed YAML."""
    node, line = root, None
    for key in loc:
        if isinstance(node, yaml.MappingNode):
            found = next((v for k, v in node.value if k.value == str(key)), None)
            if found is None:
                break
            node = found
        elif isinstance(node, yaml.SequenceNode) and isinstance(key, int) and 0 <= key < len(node.value):
            node = node.value[key]
        else:
            break
        line = node.start_mark.line + 1
    return line


def _duplicate_keys(root: yaml.Node) -> list[tuple[str, str]]:
    """Keys given twice in one mapping: YAML would silently keep only the last."""
    problems: list[tuple[int, str, str]] = []
    stack: list[tuple[yaml.Node, tuple[str | int, ...]]] = [(root, ())]
    seen: set[int] = set()
    while stack:
        node, path = stack.pop()
        if id(node) in seen:  # an alias: the same node again
            continue
        seen.add(id(node))
        if isinstance(node, yaml.MappingNode):
            first: dict[str, yaml.Node] = {}
            for k, v in node.value:
                if isinstance(k, yaml.ScalarNode) and k.tag != "tag:yaml.org,2002:merge":
                    if k.value in first:
                        line = k.start_mark.line + 1
                        where = ".".join(str(p) for p in (*path, k.value))
                        problems.append(
                            (
                                line,
                                f"{where} (line {line})",
                                f"duplicate key {k.value!r} (first given on line "
                                f"{first[k.value].start_mark.line + 1}); give each field once",
                            )
                        )
                    first.setdefault(k.value, k)
                stack.append((v, (*path, k.value if isinstance(k, yaml.ScalarNode) else "?")))
        elif isinstance(node, yaml.SequenceNode):
            stack.extend((v, (*path, i)) for i, v in enumerate(node.value))
    return [(where, what) for _, where, what in sorted(problems)]


def _plain(data: object, budget: list[int], depth: int = 0) -> object:
    """YAML data as JSON types (str keys; dates and other scalars as text), counting values."""
    budget[0] -= 1
    if budget[0] < 0:
        raise OverflowError
    if depth > _MAX_DEPTH:
        raise RecursionError
    if isinstance(data, dict):
        return {(k if isinstance(k, str) else str(k)): _plain(v, budget, depth + 1) for k, v in data.items()}
    if isinstance(data, (list, tuple, set)):
        return [_plain(v, budget, depth + 1) for v in data]
    if data is None or isinstance(data, (bool, int, float, str)):
        return data
    if isinstance(data, (datetime.date, datetime.datetime)):
        return data.isoformat()
    return str(data)


def as_json_types(data: object) -> object:
    """YAML data as JSON types: str keys, dates and other scalars as text.

    Raises:
        OverflowError: More than ``MAX_VALUES`` values (YAML aliases can make a small text enormous).
        RecursionError: Nested deeper than ``_MAX_DEPTH``.
    """
    return _plain(data, [MAX_VALUES])


def compose_yaml(text: str, source: str) -> tuple[yaml.Node | None, object]:
    """Compose (for line numbers) and construct the YAML document; raise RecipeError if it is not YAML.

    Returns:
        The composed root node (``None`` for an empty document) and the data as JSON types
        (:func:`as_json_types`).
    """
    loader: yaml.SafeLoader | None = None
    try:
        loader = yaml.SafeLoader(text)
        root = loader.get_single_node()
        if root is not None:
            duplicates = _duplicate_keys(root)
            if duplicates:
                raise RecipeError(source, duplicates)
        data = loader.construct_document(root) if root is not None else None
        return root, as_json_types(data)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "<file>"
        what = f"YAML syntax error: {exc.problem or exc.context}"
        if exc.context and exc.problem and not exc.context.startswith("while"):
            what = f"YAML syntax error: {exc.context}, {exc.problem}"
        elif exc.context and exc.problem and exc.context_mark and mark and exc.context_mark.line != mark.line:
            what += f" ({exc.context} that starts on line {exc.context_mark.line + 1})"
        if "'\\t'" in str(exc.problem):
            what += " (YAML indents with spaces, not tabs)"
        raise RecipeError(source, [(where, what)]) from None
    except yaml.reader.ReaderError as exc:  # a control character in the text
        line = text.count("\n", 0, exc.position) + 1
        char = f"#x{exc.character:04x}" if isinstance(exc.character, int) else repr(exc.character)
        what = f"character {char} is not allowed in YAML ({exc.reason})"
        raise RecipeError(source, [(f"line {line}", what)]) from None
    except yaml.YAMLError as exc:
        raise RecipeError(source, [("<file>", f"not valid YAML: {exc}")]) from None
    except RecursionError:
        raise RecipeError(source, [("<file>", "YAML nested too deeply to be a recipe")]) from None
    except OverflowError:
        raise RecipeError(
            source, [("<file>", f"expands to more than {MAX_VALUES} values (YAML aliases?); not a recipe")]
        ) from None
    finally:
        if loader is not None:
            loader.dispose()


def parse_recipe(text: str, source: str = "<string>") -> Recipe:
    """Parse and validate recipe YAML text.

    Numbers must be YAML numbers (no ``"0.5"`` strings, no booleans), vectors have their exact
    length, and every cross-field rule of the models holds.

    Args:
        text: The YAML document.
        source: File name used in messages.

    Raises:
        RecipeError: One ``(where, what)`` per problem; ``where`` is the dotted field path with
            its line (``bos.1.gains.stiffness (line 31)``), or the line and column of a YAML
            syntax error.
    """
    root, data = compose_yaml(text, source)
    if data is None:
        raise RecipeError(
            source, [("<file>", "the file is empty; a recipe is a YAML mapping (name, tool, ...)")]
        )
    if not isinstance(data, dict):
        what = "a list" if isinstance(data, list) else f"a {type(data).__name__} ({_short(data)})"
        raise RecipeError(
            source,
            [
                (
                    "<file>",
                    f"the top level must be a mapping of recipe fields (name, tool, ...), not {what}",
                )
            ],
        )
    try:
        # Validated as JSON in strict mode: YAML's types are JSON's, and no "1.0" or true becomes a number.
        return Recipe.model_validate_json(json.dumps(data), strict=True)
    except ValidationError as exc:
        try:
            problems = _problems(exc, data, root)
        except Exception:  # never let message formatting hide the real problem behind a traceback
            problems = [(".".join(map(str, e["loc"])) or "<recipe>", e["msg"]) for e in exc.errors()]
        raise RecipeError(source, problems) from None


def load_recipe(path: str | Path) -> Recipe:
    """Load and validate the recipe file at ``path`` (UTF-8 YAML); raise :class:`RecipeError`."""
    p = Path(path)
    try:
        if not p.exists():
            raise RecipeError(str(p), [("<file>", "no such file")])
        if p.is_dir():
            raise RecipeError(str(p), [("<file>", "is a directory, not a recipe file")])
        if not p.is_file():
            raise RecipeError(str(p), [("<file>", "not a regular file")])
        size = p.stat().st_size
        if size > _MAX_BYTES:
            raise RecipeError(str(p), [("<file>", f"{size} bytes is too large for a recipe (limit 1 MiB)")])
        raw = p.read_bytes()
    except OSError as exc:
        raise RecipeError(str(p), [("<file>", f"cannot read: {exc.strerror or exc}")]) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise RecipeError(
            str(p),
            [
                (
                    f"line {line}",
                    f"not UTF-8 text (byte 0x{raw[exc.start]:02x} cannot be decoded); save it as UTF-8",
                )
            ],
        ) from None
    return parse_recipe(text, str(p))
