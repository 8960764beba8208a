"""The documentation is checked: links resolve, commands parse, cited files exist, pages are current.

The checks are pure functions of a page's text (``broken_links``, ``bad_commands``,
``missing_citations``), so each is shown to fail on a synthetic page as well as passing on the
real ones. Commands are parsed by the real CLI's click command (``typer.main.get_command``) with
``make_context``, which parses options and arguments without invoking the command.
"""

from __future__ import annotations

import importlib.util
import io
import re
import shlex
import subprocess
import sys
import tokenize
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import typer

from blendctl.cli import app

REPO = Path(__file__).resolve().parents[1]
PAGES = sorted([REPO / "README.md", REPO / "CHANGELOG.md", *(REPO / "docs").rglob("*.md")])
README_MAX_LINES = 200
TABLE_MAX_COLUMNS = 100

# Built from parts so that this file does not cite them itself.
_FORBIDDEN = re.compile(r"\b" + "SP" + r"EC\b(\.md)?|\.\./" + "shared|/work/")
"""Files users never see: the team's design brief and anything outside the project."""

_LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
_FENCE = re.compile(r"^(\s*)(```|~~~)")
_CITED_FILE = re.compile(r"(?<![\w/.<{*-])((?:[\w.-]+/)*[\w-]+\.md)\b")
"""A Markdown file named in prose, a comment or a docstring (``docs/design.md``, ``README.md``)."""


# --- the checkers ---------------------------------------------------------------------------------


def slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"`|\*\*?|_(?=\w)|(?<=\w)_", "", heading.strip()).lower()
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", text)
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def prose_lines(text: str) -> Iterator[tuple[int, str]]:
    """The lines of a page outside fenced code blocks, with their numbers."""
    fenced = False
    for n, line in enumerate(text.splitlines(), 1):
        if _FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            yield n, line


def anchors(text: str) -> set[str]:
    """Every heading anchor of a page (duplicates numbered as GitHub numbers them)."""
    seen: dict[str, int] = {}
    out = set()
    for _, line in prose_lines(text):
        m = re.match(r"#{1,6}\s+(.*?)\s*#*\s*$", line)
        if m:
            base = slug(m.group(1))
            k = seen.get(base, 0)
            seen[base] = k + 1
            out.add(base if k == 0 else f"{base}-{k}")
    return out


def broken_links(text: str, page: Path) -> list[str]:
    """Relative links of ``page`` whose file, or ``#anchor`` in it, does not exist."""
    problems = []
    for n, line in prose_lines(text):
        for target in _LINK.findall(line):
            if re.match(r"[a-z][a-z0-9+.-]*:", target):  # https:, mailto: ...
                continue
            path_part, _, anchor = target.partition("#")
            dest = (page.parent / path_part).resolve() if path_part else page
            if not dest.exists():
                problems.append(f"{page.name}:{n}: link to a missing file: {target}")
                continue
            if anchor and dest.suffix == ".md" and anchor not in anchors(dest.read_text(encoding="utf-8")):
                problems.append(f"{page.name}:{n}: link to a missing anchor: {target}")
    return problems


def code_commands(text: str) -> Iterator[tuple[int, list[str]]]:
    """Every ``blendctl ...`` command in the page's fenced code blocks, split as a shell splits it.

    A ``$ `` prompt is dropped, ``\\`` continues a line, a comment and whatever follows ``|``,
    ``&&``, ``;`` or ``>`` ends the command.
    """
    fenced = False
    pending = ""
    start = 0
    for n, line in enumerate(text.splitlines(), 1):
        if _FENCE.match(line):
            fenced, pending = not fenced, ""
            continue
        if not fenced:
            continue
        if not pending:
            start = n
        pending += line.rstrip("\\").strip() + " "
        if line.rstrip().endswith("\\"):
            continue
        command, pending = pending.strip(), ""
        if command.startswith("$ "):
            command = command[2:]
        if not command.startswith("blendctl"):
            continue
        lexer = shlex.shlex(command, posix=True, punctuation_chars=";&|>")
        lexer.whitespace_split = True
        words = []
        for word in lexer:
            if word and set(word) <= set(";&|>"):
                break
            words.append(word)
        if words and words[0] == "blendctl":
            yield start, words[1:]


def cli() -> Any:
    """The real CLI as a click group (typer builds it; recent typer vendors its own click)."""
    return typer.main.get_command(app)


def parse_error(args: list[str], root: Any = None) -> str | None:
    """Why ``blendctl ARGS`` would not parse (without running anything), or None if it parses."""
    group = root if root is not None else cli()
    if not args or args[0].startswith("-"):
        known = {opt for p in group.params for opt in p.opts + p.secondary_opts} | {"--help"}
        bad = [a for a in args if a.startswith("-") and a not in known]
        return f"no such option: {bad[0]}" if bad else None
    name, rest = args[0], args[1:]
    cmd = group.commands.get(name)
    if cmd is None:
        return f"no such command: {name}"
    if "--help" in rest:
        rest = [a for a in rest if a != "--help"]
        if not rest:
            return None
    try:
        with cmd.make_context(name, list(rest)):
            pass
    except Exception as err:  # click's (or typer's vendored click's) usage errors and Exit
        if type(err).__name__ == "Exit":
            return None
        message = getattr(err, "format_message", None)
        if message is None:
            raise
        return str(message())
    return None


def bad_commands(text: str, page: Path, root: Any = None) -> list[str]:
    """The page's ``blendctl`` commands that do not parse, each with the CLI's reason."""
    out = []
    for n, args in code_commands(text):
        why = parse_error(args, root)
        if why:
            out.append(f"{page.name}:{n}: blendctl {shlex.join(args)}: {why}")
    return out


def _comment_text(path: Path) -> Iterator[tuple[int, str]]:
    """Comments and string literals (docstrings among them) of a Python file, with their lines."""
    source = path.read_text(encoding="utf-8")
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type in (tokenize.COMMENT, tokenize.STRING):
            yield tok.start[0], tok.string


def _known_md() -> set[str]:
    """Markdown files the project has, by path from the root and by name."""
    files = {p.relative_to(REPO).as_posix() for p in REPO.rglob("*.md") if ".venv" not in p.parts}
    return files | {Path(f).name for f in files}


def missing_citations(
    lines: Iterator[tuple[int, str]], where: str, known: set[str], folder: Path | None = None
) -> list[str]:
    """Lines that cite a file users never see, or a Markdown file the project lacks.

    A name counts as known by its path from the root, by its file name, or relative to ``folder``
    (a page's own folder).
    """
    out = []
    for n, line in lines:
        if _FORBIDDEN.search(line):
            out.append(f"{where}:{n}: cites a file outside the project: {line.strip()[:80]}")
            continue
        for name in _CITED_FILE.findall(line):
            here = folder is not None and (folder / name).exists()
            if not here and name not in known and name.lstrip("./") not in known:
                out.append(f"{where}:{n}: cites {name}, which the project lacks")
    return out


def python_files() -> list[Path]:
    return sorted(p for d in ("blendctl", "tests", "scripts") for p in (REPO / d).rglob("*.py"))


# --- the real pages -------------------------------------------------------------------------------


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(REPO).as_posix())
def test_every_relative_link_resolves(page: Path) -> None:
    assert broken_links(page.read_text(encoding="utf-8"), page) == []


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(REPO).as_posix())
def test_every_blendctl_command_parses(page: Path) -> None:
    assert bad_commands(page.read_text(encoding="utf-8"), page) == []


def test_the_docs_show_commands() -> None:
    # The checker must see the commands at all: a regex that matched nothing would pass vacuously.
    found = [args[0] for page in PAGES for _, args in code_commands(page.read_text(encoding="utf-8"))]
    assert {"run", "inspect", "plot", "campaign", "report", "train", "validate"} <= set(found)


def test_no_page_cites_a_missing_file() -> None:
    known = _known_md()
    problems = []
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        where = page.relative_to(REPO).as_posix()
        problems += missing_citations(enumerate(text.splitlines(), 1), where, known, page.parent)
    assert problems == []


def test_no_comment_or_docstring_cites_a_missing_file() -> None:
    known = _known_md()
    problems = []
    for path in python_files():
        if path == Path(__file__).resolve():
            continue
        problems += missing_citations(_comment_text(path), path.relative_to(REPO).as_posix(), known)
    assert problems == []


def test_the_readme_is_short_and_narrow() -> None:
    lines = (REPO / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= README_MAX_LINES
    wide = [n for n, line in enumerate(lines, 1) if line.startswith("|") and len(line) > TABLE_MAX_COLUMNS]
    assert wide == [], f"README table lines wider than {TABLE_MAX_COLUMNS} columns: {wide}"
    dated = [n for n, line in enumerate(lines, 1) if re.search(r"\b20\d\d-\d\d-\d\d\b", line)]
    assert dated == [], f"README lines with a date: {dated}"
    hashes = [n for n, line in enumerate(lines, 1) if re.search(r"\b[0-9a-f]{7,40}\b", line)]
    assert len(hashes) <= 1, f"commit hashes outside the one provenance line: lines {hashes}"


def test_the_readme_installs_and_tests_as_ci_does() -> None:
    ci = (REPO / ".ci" / "run").read_text(encoding="utf-8")
    install = ci.split("# --- README: install ---", 1)[1].split("# --- README: test ---", 1)[0]
    test = ci.split("# --- README: test ---", 1)[1]
    commands = [line.strip() for line in install.splitlines() if line.strip() and not line.startswith("#")]
    commands.append(next(line.strip() for line in test.splitlines() if "pytest" in line))
    readme = (REPO / "README.md").read_text(encoding="utf-8").splitlines()
    assert [c for c in commands if c not in (line.strip() for line in readme)] == []


def _gen_docs() -> Any:
    spec = importlib.util.spec_from_file_location("gen_docs", REPO / "scripts" / "gen_docs.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def test_the_generated_pages_are_current() -> None:
    gen = _gen_docs()
    stale = [p.relative_to(REPO).as_posix() for p in gen.stale()]
    assert stale == [], f"stale generated pages {stale}: regenerate with python scripts/gen_docs.py"


def test_one_model_card_per_shipped_model() -> None:
    shipped = {p.stem for p in (REPO / "models").glob("*.json")}
    cards = {p.stem for p in (REPO / "docs" / "models").glob("*.md")}
    assert shipped and cards == shipped


def test_a_model_card_follows_its_sidecar() -> None:
    gen = _gen_docs()
    side = gen.sidecars()["find_hole"]
    card = gen.model_card("find_hole", side, [])
    t = side["lopo"]["total"]
    misses = t["misses"]
    counts = f"{t['n_segments']} | {t['on_arrival']} | **{t['early']}** | {t['before_true_end']} | {misses}"
    row = f"| **all** |  |  | {counts} |"
    assert row in card
    side["lopo"]["total"]["misses"] = misses + 1
    assert gen.model_card("find_hole", side, []) != card


def test_gen_docs_check_exits_0_on_current_pages() -> None:
    done = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "gen_docs.py"), "--check"], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr


# --- the checkers fail where they should ----------------------------------------------------------


def test_a_broken_link_and_a_missing_anchor_are_reported(tmp_path: Path) -> None:
    (tmp_path / "there.md").write_text("# A heading\n", encoding="utf-8")
    page = tmp_path / "page.md"
    text = (
        "[fine](there.md) and [fine too](there.md#a-heading) and [web](https://example.org)\n"
        "[gone](nowhere.md)\n"
        "[no anchor](there.md#no-such-heading)\n"
        "```\n[in code](ignored.md)\n```\n"
    )
    problems = broken_links(text, page)
    assert len(problems) == 2
    assert "page.md:2: link to a missing file: nowhere.md" in problems[0]
    assert "missing anchor: there.md#no-such-heading" in problems[1]


def test_a_removed_option_an_unknown_command_and_a_missing_argument_are_reported() -> None:
    text = (
        "```bash\n"
        "blendctl run usb --pos A --switch oracle   # fine\n"
        "blendctl run usb --position A\n"
        "blendctl plott logs/usb/A-learned-s1.mcap\n"
        "$ blendctl inspect\n"
        "blendctl campaign --trials ten | tee out.txt\n"
        "blendctl report logs/campaign \\\n"
        "  --no-such-flag\n"
        "blendctl --help\n"
        "```\n"
    )
    problems = bad_commands(text, Path("page.md"))
    assert len(problems) == 5, problems
    assert "page.md:3:" in problems[0] and "--position" in problems[0]
    assert "no such command: plott" in problems[1]
    assert "page.md:5:" in problems[2] and "LOG" in problems[2].upper()
    assert "--trials" in problems[3]
    assert "page.md:7:" in problems[4] and "--no-such-flag" in problems[4]


def test_an_option_removed_from_the_cli_is_reported() -> None:
    # The same line parses against the real CLI and fails once its option is gone from the command.
    root = cli()
    line = ["run", "usb", "--pos", "A", "--trials", "2"]
    assert parse_error(line, root) is None
    run = root.commands["run"]
    kept = run.params
    run.params = [p for p in kept if "--trials" not in getattr(p, "opts", [])]
    try:
        assert "--trials" in (parse_error(line, root) or "")
    finally:
        run.params = kept


def test_a_cited_missing_file_is_reported() -> None:
    known = {"docs/design.md", "design.md", "README.md"}
    brief = "SP" + "EC.md"
    lines = iter(
        [
            (1, "# the loop, top to bottom (docs/design.md)"),
            (2, f'"""Success as {brief} defines it."""'),
            (3, "# measured in NOTES.md"),
            (4, "# see ../" + "shared/STYLE.md"),
        ]
    )
    problems = missing_citations(lines, "x.py", known)
    assert [p.split(":")[1] for p in problems] == ["2", "3", "4"]
    assert "NOTES.md, which the project lacks" in problems[1]
