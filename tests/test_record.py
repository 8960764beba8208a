"""``blendctl record`` on the worker pool: the same runs whatever the workers or the finishing
order, resume after SIGKILL, and a seed block of each variant's own.

The real runs record a ``touch`` recipe file made tight (a +/-8 mm uncertain plate height against
a 1.8 s contact timeout, named ``touch-tight``, so it records in a block derived from that name):
some attempts fail, so the first N successes in attempt order are not simply the first N attempts.
"""

from __future__ import annotations

import itertools
import json
import os
import random
import signal
import subprocess
import sys
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

import pytest
from procs import alive, children

from blendctl.experiments.record import (
    MAX_ATTEMPTS_FACTOR,
    MAX_RUNS,
    check_seed_start,
    next_attempts,
    recorded,
    seed_block,
)
from blendctl.recipe import apply_overrides, load_recipe, recipes_dir
from blendctl.runlog import read_run
from blendctl.vocabulary import (
    EVALUATION_SEEDS,
    RECORD_DERIVED_BLOCKS_START,
    RECORD_SEED_BLOCKS,
    SEED_BLOCK_SIZE,
    TUNING_SEEDS,
)

pytestmark = pytest.mark.slow  # every test here runs whole trials (or trains)

NAME = "touch-tight"
OVERRIDES = [f"name={NAME}", "simulation.randomisation.fixture_height_m=0.008", "bos.1.timeout_s=1.8"]
RUNS = 3
ENV = {**os.environ, "COLUMNS": "200"}


# --- the scheduling maths, against a sequential walk --------------------------------------------


def _sequential(successes: list[bool], runs: int) -> list[int]:
    """What one process trying the attempts one after another keeps: the first ``runs`` successes."""
    return [i for i, ok in enumerate(successes) if ok][:runs]


def _simulate(
    successes: list[bool], runs: int, workers: int, decided: dict[int, bool], rng: random.Random
) -> tuple[list[int], list[int]]:
    """Run the scheduler on a fake pool whose runs finish in a random order; (kept, started)."""
    outcomes, running, started = dict(decided), [], []
    while (chosen := recorded(outcomes, runs, len(successes))) is None:
        new = next_attempts(outcomes, running, runs, len(successes))[: workers - len(running)]
        running += new
        started += new
        assert running, "not settled, yet nothing to run"
        # never more running than still needed: s + u <= runs up to the last one running
        assert len(running) + sum(ok for j, ok in outcomes.items() if j < max(running)) <= runs
        done = running.pop(rng.randrange(len(running)))
        outcomes[done] = successes[done]
    assert not running
    return chosen, started


def test_any_workers_and_finishing_order_keep_the_sequential_runs_and_run_nothing_more() -> None:
    rng = random.Random(0)
    for _ in range(2000):
        runs = rng.randint(1, 6)
        limit = MAX_ATTEMPTS_FACTOR * runs
        successes = [rng.random() < rng.choice((0.2, 0.5, 0.9)) for _ in range(limit)]
        # what an interrupted earlier invocation left: some attempts decided, in any places
        decided = {i: successes[i] for i in range(limit) if rng.random() < 0.2}
        expected = _sequential(successes, runs)
        last = expected[-1] if len(expected) == runs else limit - 1
        for workers in (1, 2, 3, 8):
            chosen, started = _simulate(successes, runs, workers, decided, rng)
            assert chosen == expected
            # exactly the attempts a sequential record would have tried, less those already decided
            assert sorted(started) == [i for i in range(last + 1) if i not in decided]


def test_recorded_waits_for_an_earlier_undecided_attempt() -> None:
    assert recorded({1: True, 2: True}, 2, 6) is None  # attempt 0 may still succeed
    assert recorded({0: False, 1: True, 2: True}, 2, 6) == [1, 2]
    assert recorded({0: True, 1: True, 2: True}, 2, 6) == [0, 1]  # a third success is not kept
    assert recorded(dict.fromkeys(range(6), False), 2, 6) == []  # gave up
    assert next_attempts({1: True}, {0}, 2, 6) == []  # 0 running and 1 done: enough if 0 succeeds
    assert next_attempts({0: False, 1: True}, set(), 2, 6) == [2]


# --- seeds ------------------------------------------------------------------------------------


def test_every_variant_records_in_a_seed_block_of_its_own() -> None:
    shipped = {load_recipe(p).name for p in recipes_dir().glob("*.yaml")}
    assert shipped <= set(RECORD_SEED_BLOCKS), "a shipped process without its own seed block"
    blocks = sorted(seed_block(name) for name in shipped | {NAME, "my-process"})
    assert len(set(blocks)) == len(blocks)
    for a, b in itertools.pairwise(blocks):
        assert b - a >= SEED_BLOCK_SIZE  # blocks never overlap
    assert SEED_BLOCK_SIZE >= MAX_ATTEMPTS_FACTOR * MAX_RUNS
    # another recipe's block comes from its name: the same on every machine and run
    derived = RECORD_DERIVED_BLOCKS_START + SEED_BLOCK_SIZE * (zlib.crc32(NAME.encode()) % 1000)
    assert seed_block(NAME) == derived
    assert seed_block(NAME) == 507_000
    for start in blocks:
        check_seed_start(start, MAX_RUNS)  # none reaches an evaluation or tuning seed


def test_a_seed_start_meeting_evaluation_or_tuning_seeds_is_refused() -> None:
    from blendctl.errors import BlendctlError

    check_seed_start(
        EVALUATION_SEEDS.stop, (TUNING_SEEDS.start - EVALUATION_SEEDS.stop) // MAX_ATTEMPTS_FACTOR
    )
    check_seed_start(TUNING_SEEDS.stop, MAX_RUNS)
    for start, runs, what in ((0, 1, "evaluation"), (11, 31, "tuning"), (104, 1, "tuning"), (10, 1, "eval")):
        with pytest.raises(BlendctlError, match=what):
            check_seed_start(start, runs)
    with pytest.raises(BlendctlError, match=">= 0"):
        check_seed_start(-5, 1)


def test_record_cli_refuses_a_bad_seed_start_with_exit_2(tmp_path: Path) -> None:
    for start in ("95", "5", "-3"):
        proc = _cli("record", "touch", "--runs", "3", "--seed-start", start, "--out", str(tmp_path))
        assert proc.returncode == 2, proc.stderr
        assert "--seed-start" in proc.stderr and "Traceback" not in proc.stderr
    assert not list(tmp_path.rglob("*.mcap"))


def test_record_help_names_the_seed_blocks() -> None:
    import typer.main

    from blendctl.cli import app

    command = typer.main.get_command(app).commands["record"]  # type: ignore[attr-defined]
    (option,) = [p for p in command.params if p.name == "seed_start"]
    for name, start in RECORD_SEED_BLOCKS.items():
        assert f"{name} {start}" in option.help
    assert f"{MAX_ATTEMPTS_FACTOR} x --runs" in option.help and "every listed variant" in option.help


# --- real runs --------------------------------------------------------------------------------


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "blendctl.cli", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=ENV)


def _record_cmd(recipe: Path, out: Path, workers: int) -> list[str]:
    cmd = [sys.executable, "-m", "blendctl.cli", "record", str(recipe), "--runs", str(RUNS)]
    return [*cmd, "--workers", str(workers), "--out", str(out)]


@dataclass(frozen=True)
class Left:
    """What a record left in a variant's folder."""

    successes: dict[str, tuple[str, str, list[tuple[str, float]]]]
    """Each success's file name: its outcome kind, reason and events (kind, t [s])."""
    failed_logs: list[str]
    notes: list[str]
    """The lines of failed.jsonl."""

    def attempts(self) -> dict[str, bool]:
        """File name of each decided attempt: whether it succeeded."""
        return {**dict.fromkeys(self.failed_logs, False), **dict.fromkeys(self.successes, True)}


def _folder(out: Path) -> Left:
    folder = out / NAME
    runs = {}
    for log in sorted(folder.glob("*.mcap")):
        run = read_run(log)
        assert run.outcome is not None
        events = [(str(e["kind"]), round(float(e["t_s"]), 6)) for e in run.events]
        runs[log.name] = (str(run.outcome["kind"]), str(run.outcome["reason"]), events)
    notes = folder / "failed.jsonl"
    return Left(
        runs,
        sorted(p.name for p in (folder / "failed").glob("*.mcap")),
        sorted(notes.read_text().splitlines()) if notes.exists() else [],
    )


def _summary_row(stdout: str) -> list[str]:
    line = next(ln for ln in stdout.splitlines() if f" {NAME} " in ln)
    return [c.strip() for c in line.split("│")[1:-1]]


@pytest.fixture(scope="module")
def tight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tight touch recipe as a file of its own."""
    _, text = apply_overrides((recipes_dir() / "touch.yaml").read_text(encoding="utf-8"), OVERRIDES, "touch")
    path = tmp_path_factory.mktemp("recipe") / f"{NAME}.yaml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def reference(tight: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One worker: the attempts run one after another, in attempt order."""
    out = tmp_path_factory.mktemp("rec") / "one"
    proc = subprocess.run(_record_cmd(tight, out, 1), capture_output=True, text=True, timeout=600, env=ENV)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


def test_one_worker_records_the_first_successes_in_attempt_order(reference: Path, tight: Path) -> None:
    left = _folder(reference)
    assert len(left.successes) == RUNS
    assert left.notes, "the tight recipe should make some attempts fail"
    training = list(load_recipe(tight).positions.training)
    start = seed_block(NAME)
    names = [f"{training[i % len(training)]}-s{start + i}.mcap" for i in range(MAX_ATTEMPTS_FACTOR * RUNS)]
    attempts = left.attempts()
    # a prefix of the attempts (position i mod n, seed start + i), nothing skipped, ending on a success
    assert sorted(attempts, key=names.index) == names[: len(attempts)]
    assert attempts[names[len(attempts) - 1]]
    for note in left.notes:
        entry = json.loads(note)
        assert f"{entry['position']}-s{entry['seed']}.mcap" in left.failed_logs
    for kind, _reason, events in left.successes.values():
        assert kind == "success" and "true_end" in {k for k, _ in events}


def test_two_workers_record_the_same_runs_as_one(reference: Path, tight: Path, tmp_path: Path) -> None:
    out = tmp_path / "two"
    proc = subprocess.run(_record_cmd(tight, out, 2), capture_output=True, text=True, timeout=600, env=ENV)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert _folder(out) == _folder(reference)  # same names (positions, seeds), same outcomes and events
    n_failed = len(_folder(reference).notes)
    assert _summary_row(proc.stdout)[:5] == [NAME, str(RUNS), str(RUNS + n_failed), str(n_failed), "0"]
    assert "wall time" in proc.stdout


def test_a_variant_that_keeps_failing_gives_up_and_the_others_finish(tmp_path: Path) -> None:
    hopeless = tmp_path / "hopeless.yaml"
    touch = (recipes_dir() / "touch.yaml").read_text(encoding="utf-8")
    hopeless.write_text(apply_overrides(touch, ["name=hopeless", "bos.1.timeout_s=0.2"], "touch")[1])
    out = tmp_path / "out"
    proc = _cli("record", str(hopeless), "touch", "--runs", "1", "--out", str(out))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    start = seed_block("hopeless")
    assert f"hopeless: only 0 successful runs in {MAX_ATTEMPTS_FACTOR} attempts" in proc.stderr
    assert f"(seeds {start}-{start + MAX_ATTEMPTS_FACTOR - 1})" in proc.stderr
    assert len((out / "hopeless" / "failed.jsonl").read_text().splitlines()) == MAX_ATTEMPTS_FACTOR
    assert not list((out / "hopeless").glob("*.mcap"))
    assert [p.name for p in (out / "touch").glob("*.mcap")] == [f"T1-s{RECORD_SEED_BLOCKS['touch']}.mcap"]


def test_record_killed_mid_way_and_run_again_counts_nothing_twice(
    reference: Path, tight: Path, tmp_path: Path
) -> None:
    out = tmp_path / "killed"
    folder = out / NAME
    proc = subprocess.Popen(
        _record_cmd(tight, out, 2), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    deadline = time.monotonic() + 300
    workers: list[int] = []
    while not (list(folder.glob("*.mcap")) or list(folder.glob("failed/*.mcap"))):
        assert proc.poll() is None, proc.communicate()[1][-2000:]
        assert time.monotonic() < deadline, "the record made no progress"
        workers = children(proc.pid) or workers
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=120)
    assert proc.returncode == -signal.SIGKILL
    before = _folder(out)
    decided = len(before.attempts())
    total = RUNS + len(_folder(reference).notes)
    assert 1 <= decided < total, "the kill should land mid-record"
    end = time.monotonic() + 15  # the workers do not outlive their record
    while any(alive(p) for p in workers) and time.monotonic() < end:
        time.sleep(0.2)
    assert not [p for p in workers if alive(p)]
    (folder / ".partial" / "T1-s1.mcap.99.tmp").write_bytes(b"half a file")  # as a kill mid-write leaves

    again = subprocess.run(_record_cmd(tight, out, 2), capture_output=True, text=True, timeout=600, env=ENV)
    assert again.returncode == 0, again.stderr[-3000:]
    assert _folder(out) == _folder(reference)
    assert not any((folder / ".partial").iterdir())
    row = _summary_row(again.stdout)
    assert row[1:5] == [str(RUNS), str(total), str(total - RUNS), str(decided)]  # kept, not redone
    notes = (folder / "failed.jsonl").read_text().splitlines()
    assert len(notes) == len(set(notes)) == total - RUNS


def test_a_disturbed_recording_pushes_or_bumps_every_bo_a_detector_decides() -> None:
    """Every shipped process: the pushed recipe pushes once during each BO a detector decides
    (and the screw's search), the bumped one shifts the fixture during each search and insertion;
    both validate, and the disturbed seeds lie apart from the undisturbed ones."""
    from blendctl.experiments.record import (
        BUMPED_KINDS,
        DISTURBED_SEED_OFFSET,
        MAX_ATTEMPTS_FACTOR,
        MAX_RUNS,
        PUSHED_KINDS,
        disturbed_recipes,
    )
    from blendctl.recipe import parse_recipe

    assert DISTURBED_SEED_OFFSET >= MAX_ATTEMPTS_FACTOR * MAX_RUNS  # never an undisturbed run's world
    assert DISTURBED_SEED_OFFSET + MAX_ATTEMPTS_FACTOR * MAX_RUNS <= SEED_BLOCK_SIZE
    for path in sorted(recipes_dir().glob("*.yaml")):
        recipe = load_recipe(path)
        texts = disturbed_recipes(recipe, path.read_text(encoding="utf-8"), path.name)
        assert len(texts) == (1 if recipe.name == "touch" else 2)
        for text, kinds, what in zip(
            texts, (PUSHED_KINDS, BUMPED_KINDS), ("push", "fixture_shift"), strict=False
        ):
            disturbed = parse_recipe(text, path.name)
            declared = disturbed.simulation.disturbances
            assert [d.kind for d in declared] == [what] * len(declared)
            assert [d.during[0] for d in declared] == [b.label for b in recipe.bos if b.kind in kinds]
            assert disturbed.bos == recipe.bos  # only the disturbances differ
