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

import json
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from blendctl import code_version
from blendctl import recipe as rc
from blendctl.errors import BlendctlError
from blendctl.experiments.backends import BACKENDS, open_backend
from blendctl.experiments.locks import folder_lock
from blendctl.experiments.tasks import RunOutput, RunTask
from blendctl.files import write_atomic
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
    remedy = f" for --methods {learned}; train them (README: tactile memory) or leave {learned} out"

    models = Path(spec.models_dir) if spec.models_dir else rc.models_dir()
    meta = {"overrides": json.dumps(list(spec.overrides))}
    tasks: list[RunTask] = []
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
        for pos in spec.positions:
            for method in spec.methods:
                for seed in spec.seeds:
                    tasks.append(
                        RunTask(recipe.name, pos, method, seed, effective, str(path), spec.models_dir, meta)
                    )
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
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or "success" not in data or "code_version" not in data:
        return None
    return data


def _check_campaign_file(out: Path, spec: CampaignSpec, version: str) -> str:
    """Write or update ``campaign.json``; return the campaign id.

    Raises:
        BlendctlError: The folder holds a campaign with other overrides (their runs must not mix).
    """
    path = out / CAMPAIGN_FILE
    now = datetime.now(UTC).isoformat(timespec="seconds")
    old: dict[str, Any] | None = None
    if path.exists():
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise BlendctlError(
                f"{path}: not a readable campaign file ({exc}); remove it or use another --out"
            ) from None
        if not isinstance(old, dict) or "id" not in old:
            raise BlendctlError(f"{path}: not a blendctl campaign file; use another --out")
        spec_before = old.get("spec")
        before: dict[str, Any] = spec_before if isinstance(spec_before, dict) else {}
        settings = {"overrides": ("--set", list(spec.overrides)), "models_dir": ("--models", spec.models_dir)}
        for key, (option, mine) in settings.items():
            theirs = before.get(key, [] if key == "overrides" else None)
            if theirs != mine:
                raise BlendctlError(
                    f"{out} holds a campaign with {option} {theirs or '(none)'}, not {mine or '(none)'}: "
                    "runs under other settings must not mix; use another --out"
                )
    entry = {"at": now, "code_version": version, "spec": asdict(spec)}
    data = {
        "id": old["id"] if old else uuid.uuid4().hex[:12],
        "created": old["created"] if old else now,
        "spec": asdict(spec),
        "code_version": version,
        "invocations": [*(old.get("invocations", []) if old else []), entry],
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
            if old is not None and old["code_version"] == version and log_path(out, task).exists():
                state.done += 1
                state.kept += 1
                state.successes += bool(old["success"])
            else:
                pending.append(task)
        if progress is not None:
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
        "code_version": version,
        "recipe_source": task.source,
        "overrides": json.loads(task.metadata.get("overrides", "[]")),
    }
    write_atomic(result_path(out, task), json.dumps(result, indent=2).encode(), scratch)


def parse_list(value: str | Sequence[str]) -> tuple[str, ...]:
    """``"A,B"`` or ``["A", "B,C"]`` as ``("A", "B", "C")`` (comma- or option-separated lists)."""
    items = [value] if isinstance(value, str) else list(value)
    return tuple(p.strip() for item in items for p in item.split(",") if p.strip())
