"""Pieces of work with dependencies, run in this process, a local pool or on Ray.

A :class:`Piece` is one job of a reproduction or an evaluation (one training, one evaluation
cell or sweep point, the write of one ``evaluation.json``): a module-level function and its
arguments, the names of the pieces it needs, and two driver-side hooks, ``done`` (finished
earlier: skip it) and ``finish`` (commit its result, e.g. into a partial file). :func:`execute`
submits every piece whose needs are finished to a backend and waits:

- :class:`InlineBackend` (``--jobs 1``): in this process, in order (the behaviour before
  the executor existed);
- :class:`PoolBackend` (``--jobs N``): ``N`` spawned worker processes, one torch thread each;
  a worker that dies is replaced and its piece retried;
- :class:`RayBackend` (``--ray ADDRESS``): one Ray task per piece (``num_cpus=1``, or
  ``num_gpus=1`` for a piece that asks for a GPU), retried by Ray (``max_retries``) when its
  worker dies.

Results do not depend on the backend: pieces seed themselves from their inputs (a run's seed,
an evaluation's seed), never from the order they run in. A piece that raises, or whose worker
dies more than ``max_retries`` times, is reported by name with its error; the pieces that need
it are not run; every other piece still runs, and :func:`execute` then raises
:class:`PieceFailures`.
"""

from __future__ import annotations

import dataclasses
import os
import socket
import time
import traceback
from collections.abc import Callable, Sequence
from typing import Any

MAX_RETRIES = 3
"""How often a piece is resubmitted after its worker died (not after it raised)."""


@dataclasses.dataclass(frozen=True)
class Piece:
    """One job.

    Attributes
    ----------
    name : str
        Unique name, used in progress lines and errors (``"train swingup-fnn"``).
    fn : callable
        A module-level function (workers import it by name), called as
        ``fn(*args, log=..., progress=...)``: ``log`` takes one line of text, ``progress``
        says whether tqdm bars may be shown. Its return value goes to ``finish``.
    args : tuple
        Picklable arguments.
    needs : tuple of str
        Names of pieces that must finish first.
    gpu : bool
        Ask Ray for one GPU instead of one CPU.
    on_driver : bool
        Run in the driver process, never in a worker (cheap steps that merge results);
        its return value is ignored.
    done : callable or None
        ``done() -> bool``, called in the driver once the needs are finished: True skips
        the piece (it finished in an earlier call).
    finish : callable or None
        ``finish(result) -> str | None``, called in the driver with the return value of a
        piece that ran on the backend:
        commits it (e.g. into a partial file) and may return a short summary for the
        progress line.
    """

    name: str
    fn: Callable[..., Any]
    args: tuple = ()
    needs: tuple[str, ...] = ()
    gpu: bool = False
    on_driver: bool = False
    done: Callable[[], bool] | None = None
    finish: Callable[[Any], str | None] | None = None


@dataclasses.dataclass(frozen=True)
class Outcome:
    """What a finished piece sent back: its value, wall time [s] and node (hostname)."""

    value: Any
    seconds: float
    node: str


class PieceFailures(RuntimeError):
    """Some pieces failed; ``failures`` maps each piece's name to its error."""

    def __init__(self, failures: dict[str, str]) -> None:
        self.failures = dict(failures)
        lines = [f"  {name}: {error}" for name, error in self.failures.items()]
        super().__init__(f"{len(lines)} piece(s) failed:\n" + "\n".join(lines))


def describe_error(exc: BaseException) -> str:
    """``"TypeName: first line of the message"``."""
    text = str(exc).strip()
    first = text.splitlines()[0][:300] if text else ""
    return f"{type(exc).__name__}: {first}" if first else type(exc).__name__


def _worker_log(name: str) -> Callable[[str], None]:
    def log(line: str) -> None:
        print(f"[{name}] {line}", flush=True)

    return log


def one_thread() -> None:
    """One torch/OpenMP/BLAS thread in this (worker) process (torch reads the variables
    when it is imported; if it already is, it is told directly)."""
    import sys

    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def call_piece(name: str, fn: Callable[..., Any], args: tuple,
               log: Callable[[str], None] | None = None, progress: bool = False) -> Outcome:
    """Run one piece where this is called (a worker, or the driver with its ``log``)."""
    start = time.perf_counter()
    value = fn(*args, log=log or _worker_log(name), progress=progress)
    return Outcome(value, time.perf_counter() - start, socket.gethostname())


# ============================================================================ backends
class InlineBackend:
    """Runs each piece at submission, in this process (``--jobs 1``)."""

    capacity = 1

    def __init__(self, log: Callable[[str], None], progress: bool = True) -> None:
        self.log, self.progress = log, progress
        self._done: list[tuple[str, Outcome | None, str | None]] = []

    def submit(self, piece: Piece) -> None:
        try:
            outcome = call_piece(piece.name, piece.fn, piece.args, self.log, self.progress)
            self._done.append((piece.name, outcome, None))
        except Exception as exc:  # noqa: BLE001 - reported by name, the others go on
            self._done.append((piece.name, None, describe_error(exc)))

    def running(self) -> int:
        return len(self._done)

    def wait(self) -> tuple[str, Outcome | None, str | None]:
        return self._done.pop(0)

    def close(self) -> None:
        pass


def _exit_with_parent(parent: int) -> None:
    """End this worker when its driver is gone (killed drivers run no clean-up), so that an
    orphan never writes into a run directory that a rerun is writing into too."""
    while os.getppid() == parent:
        time.sleep(0.5)
    os._exit(1)


def _pool_worker(conn: Any, parent: int) -> None:
    """A pool worker's loop: receive ``(name, fn, args)``, send ``(name, outcome, error)``."""
    import threading

    threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True).start()
    one_thread()
    while True:
        try:
            job = conn.recv()
        except EOFError:
            return
        if job is None:
            return
        name, fn, args = job
        try:
            conn.send((name, call_piece(name, fn, args), None))
        except Exception as exc:  # noqa: BLE001 - sent back, reported by name
            traceback.print_exc()
            conn.send((name, None, describe_error(exc)))


class PoolBackend:
    """``jobs`` spawned worker processes (one torch thread each); dead workers are replaced.

    A piece whose worker process dies (killed, out of memory, a crash in native code) is
    resubmitted up to ``max_retries`` times, then reported as failed.
    """

    def __init__(self, jobs: int, max_retries: int = MAX_RETRIES) -> None:
        import multiprocessing

        if not isinstance(jobs, int) or jobs < 1:
            raise ValueError(f"jobs must be an integer >= 1; got {jobs!r}")
        self.capacity, self.max_retries = jobs, max_retries
        self._context = multiprocessing.get_context("spawn")
        self._idle: list[tuple[Any, Any]] = []  # (process, connection)
        self._busy: dict[Any, tuple[Any, Piece]] = {}  # connection -> (process, piece)
        self._deaths: dict[str, int] = {}
        self._retry: list[Piece] = []
        self._ready: list[tuple[str, Outcome | None, str | None]] = []

    def _start_worker(self) -> tuple[Any, Any]:
        parent, child = self._context.Pipe()
        process = self._context.Process(target=_pool_worker, args=(child, os.getpid()),
                                        daemon=True)
        process.start()
        child.close()
        return process, parent

    def submit(self, piece: Piece) -> None:
        while self._idle:
            process, conn = self._idle.pop()
            if process.is_alive():
                break
            conn.close()
        else:
            process, conn = self._start_worker()
        conn.send((piece.name, piece.fn, piece.args))
        self._busy[conn] = (process, piece)

    def running(self) -> int:
        return len(self._busy) + len(self._retry) + len(self._ready)

    def wait(self) -> tuple[str, Outcome | None, str | None]:
        from multiprocessing.connection import wait

        while not self._ready:
            while self._retry and len(self._busy) < self.capacity:
                self.submit(self._retry.pop(0))
            sentinels = {process.sentinel: conn for conn, (process, _) in self._busy.items()}
            for ready in wait([*self._busy, *sentinels]):
                conn = sentinels.get(ready, ready)
                if conn not in self._busy:
                    continue  # its result and its exit were both reported
                process, piece = self._busy[conn]
                try:
                    if conn.poll():
                        self._ready.append(conn.recv())
                        del self._busy[conn]
                        self._idle.append((process, conn))
                        continue
                except (EOFError, OSError):
                    pass
                if process.is_alive():
                    continue
                del self._busy[conn]
                conn.close()
                self._died(piece, process.exitcode)
        return self._ready.pop(0)

    def _died(self, piece: Piece, exitcode: int | None) -> None:
        deaths = self._deaths[piece.name] = self._deaths.get(piece.name, 0) + 1
        if deaths <= self.max_retries:
            print(f"[{piece.name}] worker died (exit code {exitcode}); retrying "
                  f"({deaths} of {self.max_retries})", flush=True)
            self._retry.append(piece)
        else:
            self._ready.append((piece.name, None, f"its worker died {deaths} times "
                                                  f"(last exit code {exitcode})"))

    def close(self) -> None:
        for _, conn in self._idle:
            try:
                conn.send(None)
            except OSError:
                pass
        for process, _ in [*self._idle, *self._busy.values()]:
            process.join(timeout=5)
            if process.is_alive():
                process.kill()
        self._idle, self._busy = [], {}


class RayBackend:
    """One Ray task per piece on the cluster this process is connected to.

    Every task asks for one CPU (a piece with ``gpu``: and one GPU,
    :func:`octoolbox_learn.execution.cluster.task_resources`) and is resubmitted by Ray up to
    ``max_retries``
    times when its worker dies; an exception it raises is not retried. ``cluster`` (a
    :class:`octoolbox_learn.execution.cluster.Cluster`) is closed with the backend.
    """

    capacity = 1 << 30  # Ray queues what does not fit the cluster

    def __init__(self, max_retries: int = MAX_RETRIES, cluster: Any = None) -> None:
        import ray

        self._ray, self._cluster = ray, cluster
        self._remote = ray.remote(_ray_call)
        self.max_retries = max_retries
        self._refs: dict[Any, str] = {}

    def submit(self, piece: Piece) -> None:
        from octoolbox_learn.execution.cluster import task_resources

        resources = task_resources("cuda" if piece.gpu else "cpu")
        ref = self._remote.options(max_retries=self.max_retries, name=piece.name,
                                   **resources).remote(piece.name, piece.fn, piece.args)
        self._refs[ref] = piece.name

    def running(self) -> int:
        return len(self._refs)

    def wait(self) -> tuple[str, Outcome | None, str | None]:
        ray = self._ray
        [ref], _ = ray.wait(list(self._refs), num_returns=1)
        name = self._refs.pop(ref)
        try:
            return name, ray.get(ref), None
        except ray.exceptions.RayTaskError as exc:
            cause = getattr(exc, "cause", None)
            return name, None, describe_error(cause) if cause is not None else describe_error(exc)
        except ray.exceptions.RayError as exc:  # the worker died more than max_retries times
            return name, None, (f"its worker died (retried {self.max_retries} times): "
                                f"{describe_error(exc)}")

    def close(self) -> None:
        for ref in self._refs:
            self._ray.cancel(ref, force=True)
        self._refs = {}
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None


def _ray_call(name: str, fn: Callable[..., Any], args: tuple) -> Outcome:
    one_thread()
    return call_piece(name, fn, args, lambda line: print(line, flush=True))  # Ray adds the name


# ============================================================================ the driver
def execute(pieces: Sequence[Piece], backend: Any, log: Callable[[str], None] = print) -> None:
    """Run ``pieces`` on ``backend`` as their needs allow; one progress line per piece.

    Ready pieces are submitted in the order given. Raises :class:`PieceFailures` after
    every runnable piece has run if any failed (the pieces needing a failed one are
    reported too), ``ValueError`` for a duplicate name or an unknown need.
    """
    names = [p.name for p in pieces]
    if len(set(names)) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        raise ValueError(f"duplicate piece names: {twice}")
    for piece in pieces:
        unknown = [n for n in piece.needs if n not in names]
        if unknown:
            raise ValueError(f"piece {piece.name!r} needs unknown pieces {unknown}")
    by_name = {p.name: p for p in pieces}
    pending = list(pieces)
    finished: set[str] = set()
    failed: dict[str, str] = {}
    skipped = 0

    def fail(name: str, error: str) -> None:
        failed[name] = error
        log(f"FAILED {name}: {error}")

    def complete(name: str, outcome: Outcome) -> None:
        piece = by_name[name]
        try:
            summary = piece.finish(outcome.value) if piece.finish is not None else None
        except Exception as exc:  # noqa: BLE001 - reported by name
            fail(name, describe_error(exc))
            return
        finished.add(name)
        summary = f": {summary}" if summary else ""
        log(f"done {name}{summary}  ({outcome.seconds:.1f} s on {outcome.node})")

    try:
        while pending or backend.running():
            progressed = True
            while progressed:
                progressed = False
                for piece in list(pending):
                    broken = [n for n in piece.needs if n in failed]
                    if broken:
                        pending.remove(piece)
                        fail(piece.name, f"not run: it needs {broken[0]!r}, which failed")
                        progressed = True
                    elif all(n in finished for n in piece.needs):
                        try:
                            is_done = piece.done is not None and piece.done()
                        except Exception as exc:  # noqa: BLE001 - reported by name
                            pending.remove(piece)
                            fail(piece.name, describe_error(exc))
                            progressed = True
                            continue
                        if is_done:
                            pending.remove(piece)
                            finished.add(piece.name)
                            skipped += 1
                            progressed = True
                        elif piece.on_driver:
                            pending.remove(piece)
                            try:
                                piece.fn(*piece.args, log=log, progress=False)
                                finished.add(piece.name)
                                log(f"done {piece.name}")
                            except Exception as exc:  # noqa: BLE001 - reported by name
                                fail(piece.name, describe_error(exc))
                            progressed = True
                        elif backend.running() < backend.capacity:
                            pending.remove(piece)
                            backend.submit(piece)
                            progressed = True
            if not backend.running():
                if pending:  # cannot happen with known needs; guard against a silent stop
                    raise RuntimeError(f"no piece can run: {[p.name for p in pending]}")
                break
            name, outcome, error = backend.wait()
            if error is None:
                complete(name, outcome)
            else:
                fail(name, error)
    finally:
        backend.close()
    if skipped:
        log(f"{skipped} piece(s) had finished earlier and were skipped")
    if failed:
        raise PieceFailures(failed)


def make_backend(jobs: int = 1, ray: str | None = None, log: Callable[[str], None] = print,
                 progress: bool = True) -> Any:
    """The backend for ``--jobs`` / ``--ray``: inline for 1 job, a pool for more, Ray.

    ``ray`` is an address for :func:`octoolbox_learn.execution.cluster.connect` (``local``,
    ``auto``,
    ``ray://HOST:10001``) and takes precedence over ``jobs``; a process already connected
    to Ray uses that connection (and keeps it open), else the backend connects and closes
    the connection when it is closed. ``log`` and ``progress`` serve the inline backend.

    Raises
    ------
    ValueError
        ``jobs`` is not an integer >= 1.
    octoolbox_learn.execution.cluster.ClusterError
        Ray is not installed or the cluster cannot be reached.
    """
    if ray is not None:
        import sys

        from octoolbox_learn.execution.cluster import connect

        module = sys.modules.get("ray")
        if module is not None and module.is_initialized():
            return RayBackend()
        return RayBackend(cluster=connect(ray, log_to_driver=True))
    if not isinstance(jobs, int) or isinstance(jobs, bool) or jobs < 1:
        raise ValueError(f"jobs must be an integer >= 1; got {jobs!r}")
    return InlineBackend(log, progress) if jobs == 1 else PoolBackend(jobs)
