"""The typer face of blendctl: parses, calls one function per command, prints. No logic here.

Exit codes: 0 success, 1 a process ran and failed, 2 bad input (a message naming the file
and the field, never a traceback), 130 interrupted. Every command turns errors into these in
one place, :func:`_handled`, and every error message the CLI prints starts with one ``error:``
(:func:`_error`; click's usage errors too, :class:`WorkflowGroup`). Help texts are plain text
(``rich_markup_mode=None``): a unit such as "[s]" in a help string is printed as written, never
read as rich markup. ``--help`` lists the commands in the order a user meets them
(:data:`COMMAND_ORDER`), each with a one-line summary: the first line of its docstring.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import shlex
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from datetime import datetime
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.markup import escape as _markup_escape
from rich.table import Table
from typer.core import TyperGroup

from blendctl import code_version
from blendctl.errors import BlendctlError, RecipeError, printable
from blendctl.experiments.render_options import VideoOptions, check_video_path
from blendctl.vocabulary import (
    CAMPAIGN_METHODS,
    DEFAULT_CAMPAIGN_METHODS,
    EVALUATION_POSITIONS,
    EVALUATION_SEEDS,
    PAPER_VARIANTS,
    RECORD_SEED_BLOCKS,
    TUNING_SEEDS,
    Method,
)

if TYPE_CHECKING:
    from blendctl.experiments.campaign import CampaignState

COMMAND_ORDER = (
    *("run", "inspect", "plot", "render"),  # one run, and looking at it
    *("record", "label", "train"),  # the tactile memory
    *("campaign", "report"),  # the paper's protocol
    *("recipes", "validate", "schema"),  # writing recipes
)
"""The commands in the order ``--help`` lists them: the order a user meets them. A command not
named here (or one named but not there) does not break it: unnamed ones come last, by name."""


def _error(message: str) -> None:
    """Print ``error: <message>`` on stderr: one prefix, whatever the message began with."""
    text = message.removeprefix("error:").lstrip() if message.startswith("error:") else message
    err.print(f"[bold red]error:[/] {escape(text)}", highlight=False, soft_wrap=True)


class WorkflowGroup(TyperGroup):
    """The app's command group: commands in :data:`COMMAND_ORDER`, click's errors as ``error: ...``."""

    def list_commands(self, ctx: typer.Context) -> list[str]:  # type: ignore[override]
        rank = {name: i for i, name in enumerate(COMMAND_ORDER)}
        return sorted(super().list_commands(ctx), key=lambda name: (rank.get(name, len(rank)), name))

    def main(
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        windows_expand_args: bool = True,
        **extra: Any,
    ) -> Any:
        """click's ``main``, but a usage error reads ``error: ...`` where click writes ``Error: ...``."""
        call = (args, prog_name, complete_var, False, windows_expand_args)
        if not standalone_mode:
            return super().main(*call, **extra)
        try:
            code = super().main(*call, **extra)
        except typer.TyperException as exc:  # click's usage errors (typer's copy of click)
            shown = io.StringIO()
            show = getattr(exc, "show", None)
            if show is None:
                shown.write(f"Error: {exc.format_message()}\n")
            else:
                show(file=shown)
            sys.stderr.write(re.sub(r"^Error: ", "error: ", shown.getvalue(), flags=re.MULTILINE))
            sys.exit(getattr(exc, "exit_code", 2))
        except typer.Abort:
            sys.stderr.write("Aborted!\n")
            sys.exit(1)
        sys.exit(code if isinstance(code, int) else 0)


app = typer.Typer(
    cls=WorkflowGroup,
    no_args_is_help=True,
    add_completion=True,
    rich_markup_mode=None,
    pretty_exceptions_enable=False,
)
out = Console()
err = Console(stderr=True)

JSON_SCHEMA_VERSION = 1
"""Version of the JSON objects the CLI prints (``run --json``, ``inspect --json``); each carries it
as ``schema_version``, beside ``code_version``. Raised when a key goes or changes its meaning."""


def escape(text: str) -> str:
    """User text (a name, a path, a log's metadata) for rich: control characters written as their
    escapes (:func:`~blendctl.errors.printable`), then rich's markup escaped."""
    return _markup_escape(printable(text))


def _json_line(obj: dict[str, object]) -> None:
    """Print ``obj`` as one JSON line, headed by :data:`JSON_SCHEMA_VERSION` and the code version."""
    head: dict[str, object] = {"schema_version": JSON_SCHEMA_VERSION, "code_version": code_version()}
    sys.stdout.write(json.dumps(head | obj) + "\n")
    sys.stdout.flush()


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"blendctl {code_version()}")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[
        bool,
        typer.Option(
            "--version",
            callback=_print_version,
            is_eager=True,
            help="Print the version (with the git commit, or a hash of the installed source) and exit.",
        ),
    ] = False,
) -> None:
    """Contact-rich manipulation processes on a simulated Franka Panda."""  # the app's help


class Switch(StrEnum):
    """Switching methods of ``run --switch`` (typer needs an Enum; the names are :class:`Method`'s)."""

    learned = Method.LEARNED
    oracle = Method.ORACLE
    baseline = Method.BASELINE


RESUMABLE = ": finished runs are kept; run the same command again to go on"
"""What an interrupted ``record`` or ``campaign`` says after "interrupted"."""


def _fail(exc: BlendctlError) -> typer.Exit:
    _error(_message(exc))
    return typer.Exit(2)


def _message(exc: BlendctlError) -> str:
    """What the user reads: a recipe's problems as ``file:line: field: message`` lines."""
    if not isinstance(exc, RecipeError):
        return printable(str(exc))
    lines = [f"{exc.path}: invalid recipe"]
    for where, what in exc.problems:
        line, field = _line_and_field(where)
        lines.append(f"{exc.path}:{line}: {field}{what}" if line else f"{exc.path}: {field}{what}")
    return printable("\n".join(lines))


def _line_and_field(where: str) -> tuple[str, str]:
    """``("31", "bos.1.gains: ")`` of ``bos.1.gains (line 31)``, ``("4:7", "")`` of ``line 4,
    column 7``, ``("", "bos.1: ")`` of a field without a line, ``("", "")`` of ``<file>``."""
    head, sep, tail = where.rpartition(" (line ")
    if sep and tail.endswith(")") and tail[:-1].isdigit():
        return tail[:-1], f"{head}: "
    if where.startswith("line "):
        line, _, column = where.removeprefix("line ").partition(", column ")
        if line.isdigit() and (not column or column.isdigit()):
            return line + (f":{column}" if column else ""), ""
    return "", "" if where == "<file>" else f"{where}: "


def _writing(what: str) -> Callable[[OSError], str]:
    """The message of a failed write of ``what``: ``writing WHAT failed: <the OS error>``."""
    return lambda exc: f"writing {what} failed: {exc}"


@contextlib.contextmanager
def _handled(
    interrupted: str | None = None, oserror: Callable[[OSError], str] | None = None
) -> Iterator[None]:
    """Turn what a command's block raises into a message and an exit code: the one place for all.

    A :class:`BlendctlError` prints ``error: <message>`` and exits 2. Ctrl-C prints
    ``interrupted<interrupted>`` and exits 130, where the command says what an interrupt leaves
    (else it passes on). An ``OSError`` prints ``error: <oserror(exc)>`` and exits 2, where the
    command names what it was writing (else it passes on, as does anything else: a bug shows
    its traceback).
    """
    try:
        yield
    except KeyboardInterrupt:
        if interrupted is None:
            raise
        err.print(f"[yellow]interrupted[/]{interrupted}")
        raise typer.Exit(130) from None
    except BlendctlError as exc:
        raise _fail(exc) from None
    except OSError as exc:
        if oserror is None:
            raise
        raise _fail(BlendctlError(oserror(exc))) from None


SETS_HELP = (
    "Recipe override KEY=VALUE (repeatable): a dotted KEY into the recipe, a YAML VALUE, e.g. "
    "bos.1.timeout_s=20 or simulation.randomisation.fixture_offset_m=0.005."
)
"""The help of every ``--set`` (``run``, ``validate``, ``campaign``): one syntax, one code path."""


@app.command()
def validate(
    recipes: Annotated[list[Path], typer.Argument(help="Recipe YAML files to check.")],
    sets: Annotated[list[str] | None, typer.Option("--set", metavar="KEY=VALUE", help=SETS_HELP)] = None,
) -> None:
    """Check recipe files, naming each problem's file and line.

    With --set, each file is checked with the overrides applied, as run and campaign apply them.
    Exit 2 if any file is invalid.
    """
    from blendctl.recipe import load_with_overrides

    bad = 0
    with_sets = "".join(f" --set {item}" for item in sets or ())
    for path in recipes:
        try:
            recipe, _ = load_with_overrides(path, sets or ())
        except BlendctlError as exc:
            _error(_message(exc))
            bad += 1
            continue
        except OSError as exc:  # the file vanished or became unreadable between two reads
            _error(f"{path}: cannot read the recipe ({exc.strerror or exc})")
            bad += 1
            continue
        out.print(
            f"[green]ok[/] {escape(str(path) + with_sets)}: {escape(recipe.name)} ({len(recipe.bos)} BOs)",
            highlight=False,
            soft_wrap=True,
        )
    if bad:
        if len(recipes) > 1:
            _error(f"{bad} of {len(recipes)} recipes are invalid")
        raise typer.Exit(2)


@app.command("recipes")
def list_recipes() -> None:
    """List the shipped processes and their BO sequences.

    Exit 2 if one is invalid or none is found.
    """
    from blendctl.recipe import load_recipe, recipes_dir

    table = Table(title="shipped processes")
    for col in ("process", "tool, fixture", "BO sequence", "description"):  # fits 80 columns
        table.add_column(col, overflow="fold")
    folder = recipes_dir()
    paths = sorted(folder.glob("*.yaml"))
    if not paths:  # an install without its recipes must not look like a catalogue that is empty
        state = "holds no *.yaml file" if folder.is_dir() else "does not exist"
        _error(f"no shipped recipes: {folder} {state} (blendctl installed without its recipes?)")
        raise typer.Exit(2)
    bad = 0
    for path in paths:
        try:
            r = load_recipe(path)
        except BlendctlError as exc:
            _error(_message(exc))
            bad += 1
            continue
        cells = (r.name, f"{r.tool}\n{r.fixture}", "\n".join(bo.label for bo in r.bos), r.description)
        table.add_row(*map(escape, cells))
    out.print(table)
    if bad:
        raise typer.Exit(2)


@app.command()
def schema(
    target: Annotated[Path | None, typer.Option("--out", help="File to write (default: print it).")] = None,
) -> None:
    """Print the JSON Schema of a recipe, for editors.

    Draft 2020-12: an editor's YAML plugin checks and completes recipe files with it.
    """
    from blendctl.files import write_atomic
    from blendctl.recipe import json_schema

    text = json.dumps(json_schema(), indent=2) + "\n"
    if target is None:
        sys.stdout.write(text)  # not rich: no wrapping, no markup in the descriptions
        return
    with _handled(oserror=_writing(str(target))):
        write_atomic(target, text)
    out.print(f"wrote {escape(str(target))}", highlight=False, soft_wrap=True)


LOG_NAME = "{pos}-{method}-s{seed}.mcap"
"""A run log's name under ``--log-dir``/<recipe name>/: stable, so that a follow-up command can
be copied (``blendctl plot logs/touch/A-oracle-s1.mcap``). A log already there is kept, renamed
by :func:`_keep_earlier`; the name always holds the newest run."""


def _keep_earlier(log: Path) -> Path | None:
    """Rename an existing ``log`` to ``<stem>.<its time, YYYYmmdd-HHMMSS>.mcap`` beside it, so that
    a new run takes the name and nothing is lost; the new name, or None if there was none."""
    if not log.exists():
        return None
    stamp = datetime.fromtimestamp(log.stat().st_mtime).strftime("%Y%m%d-%H%M%S")
    kept, n = log.with_name(f"{log.stem}.{stamp}{log.suffix}"), 1
    while kept.exists():
        n += 1
        kept = log.with_name(f"{log.stem}.{stamp}-{n}{log.suffix}")
    log.rename(kept)
    return kept


def _next_steps(log: str) -> list[str]:
    """The commands to try on a run's log, ready to copy."""
    q = shlex.quote(log)
    steps = [f"blendctl inspect {q}", f"blendctl plot {q}"]
    names = {c.name or getattr(c.callback, "__name__", "") for c in app.registered_commands}
    if "render" in names:  # once the command exists
        steps.append(f"blendctl render {q} --out run.gif")
    return steps


@app.command()
def run(
    process: Annotated[str, typer.Argument(help="Process name (e.g. usb, touch) or a recipe file.")],
    pos: Annotated[str, typer.Option("--pos", help="Execution position: A, B or a training position.")] = "A",
    switch: Annotated[
        Switch | None,
        typer.Option(
            "--switch",
            help="Switching method (default: learned, which needs the recipe's models; oracle uses "
            "the simulator's ground truth and runs only when asked for).",
        ),
    ] = None,
    seed: Annotated[
        int, typer.Option("--seed", min=0, help="Seed of the first trial (>= 0); trial i uses seed + i.")
    ] = 1,
    trials: Annotated[int, typer.Option("--trials", min=1, help="Number of trials.")] = 1,
    sets: Annotated[list[str] | None, typer.Option("--set", metavar="KEY=VALUE", help=SETS_HELP)] = None,
    log_dir: Annotated[
        Path | None,
        typer.Option(
            "--log-dir",
            metavar="DIR",
            help="Folder of the logs: DIR/PROCESS/POS-METHOD-sSEED.mcap (default: logs). A log "
            "already there is kept, renamed with its time.",
            show_default=False,
        ),
    ] = None,
    log: Annotated[
        Path | None,
        typer.Option(
            "--log", metavar="FILE", help="The log file of a single trial (*.mcap), instead of --log-dir."
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object per trial.")] = False,
    models: Annotated[
        Path | None,
        typer.Option(
            "--models",
            help="Folder of the learned models (default: the shipped models/); one the recipe needs "
            "missing there is exit 2, naming it.",
        ),
    ] = None,
) -> None:
    """Run a process on the simulated Panda; one log per trial.

    Prints where each log went and the commands to look at it (inspect, plot).
    """
    from rich.progress import BarColumn, Progress, TaskID, TextColumn, TimeElapsedColumn

    from blendctl.control.kernel_cache import kernels_cached
    from blendctl.recipe import load_with_overrides, models_dir, resolve_process

    with _handled():
        if log is not None and log_dir is not None:
            raise BlendctlError("--log names the log file, --log-dir a folder of logs: give one of them")
        if log is not None and trials > 1:
            raise BlendctlError(f"--log names one log file; --trials {trials} needs --log-dir (one log each)")
        if log is not None and (log.suffix != ".mcap" or log.is_dir()):
            raise BlendctlError(f"--log {log}: a run log is a file whose name ends in .mcap")
        path = resolve_process(process)
        recipe, text = load_with_overrides(path, sets or ())
        try:
            recipe.positions.get(pos)
        except KeyError as exc:
            raise BlendctlError(f"{process}: {exc.args[0]}") from None

    if not kernels_cached():  # a fresh install: the import below compiles them, silent otherwise
        err.print("compiling the control kernels (first run only, about 15 s)...", highlight=False)
    with _handled(interrupted=" before any trial started"):  # Ctrl-C while compiling is clean too
        from blendctl.executor import run_trial
    from blendctl.switching.resolve import resolve_method

    model_dir = models or models_dir()
    remedy = (
        f"{' (--models)' if models else ' (the shipped models)'}; record, label and train them "
        f"(docs/tactile-memory.md), or choose --switch {Method.ORACLE} or {Method.BASELINE}"
    )
    with _handled():
        method = resolve_method(recipe, None if switch is None else Method(switch), model_dir, remedy).value
    from blendctl.files import inside

    root = log_dir or Path("logs")
    folder = log.parent if log is not None else root / recipe.name
    with _handled():
        if log is None:  # the name is a safe file name: proven here (--log is the user's own path)
            inside(root, folder, "--log-dir")
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            option = f"--log {log}" if log is not None else f"--log-dir {log_dir or 'logs'}"
            raise BlendctlError(f"{option}: cannot create the log folder {folder} ({exc.strerror})") from None
    metadata = {"overrides": json.dumps(list(sets))} if sets else None  # as a campaign's logs say
    horizon = sum(bo.timeout_s for bo in recipe.bos)
    results = []
    progress = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[bo]}"),
        TimeElapsedColumn(),
        console=err,
        transient=as_json,
    )
    interrupted = ": the current trial's log was closed with an 'interrupted' event"
    with _handled(interrupted, _writing("the run log")), progress:  # OSError: e.g. a full disk
        for i in range(trials):
            trial_seed = seed + i
            task = progress.add_task(f"{recipe.name} {pos} {method} seed {trial_seed}", total=horizon, bo="")
            log_path = log or inside(
                root, folder / LOG_NAME.format(pos=pos, method=method, seed=trial_seed), "--log-dir"
            )
            kept = _keep_earlier(log_path)
            if kept is not None:
                progress.console.print(
                    f"[yellow]note:[/] kept the earlier {escape(log_path.name)} as {escape(str(kept))}",
                    highlight=False,
                    soft_wrap=True,
                )

            def report(t_s: float, bo: str, task: TaskID = task) -> None:
                progress.update(task, completed=t_s, bo=bo)

            result = run_trial(
                recipe,
                text,
                pos,
                method,
                trial_seed,
                log_path,
                report,
                models_dir=model_dir,
                extra_metadata=metadata,
            )
            progress.update(task, completed=horizon, bo=result.reason)
            results.append(result)
            if as_json:
                _json_line(result.to_json())
    if not as_json:
        table = Table(title=f"{recipe.name} at {pos}, {method} switching")
        for col in ("seed", "outcome", "reason", "duration \\[s]", "tank min \\[J]"):
            table.add_column(col)
        for r in results:
            mark = "[green]success[/]" if r.success else "[red]failure[/]"
            table.add_row(str(r.seed), mark, r.reason, f"{r.duration_s:.3f}", f"{r.tank_min_j:.3f}")
        out.print(table)
        for r in results:  # below the table, whole: a path cut to the terminal's width is no use
            out.print(f"log of seed {r.seed}: {escape(r.log)}", highlight=False, soft_wrap=True)
        n_ok = sum(r.success for r in results)
        out.print(f"{n_ok}/{len(results)} trials succeeded")
        out.print("next:", highlight=False)
        for step in _next_steps(results[-1].log):
            out.print(f"  {escape(step)}", highlight=False, soft_wrap=True)
    if not all(r.success for r in results):
        raise typer.Exit(1)


@app.command()
def record(
    variants: Annotated[list[str], typer.Argument(help="Processes to record (e.g. usb peg-lt).")],
    runs: Annotated[int, typer.Option("--runs", min=1, max=40, help="Successful runs per variant.")] = 20,
    out_dir: Annotated[Path, typer.Option("--out", help="Folder for the recorded logs.")] = Path(
        "logs/train"
    ),
    seed_start: Annotated[
        int | None,
        typer.Option(
            "--seed-start",
            help="First seed of every listed variant (default: each variant its own block: "
            + ", ".join(f"{name} {start}" for name, start in RECORD_SEED_BLOCKS.items())
            + ", another recipe one derived from its name). Its 3 x --runs seeds may not meet the "
            f"evaluation ({EVALUATION_SEEDS.start}-{EVALUATION_SEEDS.stop - 1}) or tuning "
            f"({TUNING_SEEDS.start}-{TUNING_SEEDS.stop - 1}) seeds.",
            show_default=False,
        ),
    ] = None,
    workers: Annotated[
        int, typer.Option("--workers", min=1, help="Worker processes, shared by all variants.")
    ] = min(2, os.cpu_count() or 1),
    disturbed: Annotated[
        bool,
        typer.Option(
            "--disturbed",
            help="Push the tool (even attempts) or bump the fixture (odd ones) during every BO a "
            "detector decides, from seeds 500 into the variant's block: runs that teach the "
            "detectors what is not their event.",
        ),
    ] = False,
) -> None:
    """Record training runs with the delayed oracle.

    The training data of Sec. III.A: successful runs at the training positions. Resumable: run
    the same command again after Ctrl-C or a crash; finished runs are kept and noted failures
    skipped. The first --runs successes in attempt order are kept, whatever the workers.
    """
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TaskID,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from blendctl.experiments.record import RecordState, record_variants

    started = time.monotonic()
    progress = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[attempts]} attempts, {task.fields[failed]} failed"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        TextColumn("{task.fields[last]}"),
        console=err,
        disable=not err.is_terminal,
    )
    bars: dict[str, TaskID] = {}

    def report(state: RecordState, line: str) -> None:
        if state.variant not in bars:  # its first report: what earlier invocations left
            bars[state.variant] = progress.add_task(
                f"record {state.variant}",
                total=state.target,
                completed=state.successes,
                attempts=0,
                failed=0,
                last="",
            )
        progress.update(
            bars[state.variant],
            completed=state.successes,
            attempts=state.attempts,
            failed=state.failed,
            last=line,
        )
        if not err.is_terminal:  # a log file or CI: one plain line per attempt instead of the live bars
            err.print(
                f"[{state.variant} {state.successes}/{state.target}] {state.attempts} attempts, "
                f"{state.failed} failed, {time.monotonic() - started:.0f} s: {line}",
                highlight=False,
                markup=False,
                soft_wrap=True,
            )

    with _handled(RESUMABLE, _writing(f"the recorded logs under {out_dir}")), progress:
        summaries = record_variants(variants, runs, out_dir, workers, seed_start, report, disturbed)
    table = Table(title=f"recorded under {escape(str(out_dir))}")
    for col in ("variant", "successes", "attempts", "failed", "kept from before", "seeds"):
        table.add_column(col)
    for s in summaries:
        seeds = f"{s.seed_start}-{s.seed_start + s.attempts - 1}"
        table.add_row(s.variant, str(s.successes), str(s.attempts), str(s.failed), str(s.kept), seeds)
    out.print(table)
    out.print(f"wall time {time.monotonic() - started:.1f} s ({workers} workers)", highlight=False)


@app.command()
def inspect(
    log: Annotated[Path, typer.Argument(help="An MCAP run log.")],
    as_json: Annotated[
        bool,
        typer.Option(
            "--json",
            help="Print one JSON object: the summary (steps, events, outcome) and the whole metadata.",
        ),
    ] = False,
    allow_truncated: Annotated[
        bool,
        typer.Option(
            "--allow-truncated", help="Summarise what is readable of a truncated log (a killed run)."
        ),
    ] = False,
) -> None:
    """Summarise a run log: metadata, events, outcome.

    Each event names its BO and, where it says, its cause: what ended a BO (detector,
    threshold, true_end, pose_reached, risen_above, settled), a recovery's or a failure's reason.
    """
    from blendctl.runlog import read_run, summarize
    from blendctl.timeline import event_rows

    with _handled():
        run = read_run(log, allow_truncated=allow_truncated)
    summary = summarize(run) | {"events": event_rows(run)}  # each with its BO and cause
    if as_json:
        _json_line(summary | {"metadata": run.metadata})
        return
    out.print(f"run log {escape(str(log))}", highlight=False, soft_wrap=True)  # whole, not cut to a title
    table = Table(show_header=False)
    table.add_column("key")
    table.add_column("value", overflow="fold")
    for key in ("n_steps", "duration_s", "outcome", "reason", "n_events", "truncated"):
        table.add_row(key, escape(str(summary.get(key))))
    meta = run.metadata
    for key in ("process", "position", "method", "seed", "code_version", "bo_labels"):
        table.add_row(key, escape(meta.get(key, "")))
    out.print(table)
    events = Table(title="events")
    events.add_column("t \\[s]", justify="right")
    for col in ("kind", "BO", "cause"):
        events.add_column(col, overflow="fold")
    for ev in summary["events"]:
        t = ev["t_s"]
        when = f"{t:.3f}" if isinstance(t, (int, float)) else "?"
        events.add_row(when, *(escape(str(ev[k] or "")) for k in ("kind", "bo", "cause")))
    out.print(events)


@app.command()
def train(
    models: Annotated[
        list[str] | None,
        typer.Argument(help="Table II models to train (default: all six).", show_default=False),
    ] = None,
    logs: Annotated[
        Path, typer.Option("--logs", help="Folder of labelled MCAP logs (searched recursively).")
    ] = Path("logs"),
    out_dir: Annotated[
        Path,
        typer.Option(
            "--out",
            help="Folder for the NAME.safetensors + NAME.json; run and campaign use them with "
            "--models DIR. The shipped models/ only with --overwrite-shipped.",
        ),
    ] = Path("models-trained"),
    overwrite_shipped: Annotated[
        bool,
        typer.Option("--overwrite-shipped", help="Allow --out to be the shipped models/ folder."),
    ] = False,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the windows and weights.")] = 0,
    budget_s: Annotated[
        float | None,
        typer.Option("--budget-s", min=1.0, help="Wall time per model on the workers [s] (default: 140)."),
    ] = None,
    max_runs: Annotated[
        int | None,
        typer.Option("--max-runs", min=2, help="Runs per model at most (default: 40, the paper's count)."),
    ] = None,
    workers: Annotated[
        int | None, typer.Option("--workers", min=1, help="Training processes at once (default: 2).")
    ] = None,
    transform: Annotated[
        str | None,
        typer.Option("--transform", help="Input transform: relative (default) or absolute (the raw PQMs)."),
    ] = None,
    stride: Annotated[
        int | None,
        typer.Option(
            "--stride",
            help="The LSTM sees every N-th sample of the 500-sample window (default: 1, the paper's 1 kHz; "
            "N must divide 500).",
        ),
    ] = None,
) -> None:
    """Train the BiLSTM detectors on labelled logs.

    Leaves one training position out at a time to choose the epoch and to measure transfer, and
    writes the models to --out (default: models-trained/, never the shipped models/ unless
    --overwrite-shipped).
    """
    from rich.progress import BarColumn, Progress, TaskID, TextColumn, TimeElapsedColumn

    from blendctl.memory.features import DEFAULT_TRANSFORM, TRANSFORMS
    from blendctl.memory.model import DEFAULT_STRIDE, check_stride
    from blendctl.memory.train import (
        DEFAULT_BUDGET_S,
        MAX_RUNS_PER_MODEL,
        WORKERS,
        EpochStats,
        TrainConfig,
        train_models,
    )
    from blendctl.recipe import models_dir

    shipped = models_dir()
    if not overwrite_shipped and out_dir.resolve() == shipped.resolve():
        raise _fail(
            BlendctlError(
                f"--out {out_dir} is the shipped models folder ({shipped}): choose another --out "
                "(e.g. models-trained), or pass --overwrite-shipped to replace them"
            )
        )
    if transform is not None and transform not in TRANSFORMS:
        raise _fail(BlendctlError(f"--transform {transform!r}: choose one of {', '.join(TRANSFORMS)}"))
    if stride is not None:
        try:
            check_stride(stride)
        except ValueError as exc:
            raise _fail(BlendctlError(f"--stride {stride}: {exc}")) from None
    config = TrainConfig(
        seed=seed,
        budget_s=budget_s or DEFAULT_BUDGET_S,
        max_runs=max_runs or MAX_RUNS_PER_MODEL,
        workers=workers or WORKERS,
        transform=transform or DEFAULT_TRANSFORM,
        stride=DEFAULT_STRIDE if stride is None else stride,
    )
    progress = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(),
        console=err,
    )
    tasks: dict[tuple[str, str], TaskID] = {}

    def note(msg: str) -> None:
        progress.console.print(f"[yellow]note:[/] {escape(msg)}", highlight=False, soft_wrap=True)

    def on_epoch(s: EpochStats) -> None:
        key = (s.model, s.job)
        if key not in tasks:
            label = f"{s.model} {'final' if s.job == 'all' else 'without ' + s.job}"
            tasks[key] = progress.add_task(label, total=s.max_epochs, info="")
        info = f"epoch {s.epoch}/{s.max_epochs}  train {s.train_loss:.4f}"
        if s.val_loss is not None:
            info += f"  held-out {s.val_loss:.4f}  early {s.early}  missed {s.misses}"
        progress.update(tasks[key], completed=s.epoch, total=s.max_epochs, info=info)

    with (
        _handled(
            ": models finished before the interrupt were written",
            lambda exc: f"--out {out_dir}: cannot write the model files ({exc})",
        ),
        progress,
    ):
        written = train_models(logs, out_dir, models or None, config, note=note, progress=on_epoch)

    for table in train_tables([summary.to_json() for _, summary in written], seed, out_dir):
        out.print(table)
    out.print(
        "Δt: fire time minus true end, each run replayed at the recipe's detector rate by the fold "
        "that did not train at its position"
    )
    out.print(f"next: blendctl run PROCESS --models {escape(shlex.quote(str(out_dir)))}", highlight=False)


def train_tables(sidecars: list[dict[str, Any]], seed: int, out_dir: Path) -> tuple[Table, Table]:
    """``train``'s two tables, training and replay, from the models' sidecars (``NAME.json``):
    two, so that each stays readable at 80 columns."""

    def ms(v: float | None) -> str:
        return "-" if v is None else f"{1e3 * v:.0f}"

    training = Table(title=f"trained detectors (seed {seed}), written to {escape(str(out_dir))}")
    for col in ("model", "runs", "positions", "epoch (of)", "held-out loss", "time \\[s]"):
        training.add_column(col, justify="left" if col == "model" else "right")
    replay = Table(title="leave-one-position-out replay at the chosen epoch")
    for col in ("model", "fired", "early", "missed", "Δt median \\[ms]", "Δt p95 \\[ms]"):
        replay.add_column(col, justify="left" if col == "model" else "right")
    for side in sidecars:
        data, tr, val, det = side["training_data"], side["training"], side["validation"], side["detector"]
        chance = " (chance!)" if val["near_chance"] else ""
        loss = "-" if val["loss"] is None else f"{val['loss']:.3f}{chance}"
        training.add_row(
            side["model"],
            str(data["selected_of"]),
            str(len(data["positions"])),
            f"{tr['chosen_epoch']} ({tr['epochs_run']})",
            loss,
            f"{tr['training_time_s']:.0f}",
        )
        replay.add_row(
            side["model"],
            f"{det['fired']}/{det['n_segments']}",
            str(det["early"]),
            str(det["misses"]),
            ms(det["delay_median_s"]),
            ms(det["delay_p95_s"]),
        )
    return training, replay


@app.command()
def label(
    logs: Annotated[list[Path], typer.Argument(help="MCAP run logs, or folders searched for *.mcap.")],
) -> None:
    """Label each BO's end in run logs from their signals.

    Writes <log>.labels.json beside each log. Where a log holds the simulator's true ends,
    prints how far each label is from them, and a summary per BO kind across the logs. Exit 2
    if any log could not be labelled.
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from blendctl.memory.label import error_stats, label_run, write_labels
    from blendctl.runlog import read_run
    from blendctl.timeline import find_logs

    paths: list[Path] = []
    for p in logs:
        paths += find_logs(p) if p.is_dir() else [p]
    if not paths:
        _error("no *.mcap logs found")
        raise typer.Exit(2)
    done, failed = [], []
    progress = Progress(
        TextColumn("labelling"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[log]}"),
        TimeElapsedColumn(),
        console=err,
        transient=True,
        disable=len(paths) < 2,
    )
    with progress:
        task = progress.add_task("label", total=len(paths), log="")
        for path in paths:
            progress.update(task, log=path.name)
            try:
                labels = label_run(read_run(path))
                written = write_labels(path, labels)
                done.append((path, written, labels))
            except BlendctlError as exc:
                failed.append(str(exc).splitlines()[0])
            except OSError as exc:
                failed.append(f"{path}: cannot write the labels file ({exc.strerror or exc})")
            progress.advance(task)
    for path, written, labels in done:
        table = Table(title=escape(str(path)), caption=escape(f"labels: {written}"))
        for col in ("BO", "kind", "how", "label \\[s]", "truth \\[s]", "error \\[ms]"):
            table.add_column(col, justify="left" if col in ("kind", "how") else "right")
        for b in labels.bos:
            e = b.error_s
            table.add_row(
                str(b.index),
                b.kind,
                b.method,
                f"{b.label_s:.3f}",
                "" if b.true_end_s is None else f"{b.true_end_s:.3f}",
                "" if e is None else f"{e * 1e3:+.0f}",
            )
        out.print(table)
    stats = error_stats(labels for _, _, labels in done)
    if stats:
        summary = Table(title=f"labels against the true ends, {len(done)} logs")
        for col in ("kind", "n", "median |error| \\[ms]", "p95 \\[ms]", "<= 20 ms", "<= 50 ms"):
            summary.add_column(col, justify="left" if col == "kind" else "right")
        for s in stats:
            summary.add_row(
                s.kind,
                str(s.n),
                f"{s.median_ms:.1f}",
                f"{s.p95_ms:.1f}",
                f"{100 * s.within_20ms:.0f} %",
                f"{100 * s.within_50ms:.0f} %",
            )
        out.print(summary)
    for msg in failed:
        _error(msg)
    if failed:
        if len(paths) > 1:
            _error(f"{len(failed)} of {len(paths)} logs could not be labelled")
        raise typer.Exit(2)


@app.command()
def campaign(
    trials: Annotated[
        int, typer.Option("--trials", min=1, help="Trials per variant, position and method.")
    ] = 10,
    variants: Annotated[
        list[str] | None,
        typer.Option(
            "--variants", help="Processes, comma-separated or repeated (default: the paper's five)."
        ),
    ] = None,
    positions: Annotated[
        str, typer.Option("--positions", help="Execution positions, comma-separated.")
    ] = ",".join(EVALUATION_POSITIONS),
    methods: Annotated[
        str,
        typer.Option(
            "--methods", help=f"Switching methods, comma-separated ({', '.join(CAMPAIGN_METHODS)})."
        ),
    ] = ",".join(DEFAULT_CAMPAIGN_METHODS),
    workers: Annotated[int, typer.Option("--workers", min=0, help="Worker processes (0: one per CPU).")] = 0,
    out_dir: Annotated[Path, typer.Option("--out", help="Campaign folder (logs, results).")] = Path(
        "logs/campaign"
    ),
    seed_start: Annotated[
        int, typer.Option("--seed-start", min=0, help="Seed of the first trial (evaluation seeds 1-10).")
    ] = 1,
    sets: Annotated[
        list[str] | None,
        typer.Option(
            "--set",
            metavar="KEY=VALUE",
            help=SETS_HELP + " Applied to every variant.",
        ),
    ] = None,
    backend: Annotated[str, typer.Option("--backend", help="local (process pool) or dask.")] = "local",
    address: Annotated[
        str | None, typer.Option("--address", help="Dask scheduler address (default: start a local cluster).")
    ] = None,
    models: Annotated[
        Path | None,
        typer.Option(
            "--models",
            help="Folder of the learned models (default: the shipped models/); with --methods learned, "
            "one a variant needs missing there is exit 2, naming it.",
        ),
    ] = None,
) -> None:
    """Run the paper's protocol: variants x positions x methods.

    Every cell on the same seeds (Sec. III). Resumable: run the same command again after Ctrl-C
    or a crash and only the missing runs run. Then `blendctl report OUT`.
    """

    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from blendctl.experiments.campaign import CampaignSpec, parse_list, run_campaign

    spec = CampaignSpec(
        variants=parse_list(variants) if variants else PAPER_VARIANTS,
        positions=parse_list(positions),
        methods=parse_list(methods),
        trials=trials,
        seed_start=seed_start,
        overrides=tuple(sets or ()),
        models_dir=str(models.resolve()) if models else None,
    )
    n_workers = workers or os.cpu_count() or 1
    progress = Progress(
        TextColumn("campaign"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[ok]} ok"),
        TextColumn("RTF {task.fields[rtf]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        TextColumn("{task.fields[last]}"),
        console=err,
        disable=not err.is_terminal,
    )
    bar = progress.add_task("campaign", total=None, ok=0, rtf="-", last="starting workers")

    def report(state: CampaignState, line: str) -> None:
        wall = time.monotonic() - state.started
        rtf = "-"
        if state.loop_wall_s:
            rtf = f"{state.sim_s / state.loop_wall_s:.1f}x/run, {state.sim_s / wall:.1f}x total"
        progress.update(bar, total=state.total, completed=state.done, ok=state.successes, rtf=rtf, last=line)
        if not err.is_terminal:  # a log file or CI: one plain line per run instead of the live bar
            err.print(
                printable(
                    f"[{state.done}/{state.total}] {state.successes} ok, {wall:.0f} s, RTF {rtf}: {line}"
                ),
                highlight=False,
                markup=False,
                soft_wrap=True,
            )

    with _handled(RESUMABLE, _writing(f"the campaign folder {out_dir}")), progress:
        state = run_campaign(spec, out_dir, n_workers, backend, address, report)
    wall = time.monotonic() - state.started
    out.print(
        f"{state.done}/{state.total} runs done ({state.kept} kept from before), {state.successes} successes, "
        f"{wall:.0f} s; next: blendctl report {escape(str(out_dir))}",
        highlight=False,
        soft_wrap=True,
    )
    for name, why in state.broken:  # kept results whose logs were broken: run again above
        err.print(f"[yellow]ran again[/] {escape(name)}: {escape(why)}", highlight=False, soft_wrap=True)
    for name, msg in state.errors:
        _error(f"run {name} raised: {msg}")
    if state.errors:
        _error(f"{len(state.errors)} runs raised; run the same command again to retry them")
        raise typer.Exit(1)


@app.command()
def report(
    folder: Annotated[Path, typer.Argument(help="A campaign folder, or any folder of run logs.")],
    out_dir: Annotated[
        Path | None,
        typer.Option("--out", help="Where to write report.md, CSV, JSON, PNG (default: FOLDER/report)."),
    ] = None,
    version: Annotated[
        str | None,
        typer.Option("--code-version", help="Count only logs of this code version (default: most logs')."),
    ] = None,
    plots: Annotated[bool, typer.Option("--plots/--no-plots", help="Write the PNG plots.")] = True,
) -> None:
    """Rebuild a campaign's report from its logs alone.

    Success rates (Wilson 95 % CIs), Table III, tank, failures, speed. Logs that cannot count
    (corrupt, truncated, interrupted, another code version) are skipped and named; exit 2 when
    nothing usable is left, or when learned runs of different models (by their files' SHA-256)
    would be pooled.
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from blendctl.experiments.report import build_report, collect, terminal_tables, write_report

    progress = Progress(
        TextColumn("reading logs"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err,
        transient=True,
        disable=not err.is_terminal,
    )
    bar = progress.add_task("read", total=None)
    with _handled(oserror=_writing("the report")):
        with progress:
            coll = collect(folder, version, lambda i, n: progress.update(bar, completed=i, total=n))
        rep = build_report(coll)
        written = write_report(rep, out_dir or folder / "report", plots)
    for table in terminal_tables(rep):
        out.print(table)
    for s in rep.skipped:
        err.print(f"[yellow]skipped[/] {escape(s.log)}: {escape(s.why)}", highlight=False, soft_wrap=True)
    out.print(
        f"{rep.n_runs} runs of code version {escape(rep.code_version)} counted"
        + (f", {len(rep.skipped)} logs skipped" if rep.skipped else "")
        + f"; wrote {len(written)} files to {escape(str(written[0].parent))}",
        highlight=False,
        soft_wrap=True,
    )


@app.command()
def plot(
    log: Annotated[Path, typer.Argument(help="An MCAP run log (a truncated one plots too).")],
    png: Annotated[Path | None, typer.Option("--out", help="PNG to write (default: beside the log).")] = None,
) -> None:
    """Plot a run log: weights, energies, tank, detector.

    Fig. 4 / Fig. 5 of the paper for one run: blend weights, E_KE, E_PE, the tank's energy, the
    detector, and the BO marks (each BO end labelled by its cause).
    """
    from blendctl.experiments.plot import plot_run

    target = png or log.with_suffix(".png")
    with _handled():
        written = plot_run(log, target)
    out.print(f"wrote {escape(str(written))}", highlight=False, soft_wrap=True)


_VIDEO = VideoOptions()
"""``render``'s defaults (:mod:`blendctl.experiments.render_options`)."""


@app.command()
def render(
    log: Annotated[Path, typer.Argument(help="An MCAP run log (a truncated one renders what is readable).")],
    video: Annotated[
        Path | None,
        typer.Option("--out", help="Video to write, .gif or .mp4 (default: beside the log, .gif)."),
    ] = None,
    fps: Annotated[int, typer.Option("--fps", help="Frames per second of video (1-60).")] = _VIDEO.fps,
    width: Annotated[
        int, typer.Option("--width", help="Frame width [px] (even for .mp4).")
    ] = _VIDEO.width_px,
    height: Annotated[
        int, typer.Option("--height", help="Frame height [px] (even for .mp4).")
    ] = _VIDEO.height_px,
    speed: Annotated[
        float, typer.Option("--speed", help="Simulated seconds per second of video (2: twice as fast).")
    ] = _VIDEO.speed,
    max_seconds: Annotated[
        float | None, typer.Option("--max-seconds", help="Longest video [s] (default: the whole run).")
    ] = _VIDEO.max_seconds,
    distance: Annotated[
        float, typer.Option("--distance", help="Camera distance from the tool tip [m].")
    ] = _VIDEO.distance_m,
) -> None:
    """Replay a run log in MuJoCo offscreen as a GIF or MP4.

    Each frame shows the arm at its logged joint angles, the fixture at its true pose, the current
    BO and the blend weights.
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    target = video or log.with_suffix(".gif")
    options = VideoOptions(fps, width, height, speed, max_seconds, distance)
    progress = Progress(
        TextColumn("render"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err,
        transient=True,
    )
    with _handled(" before the video was written", _writing(f"the video {target}")):
        options.check(check_video_path(target))  # before the log is read or OpenGL looked for
        from blendctl.experiments.render import render_run

        with progress:
            task = progress.add_task("render", total=None)
            result = render_run(
                log, target, options, lambda done, total: progress.update(task, completed=done, total=total)
            )
    size_mb = result.path.stat().st_size / 1e6
    out.print(
        f"wrote {escape(str(result.path))} ({result.frames} frames, {result.width_px}x{result.height_px} at "
        f"{result.fps} fps, {size_mb:.1f} MB; MUJOCO_GL={result.gl_backend or 'unset'})",
        highlight=False,
        soft_wrap=True,
    )


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":
    main()
