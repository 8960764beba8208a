"""Where a campaign's (and a record's) runs execute: a local process pool (default) or a Dask cluster.

Both call :func:`execute` on a worker for each :class:`~blendctl.experiments.tasks.RunTask`
and hand back the result with the log's bytes, so workers need no shared file system and only
the campaign's own process writes into its folder. A campaign submits all its runs at once
(``Engine.run``); ``record`` decides what to run next from what finished (``Engine.stream``).

Known traps of parallel workers, handled here once for every backend (:func:`prepare_worker`):

* torch: one thread per worker (``OMP_NUM_THREADS=1`` before torch loads, and
  ``torch.set_num_threads(1)``); two workers with two threads each fight over two cores.
* numba: the control kernels' on-disk cache is compiled by the campaign's process before any
  worker starts, and a worker loads (or, on another machine, compiles) it under a file lock, so
  no two processes write the cache at once.

Dask distributed, not Ray, was chosen by measurement (docs/experiments.md, "Past one machine").
"""

from __future__ import annotations

import contextlib
import fcntl
import multiprocessing
import os
import shutil
import signal
import tempfile
import threading
import time
from collections.abc import Callable, Generator, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any, Protocol

from blendctl.errors import BlendctlError
from blendctl.experiments.tasks import RunOutput, RunTask

BACKENDS = ("local", "dask")
"""Where runs execute: a process pool on this machine, or a Dask distributed cluster."""

_prepared = False


def warm_kernels() -> None:
    """Load the control kernels, compiling their numba cache first if needed, under a file lock."""
    lock = Path(tempfile.gettempdir()) / f"blendctl-numba-{os.getuid()}.lock"
    with lock.open("w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        # Imported for their side effect: compiling or loading the cached kernels.
        import blendctl.executor
        import blendctl.switching.learned  # noqa: F401


def prepare_worker() -> None:
    """Once per worker process: one torch thread, the kernels loaded (see the module docstring)."""
    global _prepared
    if _prepared:
        return
    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ["MKL_NUM_THREADS"] = "1"
    import torch

    torch.set_num_threads(1)
    with contextlib.suppress(RuntimeError):  # only settable before the first parallel work
        torch.set_num_interop_threads(1)
    warm_kernels()
    _prepared = True


def execute(task: RunTask) -> RunOutput:
    """Run one trial on this worker; its log goes to a scratch folder and comes back as bytes."""
    prepare_worker()
    from blendctl.executor import run_trial
    from blendctl.recipe import parse_recipe

    recipe = parse_recipe(task.recipe_text, task.source)
    scratch = Path(tempfile.mkdtemp(prefix="blendctl-run-"))
    try:
        log = scratch / f"{task.stem}.mcap"
        models = Path(task.models_dir) if task.models_dir else None
        result = run_trial(
            recipe,
            task.recipe_text,
            task.position,
            task.method,
            task.seed,
            log,
            models_dir=models,
            extra_metadata=task.metadata,
        )
        return RunOutput(result.to_json(), log.read_bytes())
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


Finished = Generator[tuple[RunTask, RunOutput | BaseException], None, None]
"""Each task with its output (or what it raised), as runs finish, in any order."""

Feed = Callable[[], Iterable[RunTask]]
"""Called at the start and after each finished run (its result already handed on): what to submit now."""


def _once(tasks: Sequence[RunTask]) -> Feed:
    """A feed that gives ``tasks`` at the start and nothing after."""
    todo = list(tasks)

    def feed() -> list[RunTask]:
        given = todo.copy()
        todo.clear()
        return given

    return feed


class Engine(Protocol):
    """A started backend."""

    def run(self, tasks: Sequence[RunTask]) -> Finished:
        """Submit all tasks; yield each as it finishes."""
        ...

    def stream(self, feed: Feed) -> Finished:
        """Submit what ``feed`` gives, at the start and after each finished run; yield each run as it
        finishes. Ends when nothing runs and ``feed`` gives nothing (a caller deciding what to run next
        from the results so far, as ``record`` does)."""
        ...


def _pool_worker_init(parent_pid: int) -> None:
    """A local pool worker: Ctrl-C reaches a run (its latch) but not the idle worker; dies with its parent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    prepare_worker()

    def watch() -> None:  # a killed campaign must not leave workers running its queue
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os.kill(os.getpid(), signal.SIGINT)  # ends a running trial cleanly ("interrupted")
        time.sleep(3.0)
        os._exit(1)

    threading.Thread(target=watch, name="blendctl-parent-watch", daemon=True).start()


class LocalPool:
    """A process pool on this machine (spawned workers: no torch or numba state is forked)."""

    def __init__(self, workers: int) -> None:
        self._pool = ProcessPoolExecutor(
            max_workers=workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_pool_worker_init,
            initargs=(os.getpid(),),
        )

    def run(self, tasks: Sequence[RunTask]) -> Finished:
        """Submit all tasks; yield them as they finish. Ctrl-C stops the running ones (their logs close)."""
        return self.stream(_once(tasks))

    def stream(self, feed: Feed) -> Finished:
        """Submit what ``feed`` gives, now and after each finished run; yield runs as they finish.

        Ctrl-C (or closing the generator) stops the running ones (their logs close).
        """
        futures: dict[Future[RunOutput], RunTask] = {}

        def submit() -> None:
            for task in feed():
                futures[self._pool.submit(execute, task)] = task

        try:
            submit()
            while futures:
                finished, _ = wait(futures, timeout=0.5, return_when=FIRST_COMPLETED)
                for fut in finished:
                    task = futures.pop(fut)
                    exc = fut.exception()
                    yield task, (exc if exc is not None else fut.result())
                if finished:
                    submit()
        except BaseException:
            for fut in futures:
                fut.cancel()
            for proc in list(getattr(self._pool, "_processes", {}).values()):
                with contextlib.suppress(OSError):
                    os.kill(proc.pid, signal.SIGINT)  # the run's latch stops it at the next step
            raise

    def close(self) -> None:
        """Wait for the workers to end."""
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskEngine:
    """A Dask distributed cluster: the scheduler at ``address``, or a local one of ``workers`` processes."""

    def __init__(self, workers: int, address: str | None) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise BlendctlError(
                "--backend dask needs Dask distributed: pip install 'blendctl[cluster]'"
            ) from None
        self._cluster: Any = None
        try:
            if address is None:
                self._cluster = LocalCluster(
                    n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
                )
                self._client = Client(self._cluster)
            else:
                self._client = Client(address, timeout="20s")
        except (OSError, TimeoutError, ValueError) as exc:
            self.close()
            where = address or "a local cluster"
            raise BlendctlError(f"--backend dask: cannot connect to {where} ({exc})") from None

    def run(self, tasks: Sequence[RunTask]) -> Finished:
        """Submit all tasks (one per worker thread at a time); yield them as they finish."""
        return self.stream(_once(tasks))

    def stream(self, feed: Feed) -> Finished:
        """Submit what ``feed`` gives, now and after each finished run; yield runs as they finish."""
        from distributed import as_completed

        futures: dict[Any, RunTask] = {}
        running = as_completed()

        def submit() -> None:
            for task in feed():
                fut = self._client.submit(
                    execute, task, pure=False, key=f"blendctl-{task.variant}-{task.stem}"
                )
                futures[fut] = task
                running.add(fut)

        try:
            submit()
            for fut in running:
                task = futures.pop(fut)
                if fut.status == "error":
                    yield task, fut.exception()
                else:
                    yield task, fut.result()
                submit()
        except BaseException:
            self._client.cancel(list(futures))
            raise

    def close(self) -> None:
        """Disconnect (and stop the local cluster if this engine started one)."""
        for thing in (getattr(self, "_client", None), self._cluster):
            if thing is not None:
                with contextlib.suppress(Exception):
                    thing.close()


@contextlib.contextmanager
def open_backend(name: str, workers: int, address: str | None) -> Iterator[Engine]:
    """Start backend ``name`` (see :data:`BACKENDS`); stop it on exit, however the campaign ends.

    Raises:
        BlendctlError: Unknown backend, bad worker count, an address for the local pool, or a
            backend that cannot start.
    """
    if workers < 1:
        raise BlendctlError(f"--workers must be at least 1, got {workers}")
    warm_kernels()  # the numba cache is written here, once, before any worker starts
    engine: LocalPool | DaskEngine
    if name == "local":
        if address is not None:
            raise BlendctlError("--address is for --backend dask; the local pool needs none")
        engine = LocalPool(workers)
    elif name == "dask":
        engine = DaskEngine(workers, address)
    else:
        raise BlendctlError(f"--backend: unknown {name!r}; choose from {', '.join(BACKENDS)}")
    try:
        yield engine
    finally:
        engine.close()
