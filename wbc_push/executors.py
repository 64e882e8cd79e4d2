"""Running many jobs (envelope cells, randomised trials) in worker processes or on a Dask cluster, with their
rows appended to a CSV that survives a kill, and a progress line per finished job.

- `job_executor`: a `concurrent.futures` executor: local processes ("process") or Dask ("dask").
- `run_jobs`: evaluates jobs (in this process for one local worker, else on the executor); every result goes
  to `on_result`, here, in the calling process, which may hand back further jobs (run next, first). Ctrl-C
  lets the jobs under way finish (and their rows be written), a second one drops them.
- `RowFile`: the CSV. `read` gives its complete rows: a last line without its newline was cut short by a kill
  in the middle of a write and is dropped; `start` rewrites the rows kept (atomically); `append` writes one
  row and flushes it to disk before the next job is looked at, so a kill loses at most the row being written.
"""

from __future__ import annotations

import contextlib
import csv
import io
import logging
import os
import signal
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any, TextIO

from wbc_push.extras import missing_extra
from wbc_push.output import atomic_file

EXECUTORS = ("process", "dask")


def duration_text(seconds: float) -> str:
    """Seconds as `1h02m03s` or `2m03s`."""
    seconds = max(round(seconds), 0)
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}h{m:02d}m{s:02d}s" if h else f"{m}m{s:02d}s"


def eta_seconds(elapsed: float, evaluated: int, remaining: int, parallel: int = 1) -> float:
    """Time left at the rate so far; `parallel` jobs run at once, so when the first of them finishes about
    that many jobs' work is done."""
    return elapsed / max(evaluated, parallel) * remaining if evaluated else 0.0


def init_worker(log_level: int) -> None:
    logging.getLogger("wbc_push").setLevel(log_level)
    # Ctrl-C (SIGINT to the whole process group) is the command's to handle (`run_jobs`): a worker
    # interrupted in a job loses it, and one interrupted between jobs left the pool's shutdown waiting.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def job_executor(kind: str, workers: int, scheduler: str | None = None) -> Iterator[Executor]:
    """A `concurrent.futures` executor for the jobs: local processes ("process"), or a Dask distributed
    cluster ("dask": the scheduler at `scheduler`, e.g. ``tcp://10.0.0.5:8786``, else a local cluster of
    `workers` single-threaded worker processes). Dask is the optional `distributed` extra."""
    level = logging.getLogger("wbc_push").getEffectiveLevel()
    if kind == "process":
        if scheduler is not None:
            raise ValueError("--scheduler needs --executor dask")
        pool = ProcessPoolExecutor(workers, initializer=init_worker, initargs=(level,))
        try:
            yield pool
        except BaseException:
            # abandoned (a second Ctrl-C, or a job raised): stop the workers now rather than after their jobs
            for process in list((getattr(pool, "_processes", None) or {}).values()):   # CPython's worker table
                process.terminate()
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown(wait=True)
        return
    if kind != "dask":
        raise ValueError(f"unknown executor '{kind}'; expected one of {list(EXECUTORS)}")
    try:
        from distributed import Client, LocalCluster
    except ModuleNotFoundError as exc:
        raise missing_extra(exc, "--executor dask") from exc
    logging.getLogger("distributed").setLevel(max(level, logging.WARNING))   # its start/stop chatter
    with contextlib.ExitStack() as stack:
        if scheduler is None:
            cluster = stack.enter_context(LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                                       dashboard_address=None))
            client = stack.enter_context(Client(cluster))
        else:
            client = stack.enter_context(Client(scheduler))
        client.run(init_worker, level)
        executor = client.get_executor(pure=False)   # a job is a simulation, never a cached result
        try:
            yield executor
        finally:
            executor.shutdown(wait=False)


def run_jobs(jobs: Iterable[Any], evaluate: Callable[[Any], Any], on_result: Callable[[Any], Sequence[Any]],
             workers: int = 1, executor: str = "process", scheduler: str | None = None,
             stream: TextIO | None = None, label: str = "jobs", unit: str = "job") -> None:
    """Evaluate `jobs` and hand each result to `on_result` (in this process, as it comes), which returns the
    jobs it releases (evaluated next, before the others). One local worker evaluates here, in order; more,
    or Dask, evaluate on `job_executor`'s executor (`evaluate` must then be picklable). Local processes get
    one job per free worker (a released job then follows the one that released it on a worker that still
    holds its caches); a Dask cluster gets every job that is ready and balances them itself. A first Ctrl-C
    finishes the jobs under way (their results handed on), then raises KeyboardInterrupt; a second drops them."""
    queue = deque(jobs)
    if not queue:
        return
    if workers == 1 and executor == "process" and scheduler is None:
        while queue:
            queue.extendleft(reversed(list(on_result(evaluate(queue.popleft())))))
        return
    in_flight = workers if executor == "process" else 1 << 30
    interrupted = False
    with job_executor(executor, workers, scheduler) as pool:
        running: set = set()
        while running or (queue and not interrupted):
            while queue and not interrupted and len(running) < in_flight:
                running.add(pool.submit(evaluate, queue.popleft()))
            try:
                finished, running = wait(running, return_when=FIRST_COMPLETED)
            except KeyboardInterrupt:
                if interrupted:
                    raise
                interrupted = True      # the jobs under way are finished and handed on, then it stops
                if stream is not None:
                    print(f"{label}: interrupted; finishing the {len(running)} {unit}(s) under way "
                          f"(interrupt again to drop them); --resume goes on from there", file=stream, flush=True)
                continue
            for future in finished:
                queue.extendleft(reversed(list(on_result(future.result()))))
    if interrupted:
        raise KeyboardInterrupt


class RowFile:
    """A CSV of result rows with a fixed header (`fields`), written row by row (see the module docstring).
    `also_accepted` are older headers whose files may be read and resumed."""

    def __init__(self, path: str | Path, fields: Sequence[str], also_accepted: Sequence[Sequence[str]] = ()) -> None:
        self.path, self.fields = Path(path), tuple(fields)
        self.accepted = (self.fields, *(tuple(h) for h in also_accepted))
        self._file: TextIO | None = None
        self._writer: Any = None

    def read(self) -> list[dict[str, str]]:
        """The complete rows, as strings (none if the file does not exist); a header that is not one of the
        accepted ones is a ValueError naming the file and the header expected."""
        if not self.path.exists():
            return []
        with self.path.open(newline="") as f:
            text = f.read()
        if text and not text.endswith("\n"):
            text = text[: text.rfind("\n") + 1]       # (rfind -1: a header cut short, nothing is left)
        reader = csv.DictReader(io.StringIO(text, newline=""))
        if reader.fieldnames is not None and tuple(reader.fieldnames) not in self.accepted:
            raise ValueError(f"{self.path}: unexpected header {reader.fieldnames}; expected {list(self.fields)}")
        return [row for row in reader if None not in row and all(v is not None for v in row.values())]

    def start(self, kept: Iterable[Sequence[str]] = ()) -> None:
        """Write the header and the rows kept (atomically), then open the file for appending."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_file(self.path, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(self.fields)
            for row in kept:
                writer.writerow(row)
        self._file = self.path.open("a", newline="")
        self._writer = csv.writer(self._file)

    def append(self, row: Sequence[str]) -> None:
        if self._file is None:
            raise RuntimeError("RowFile.append before start")
        self._writer.writerow(row)
        self._file.flush()                  # the row is on disk before the next job is looked at: a kill
        os.fsync(self._file.fileno())       # loses at most the row being written, which `read` then drops

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> RowFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
