"""Where a batch's tasks run: a pool of spawned worker processes, or Dask distributed.

- **The process pool** (`ProcessPool`): one model at a time per worker, so that a worker that dies
  (a crash, the kernel's out-of-memory killer) fails only its model and is replaced. Each worker is a
  fresh interpreter that loads the kernels once and then takes many models.
- **Dask** (`DaskPool`): a ``LocalCluster`` of single-threaded worker processes on 127.0.0.1, or the
  scheduler at an address (workers must see the same file system). At most as many tasks are handed
  to the workers as they have threads, so that each worker holds only the model it is making: Dask marks
  every task a dying worker held as suspect, and fails a task that was on 4 workers that died
  (``distributed.scheduler.allowed-failures``), which would fail a model that only waited beside one
  that crashes.
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from . import __version__
from ._batch_cache import Job
from ._batch_plan import Plan
from ._batch_settings import BatchUsageError
from ._batch_worker import Task, prepare, run_task
from ._cores import cores


def make_task(plan: Plan, job: Job, thumbnails: bool) -> Task:
    m = job.model
    return Task(
        kind="thumbnail" if job.action == "thumbnail" else "make",
        model_id=m.id,
        path=str(m.path),
        root=str(plan.root),
        out=str(plan.out),
        animations=[(str(a.path), a.fps) for a in m.animations],
        outputs=[(o.level, o.format, o.path.as_posix()) for o in m.outputs],
        settings=plan.settings,
        previous=job.previous,
        thumbnail=thumbnails,
        qc=m.qc.as_posix() if m.qc is not None else None,
    )


def _crash_record(task: Task, how: str) -> dict:
    return {
        "model": task.model_id,
        "version": __version__,
        "settings": task.settings.to_json(),
        "status": "failed",
        "error": f"{task.path}: the worker process {how} while making this model",
        "warnings": [],
        "seconds": None,
        "finished_ns": time.time_ns(),
    }


def _exit_reason(code: int | None) -> str:
    if code is None:
        return "vanished"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        hint = " (out of memory?)" if -code == signal.SIGKILL else ""
        return f"was killed by {name}{hint}"
    return f"exited with status {code}"


class _KernelForward(logging.Handler):
    """In a worker: the kernel compiles it logs, sent to the batch process (whose front end says what
    a first run is waiting for)."""

    def __init__(self, conn) -> None:
        super().__init__(logging.DEBUG)
        self.conn = conn

    def emit(self, record: logging.LogRecord) -> None:
        with contextlib.suppress(Exception):
            self.conn.send(("log", record.levelno, record.msg, record.args))


def _worker_main(conn) -> None:
    """A pool worker: takes one task at a time until told to stop (None) or its socket closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the batch process's to handle
    kernels = logging.getLogger("meshreducer.kernels")
    kernels.addHandler(_KernelForward(conn))
    kernels.setLevel(logging.DEBUG)
    kernels.propagate = False
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            task = None
        if task is None:
            # Every output is saved and every result sent: the interpreter's own teardown (numba,
            # LLVM, thousands of modules) would only keep the batch waiting, 0.6 s at the end of the
            # 200-model bench run (2 cores). multiprocessing ends its children the same way.
            logging.shutdown()
            os._exit(0)
        conn.send(("result", run_task(task)))


def _cores_to_pin(jobs: int) -> list[int]:
    """The cores a pool of `jobs` workers pins its workers to, one each: all of this process's when
    there is a worker per core, else none (see `ProcessPool`)."""
    available = cores()
    return available if len(available) == jobs > 1 else []


def _pin_threads(cpu: int) -> None:
    """Run every thread of this process on core `cpu` alone (a pool worker, as it starts, has one; a
    Dask worker has its event loop's and its task thread); threads started later inherit it from the
    thread that starts them. Where that cannot be done the worker runs unpinned."""
    with contextlib.suppress(OSError):
        for tid in os.listdir("/proc/self/task"):
            with contextlib.suppress(OSError):
                os.sched_setaffinity(int(tid), {cpu})


def _worker_entry(fd: int, cpu: int | None = None) -> None:
    """The worker process's start (``python -c``): its end of the socket pair is file descriptor `fd`;
    it runs on core `cpu` alone when given (`ProcessPool`)."""
    from multiprocessing.connection import Connection

    if cpu is not None:
        _pin_threads(cpu)

    prepare()
    _worker_main(Connection(fd))


@dataclass
class _Worker:
    process: subprocess.Popen
    conn: Any
    cpu: int | None = None
    task: Task | None = None
    used: bool = False  # handed a task: it may hold outputs in the making, so it is asked to stop


def _start_worker(cpu: int | None = None) -> _Worker:
    """A worker process: a fresh interpreter started by command line (not multiprocessing's spawn,
    which runs the main script again in each child: a script that calls `run_batch` without an
    ``if __name__ == "__main__"`` guard would start the batch again there), with the parent's
    import path, talking over a socket pair."""
    from multiprocessing.connection import Connection

    parent, child = socket.socketpair()
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
    code = f"from meshreducer._batch_pools import _worker_entry; _worker_entry({child.fileno()}, {cpu})"
    try:
        process = subprocess.Popen(
            [sys.executable, "-c", code],
            pass_fds=[child.fileno()],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,  # the library prints nothing; stdout is the front end's
        )
    finally:
        child.close()
    return _Worker(process, Connection(parent.detach()), cpu)


class ProcessPool:
    """Worker processes for `run`. They are started by `start` (a batch that will make models starts
    them before it reads its folders, so that their imports overlap the planning), else by `run` when
    it has tasks. Used as a context manager: leaving it ends the workers; one that never got a task
    is killed, since it holds nothing (a usage error then costs no wait for the imports).

    A pool of a worker per core this process may use runs each worker on a core of its own: the
    scheduler then never moves a worker off the core whose caches it has warmed. Measured on the
    bench's 200 models, 2 workers on 2 cores: 10.30-10.45 s pinned against 10.67-10.81 s not, three
    runs each, alternated. A pool of fewer workers is left free to move, since another pool (another
    batch) would be pinned to the same first cores.
    """

    def __init__(self, jobs: int):
        self.jobs = jobs
        self.workers: list[_Worker] = []
        self.cpus = _cores_to_pin(jobs)

    def _free_cpu(self) -> int | None:
        """A core no worker is pinned to (None when the pool pins none)."""
        taken = {w.cpu for w in self.workers}
        return next((c for c in self.cpus if c not in taken), None)

    def start(self, count: int | None = None) -> None:
        """Start workers up to `jobs` (or up to `count`, when fewer tasks need no more)."""
        limit = self.jobs if count is None else min(self.jobs, count)
        while len(self.workers) < limit:
            self.workers.append(_start_worker(self._free_cpu()))

    def __enter__(self) -> ProcessPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close(clean=exc[0] is None)

    def run(self, tasks: list[Task], on_record: Callable[[Task, dict], bool]) -> None:
        """Run `tasks`, one at a time on each worker. `on_record` gets each result as it comes and
        returns False to stop handing out tasks (those running still finish). A worker that dies fails
        its task and is replaced."""
        from multiprocessing.connection import wait

        pending = deque(tasks)
        stopping = False
        kernels = logging.getLogger("meshreducer.kernels")

        def hand_out(w: _Worker) -> None:
            if pending and not stopping:
                w.task = pending.popleft()
                w.used = True
                # a worker that died before this (while the batch was planning) is found by the wait
                with contextlib.suppress(OSError):
                    w.conn.send(w.task)

        def finish(w: _Worker, record: dict) -> None:
            nonlocal stopping
            task, w.task = w.task, None
            if task is not None and not on_record(task, record):
                stopping = True

        def receive(w: _Worker) -> bool:
            """Take what `w` sent; False when it is gone (its socket closed)."""
            try:
                while w.conn.poll():
                    kind, *payload = w.conn.recv()
                    if kind == "log":
                        level, msg, args = payload
                        kernels.log(level, msg, *(args or ()))
                    elif kind == "result":
                        finish(w, payload[0])
                        hand_out(w)
                return True
            except (EOFError, OSError):
                return False

        self.start(len(pending))
        for w in self.workers:
            hand_out(w)
        while any(w.task is not None for w in self.workers):
            busy = [w for w in self.workers if w.task is not None]
            ready = wait([w.conn for w in busy])  # a message, or the end of a worker that died
            for w in busy:
                if w.conn not in ready or receive(w):
                    continue
                code = w.process.wait()
                self.workers.remove(w)
                w.conn.close()
                if w.task is not None:
                    finish(w, _crash_record(w.task, _exit_reason(code)))
                if pending and not stopping:
                    replacement = _start_worker(self._free_cpu())
                    self.workers.append(replacement)
                    hand_out(replacement)

    def close(self, clean: bool = True) -> None:
        """End the workers: those that worked are told to stop and waited for (killed when `clean` is
        False: an interrupted batch waits for nothing)."""
        workers, self.workers = self.workers, []
        for w in workers:
            if not w.used:
                w.process.kill()
            with contextlib.suppress(OSError, ValueError):
                w.conn.send(None)
        for w in workers:
            if not clean:
                w.process.kill()
            try:
                w.process.wait(10)
            except subprocess.TimeoutExpired:
                w.process.kill()
                w.process.wait()
            with contextlib.suppress(OSError):
                w.conn.close()


class DaskPool:
    """The same tasks on Dask distributed: a LocalCluster of `jobs` single-threaded worker processes on
    127.0.0.1, or the scheduler at `scheduler`. The same interface as `ProcessPool`.

    `start` connects in a thread of its own: the import of distributed (0.6 s) and a LocalCluster's
    start (0.8 s, 2 cores) then overlap the reading of the folders, as a process pool's imports do.

    How many tasks the cluster holds (see the module docstring): our own LocalCluster gets a batch of
    more than two tasks per thread all at once, and its scheduler, with ``worker-saturation`` 1.0,
    keeps them in its own queue and hands a worker its next model the moment one ends (with the
    next one handed out from here, a round trip per model, the workers stood idle 4.0-4.2 s of the
    bench's 200 models; queued, 1.2-1.3 s). Dask queues only tasks of a group larger than twice
    the cluster's threads, so a smaller batch, and any batch on a scheduler whose configuration is
    not ours, is handed out here, a model per thread.

    Our own cluster of a worker per core runs each worker on a core of its own, as `ProcessPool`
    does: 12.15-13.71 s for the bench's 200 models against 12.67-13.77 s unpinned, three runs each,
    alternated (2 cores, busy).
    """

    def __init__(self, jobs: int, scheduler: str | None = None):
        if importlib.util.find_spec("distributed") is None:
            raise BatchUsageError("--backend dask needs Dask distributed: pip install 'meshreducer[dask]'")
        self.jobs = jobs
        self.scheduler = scheduler
        self._stack = contextlib.ExitStack()
        self._thread: threading.Thread | None = None
        self._client: Any = None
        self._error: BaseException | None = None

    def start(self) -> None:
        """Begin connecting, in the background."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._connect, name="meshreducer-dask", daemon=True)
            self._thread.start()

    def _connect(self) -> None:
        try:
            self._client = self._open()
        except BaseException as e:  # raised in the batch's own thread, by `client`
            self._error = e

    def _open(self) -> Any:
        from dask.distributed import Client, LocalCluster

        if self.scheduler:
            try:
                client = Client(self.scheduler, timeout="20s", set_as_default=False)
            except OSError as e:
                raise BatchUsageError(f"cannot reach the Dask scheduler at {self.scheduler}: {e}") from None
        else:
            import dask

            # The cluster is ours and short-lived. No statistical profiler: it samples every worker
            # thread's stack every 10 ms (the simplifier, much of it Python, ran 1.6x slower). No
            # memory trimming that fixes glibc's mmap threshold (each large temporary mapped and
            # unmapped anew). The watchdogs tick less often (on 2 cores the event loops' wake-ups
            # are taken from the workers). The scheduler queues (the class docstring).
            with dask.config.set(
                {
                    "distributed.worker.profile.enabled": False,
                    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
                    "distributed.admin.tick.interval": "1s",
                    "distributed.admin.system-monitor.interval": "5s",
                    "distributed.worker.memory.monitor-interval": "1s",
                    "distributed.scheduler.worker-saturation": 1.0,
                }
            ):
                cluster = LocalCluster(
                    n_workers=self.jobs, threads_per_worker=1, processes=True, host="127.0.0.1",
                    dashboard_address=None, silence_logs=logging.ERROR,
                )  # fmt: skip
            self._stack.callback(cluster.close)
            client = Client(cluster, set_as_default=False)
        # closed from the batch's thread: a Client's context manager must be left in the thread that
        # entered it
        self._stack.callback(client.close)
        client.run(prepare)
        if not self.scheduler:  # a core each, as `ProcessPool`
            pinned = _cores_to_pin(self.jobs)
            for address, cpu in zip(sorted(client.scheduler_info()["workers"]), pinned, strict=False):
                client.run(_pin_threads, cpu, workers=[address])
        return client

    def client(self) -> Any:
        """The connected client (connecting first, if `start` was not called)."""
        self.start()
        assert self._thread is not None
        self._thread.join()
        if self._error is not None:
            raise self._error
        return self._client

    def __enter__(self) -> DaskPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Disconnect (once connected): our own cluster ends."""
        if self._thread is not None:
            self._thread.join()
        self._stack.close()

    def run(self, tasks: list[Task], on_record: Callable[[Task, dict], bool]) -> None:
        """As `ProcessPool.run`: a worker that dies fails its task (once Dask gives up retrying it)."""
        from dask.distributed import as_completed

        client = self.client()
        batch = uuid.uuid4().hex  # keys of their own: a shared scheduler may run another batch too
        pending = deque(enumerate(tasks))
        running: dict[Any, Task] = {}
        done = as_completed(loop=client.loop)
        stop = False

        def submit(items: list[tuple[int, Task]]) -> None:
            keys = [f"meshreducer-batch-{batch}-{i}" for i, _ in items]
            futures = client.map(run_task, [t for _, t in items], key=keys, pure=False)
            for future, (_, t) in zip(futures, items, strict=True):
                running[future] = t
                done.add(future)

        def hand_out() -> None:
            if not pending or stop:
                return
            # as many as the cluster has threads now (a scheduler's cluster may grow), at least `jobs`
            room = max(self.jobs, sum(client.nthreads().values()))
            count = min(len(pending), room - len(running))
            if count > 0:
                submit([pending.popleft() for _ in range(count)])

        if not self.scheduler and len(tasks) > 2 * self.jobs:
            submit(list(pending))
            pending.clear()
        hand_out()
        for future in done:
            task = running.pop(future)
            if future.cancelled():
                continue
            try:
                record = future.result()
            except Exception as e:  # KilledWorker: the worker died on this task (each retry too)
                record = _crash_record(task, _dask_failure(e))
            if not stop and not on_record(task, record):
                stop = True
                client.cancel(list(running))
            hand_out()


def _dask_failure(e: BaseException) -> str:
    """How a task ended that returned no record, for its line."""
    try:
        from distributed import KilledWorker
    except ImportError:  # pragma: no cover - only reached with Dask
        KilledWorker = ()
    if isinstance(e, KilledWorker):
        tries = getattr(e, "allowed_failures", None)
        tries = f" on each of {tries + 1} tries" if isinstance(tries, int) else ""
        return f"died (a Dask worker{tries})"
    return f"failed ({type(e).__name__}: {e})"
