"""The paper's protocol as one campaign (Sec. III.B-C): variants x positions x methods x seeds.

Every method runs on the same seed list (``seed_start .. seed_start + trials - 1``, the
evaluation seeds 1-10 by default), so the methods meet the same worlds. Runs are independent
and go to worker processes (:mod:`blendctl.experiments.backends`); only this process writes
into the campaign folder:

    OUT/campaign.json                          what was asked for (spec, overrides, code version)
    OUT/runs/<variant>/<pos>-<method>-s<seed>.mcap   the run's log
    OUT/runs/<variant>/<pos>-<method>-s<seed>.json   its result, written after the log

A worker writes its log to a scratch file of its own and hands the bytes back with the result;
the log and then the result are moved into place atomically (:func:`blendctl.files.write_atomic`).
A run counts as done when its result file exists and names this code version, so an interrupted
campaign (Ctrl-C, a killed parent or worker) run again keeps what finished, redoes what had not
(its log is overwritten) and counts nothing twice. Results from another code version are redone, so a
campaign folder never mixes versions. One campaign writes a folder at a time (``.lock``).
"""

from __future__ import annotations

import hashlib
import json
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from blendctl import code_version
from blendctl import recipe as rc
from blendctl.errors import BlendctlError, LogError
from blendctl.experiments.backends import BACKENDS, open_backend
from blendctl.experiments.locks import folder_lock
from blendctl.experiments.tasks import RunOutput, RunTask
from blendctl.files import inside, read_json, write_atomic
from blendctl.runlog import read_outcome
from blendctl.vocabulary import (
    CAMPAIGN_METHODS,
    DEFAULT_CAMPAIGN_METHODS,
    EVALUATION_POSITIONS,
    EVALUATION_SEEDS,
    PAPER_VARIANTS,
    Method,
)

CAMPAIGN_FILE = "campaign.json"
RUNS_DIR = "runs"
PARTIAL_DIR = ".partial"


@dataclass(frozen=True)
class CampaignSpec:
    """What a campaign runs.

    Attributes:
        variants: Process names (shipped recipes) or recipe files.
        positions: Execution positions (A, B or training positions).
        methods: Switching methods, each on the same seeds.
        trials: Trials per variant, position and method.
        seed_start: Seed of the first trial; trial i uses ``seed_start + i``.
        overrides: ``KEY=VALUE`` recipe overrides applied to every variant.
        models_dir: Learned switching's models (``None``: the shipped ones).
    """

    variants: tuple[str, ...] = PAPER_VARIANTS
    positions: tuple[str, ...] = EVALUATION_POSITIONS
    methods: tuple[str, ...] = DEFAULT_CAMPAIGN_METHODS
    trials: int = len(EVALUATION_SEEDS)
    seed_start: int = EVALUATION_SEEDS.start
    overrides: tuple[str, ...] = ()
    models_dir: str | None = None

    @property
    def seeds(self) -> list[int]:
        """The seed list every method runs on."""
        return list(range(self.seed_start, self.seed_start + self.trials))


class _SpecEntry(BaseModel):
    """A :class:`CampaignSpec` as ``campaign.json`` stores it (``dataclasses.asdict``)."""

    model_config = ConfigDict(extra="forbid", strict=True)

    variants: list[str] = Field(description="Process names or recipe files.")
    positions: list[str] = Field(description="Execution positions.")
    methods: list[str] = Field(description="Switching methods.")
    trials: int = Field(ge=1, description="Trials per variant, position and method [-].")
    seed_start: int = Field(ge=0, description="Seed of the first trial [-].")
    overrides: list[str] = Field(default_factory=list, description="The --set overrides.")
    models_dir: str | None = Field(None, description="The --models folder (None: the shipped one).")


class _Invocation(BaseModel):
    """One ``blendctl campaign`` that wrote into the folder."""

    model_config = ConfigDict(extra="forbid", strict=True)

    at: str = Field(description="When it started (ISO 8601, UTC).")
    code_version: str = Field(description="The code version it ran.")
    spec: _SpecEntry = Field(description="What it asked for.")


class CampaignFile(BaseModel):
    """``OUT/campaign.json``: what a campaign folder holds, checked before a campaign writes into it."""

    model_config = ConfigDict(extra="forbid", strict=True)

    id: str = Field(min_length=1, description="The campaign's id, in every one of its logs' metadata.")
    created: str = Field(description="When the first invocation started (ISO 8601, UTC).")
    spec: _SpecEntry = Field(description="The latest invocation's spec.")
    code_version: str = Field(description="The latest invocation's code version.")
    invocations: list[_Invocation] = Field(description="Every invocation, oldest first.")


def read_campaign_file(path: Path) -> CampaignFile:
    """``campaign.json`` at ``path``, validated.

    Raises:
        BlendctlError: It cannot be read, is not JSON, or a key is missing or of the wrong type
            (each named).
    """
    try:
        data = read_json(path)
    except (OSError, ValueError) as exc:
        raise BlendctlError(
            f"{path}: not a readable campaign file ({exc}); remove it or use another --out"
        ) from None
    try:
        return CampaignFile.model_validate(data)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(map(str, e['loc'])) or '<file>'}: {e['msg'].lower()}" for e in exc.errors()[:5]
        )
        raise BlendctlError(
            f"{path}: not a blendctl campaign file ({problems}); remove it or use another --out"
        ) from None


@dataclass
class CampaignState:
    """Where a campaign stands; updated as results arrive."""

    total: int
    done: int = 0
    """Runs with a result (kept from before or finished now)."""
    kept: int = 0
    """Runs finished by an earlier invocation and kept."""
    successes: int = 0
    errors: list[tuple[str, str]] = field(default_factory=list)
    """(run, message) of runs that raised instead of ending; redone by the next invocation."""
    broken: list[tuple[str, str]] = field(default_factory=list)
    """(run, why) of runs with a result whose log is broken (truncated, corrupt, another outcome):
    not kept, run again by this invocation."""
    sim_s: float = 0.0
    """Simulated seconds of the runs finished by this invocation."""
    loop_wall_s: float = 0.0
    """Their control loops' wall-clock seconds (summed over workers)."""
    started: float = field(default_factory=time.monotonic)


Progress = Callable[[CampaignState, str], None]
"""Called after each run with the state and a line about the run."""


def plan(spec: CampaignSpec) -> list[RunTask]:
    """All runs of ``spec``, the overrides applied and every recipe validated first.

    Raises:
        RecipeError: A variant does not exist or an override does not fit one (named).
        BlendctlError: An unknown method or position, no trials, or learned models missing.
    """
    if spec.trials < 1:
        raise BlendctlError(f"--trials must be at least 1, got {spec.trials}")
    if spec.seed_start < 0:
        raise BlendctlError(f"--seed-start must be >= 0, got {spec.seed_start}")
    for name, values in (
        ("variants", spec.variants),
        ("positions", spec.positions),
        ("methods", spec.methods),
    ):
        if not values:
            raise BlendctlError(f"--{name}: give at least one")
        if len(set(values)) != len(values):
            raise BlendctlError(f"--{name}: {', '.join(values)} names one twice")
    unknown = [m for m in spec.methods if m not in CAMPAIGN_METHODS]
    if unknown:
        raise BlendctlError(
            f"--methods: unknown {', '.join(unknown)}; choose from {', '.join(CAMPAIGN_METHODS)}"
        )
    # Here, not at the top: it loads the control kernels (numba), which a report never needs.
    from blendctl.switching.resolve import resolve_method

    learned = Method.LEARNED
    remedy = f" for --methods {learned}; train them (docs/tactile-memory.md) or leave {learned} out"

    models = Path(spec.models_dir) if spec.models_dir else rc.models_dir()
    meta = {"overrides": json.dumps(list(spec.overrides))}
    tasks: list[RunTask] = []
    needed: set[tuple[str, str]] = set()
    for variant in spec.variants:
        path = rc.resolve_process(variant)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise BlendctlError(f"{path}: cannot read the recipe ({exc.strerror or exc})") from None
        rc.load_recipe(path)  # the file's own problems first, with its own line numbers
        recipe, effective = rc.apply_overrides(text, list(spec.overrides), path.name)
        for pos in spec.positions:
            try:
                recipe.positions.get(pos)
            except KeyError as exc:
                raise BlendctlError(f"{recipe.name}: {exc.args[0]}") from None
        for method in spec.methods:  # refuses learned without its models, before anything runs
            resolve_method(recipe, Method(method), models, remedy)
        if learned in spec.methods:  # and with a corrupt one, as `run` does (exit 2, not every run failing)
            needed |= {(bo.termination.learned.model, bo.kind) for bo in recipe.bos if bo.termination.learned}
        for pos in spec.positions:
            for method in spec.methods:
                for seed in spec.seeds:
                    tasks.append(
                        RunTask(recipe.name, pos, method, seed, effective, str(path), spec.models_dir, meta)
                    )
    if needed:
        from blendctl.memory.model import check_models  # torch: only when learned runs are asked for

        check_models(sorted(needed), models)
    names = [(t.variant, t.stem) for t in tasks]
    if len(set(names)) != len(names):
        raise BlendctlError("two --variants are the same process (recipe name); give each once")
    return tasks


def log_path(out: Path, task: RunTask) -> Path:
    """Where ``task``'s log lives in the campaign folder ``out``."""
    return out / RUNS_DIR / task.variant / f"{task.stem}.mcap"


def result_path(out: Path, task: RunTask) -> Path:
    """Where ``task``'s result lives (beside its log)."""
    return out / RUNS_DIR / task.variant / f"{task.stem}.json"


def read_result(path: Path) -> dict[str, Any] | None:
    """A run's result file, or ``None`` if it is missing or not a complete result."""
    try:
        data = read_json(path)
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or not isinstance(data.get("success"), bool):
        return None
    if not isinstance(data.get("code_version"), str) or not isinstance(data.get("reason"), str):
        return None
    return data


def broken_log(out: Path, task: RunTask, result: dict[str, Any]) -> str | None:
    """Why the log of a run with ``result`` cannot be kept, or ``None`` when it can.

    The log must be the file stored with the result (its SHA-256, where the result names it), open,
    and end in the outcome the result states (success and reason): a log truncated or damaged
    after its result was written is found here and run again, not counted by ``report`` as
    missing.
    """
    log = log_path(out, task)
    digest = result.get("log_sha256")
    if isinstance(digest, str):
        try:
            with log.open("rb") as fh:
                actual = hashlib.file_digest(fh, "sha256").hexdigest()
        except OSError as exc:
            return f"cannot read its log ({exc.strerror or exc})"
        if actual != digest:
            return "its log is not the one stored with the result (truncated or changed)"
    try:
        event = read_outcome(log)
    except LogError as exc:
        return str(exc).removeprefix(f"{log}: ")
    success = event["kind"] == "success"
    if success != result["success"] or event.get("reason") != result["reason"]:
        return (
            f"its log ends in {event['kind']} ({event.get('reason')}), the result says "
            f"{'success' if result['success'] else 'failure'} ({result['reason']})"
        )
    return None


def _check_campaign_file(out: Path, spec: CampaignSpec, version: str) -> str:
    """Write or update ``campaign.json``; return the campaign id.

    Raises:
        BlendctlError: The folder holds a campaign with other overrides (their runs must not mix).
    """
    path = out / CAMPAIGN_FILE
    now = datetime.now(UTC).isoformat(timespec="seconds")
    old: CampaignFile | None = None
    if path.exists():
        old = read_campaign_file(path)
        settings = {
            "overrides": ("--set", list(spec.overrides), old.spec.overrides),
            "models_dir": ("--models", spec.models_dir, old.spec.models_dir),
        }
        for option, mine, theirs in settings.values():
            if theirs != mine:
                raise BlendctlError(
                    f"{out} holds a campaign with {option} {theirs or '(none)'}, not {mine or '(none)'}: "
                    "runs under other settings must not mix; use another --out"
                )
    entry = {"at": now, "code_version": version, "spec": asdict(spec)}
    data = {
        "id": old.id if old else uuid.uuid4().hex[:12],
        "created": old.created if old else now,
        "spec": asdict(spec),
        "code_version": version,
        "invocations": [*(old.model_dump()["invocations"] if old else []), entry],
    }
    write_atomic(path, json.dumps(data, indent=2).encode(), out / PARTIAL_DIR)
    return str(data["id"])


def run_campaign(
    spec: CampaignSpec,
    out: Path,
    workers: int,
    backend: str = "local",
    address: str | None = None,
    progress: Progress | None = None,
) -> CampaignState:
    """Run every run of ``spec`` that ``out`` does not hold yet; return where the campaign stands.

    Args:
        spec: What to run.
        out: The campaign folder (created).
        workers: Worker processes (local pool, or a local Dask cluster without ``address``).
        backend: ``local`` (a process pool on this machine) or ``dask`` (distributed).
        address: The distributed scheduler to use (``tcp://host:8786``); ``None`` starts a local one.
        progress: Called after each finished run.

    Raises:
        BlendctlError: Bad spec, an unusable folder, or a backend that cannot start.
        KeyboardInterrupt: Ctrl-C; finished runs are kept, running ones are stopped.
    """
    if backend not in BACKENDS:
        raise BlendctlError(f"--backend: unknown {backend!r}; choose from {', '.join(BACKENDS)}")
    if address is not None and backend == "local":
        raise BlendctlError("--address is for --backend dask; the local pool needs none")
    tasks = plan(spec)
    for task in tasks:  # names are safe file names (the recipe schema); proven here all the same
        inside(out, log_path(out, task), "--out")
    version = code_version()
    try:
        (out / PARTIAL_DIR).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BlendctlError(f"--out {out}: cannot create the campaign folder ({exc.strerror})") from None
    with folder_lock(out, "blendctl campaign"):
        campaign_id = _check_campaign_file(out, spec, version)
        for stale in (out / PARTIAL_DIR).iterdir():  # left by a killed campaign
            stale.unlink()
        state = CampaignState(total=len(tasks))
        pending: list[RunTask] = []
        for task in tasks:
            old = read_result(result_path(out, task))
            why = None if old is None or old["code_version"] != version else broken_log(out, task, old)
            if old is not None and old["code_version"] == version and why is None:
                state.done += 1
                state.kept += 1
                state.successes += bool(old["success"])
            else:
                if why is not None:
                    state.broken.append((f"{task.variant}/{task.stem}", why))
                pending.append(task)
        if progress is not None:
            for name, why in state.broken:
                progress(state, f"{name}: its result is kept no more, {why}; running it again")
            progress(state, f"{state.kept} runs kept, {len(pending)} to run")
        if not pending:
            return state
        pending = [replace(t, metadata={**t.metadata, "campaign_id": campaign_id}) for t in pending]
        with open_backend(backend, workers, address) as engine:
            for task, outcome in engine.run(pending):
                name = f"{task.variant}/{task.stem}"
                if isinstance(outcome, BaseException):
                    state.errors.append((name, f"{type(outcome).__name__}: {outcome}"))
                    line = f"{name}: error ({outcome})"
                else:
                    _store(out, task, outcome, version)
                    result = outcome.result
                    state.done += 1
                    state.successes += bool(result["success"])
                    state.sim_s += float(result["duration_s"])
                    state.loop_wall_s += float(result["loop_wall_s"])
                    line = f"{name}: {result['reason']}"
                if progress is not None:
                    progress(state, line)
        return state


def _store(out: Path, task: RunTask, output: RunOutput, version: str) -> None:
    """Move a finished run into the campaign folder: the log first, then the result naming it."""
    scratch = out / PARTIAL_DIR
    log = log_path(out, task)
    write_atomic(log, output.log_bytes, scratch)
    result = {
        **output.result,
        "log": str(log.relative_to(out)),
        "log_sha256": hashlib.sha256(output.log_bytes).hexdigest(),
        "code_version": version,
        "recipe_source": task.source,
        "overrides": json.loads(task.metadata.get("overrides", "[]")),
    }
    write_atomic(result_path(out, task), json.dumps(result, indent=2).encode(), scratch)


def parse_list(value: str | Sequence[str]) -> tuple[str, ...]:
    """``"A,B"`` or ``["A", "B,C"]`` as ``("A", "B", "C")`` (comma- or option-separated lists)."""
    items = [value] if isinstance(value, str) else list(value)
    return tuple(p.strip() for item in items for p in item.split(",") if p.strip())
