"""Engines that run one task function over many payloads: a local process pool, or Ray actors.

Both engines keep one task in flight per worker, so the driver always knows which task a
worker holds. A worker that dies (SIGKILL, out of memory, a crashed node) costs its task one
attempt; the task goes back to the queue until it has died `max_retries` + 1 times. An
exception raised by the task function is not retried in the same run (a corrupt file stays
corrupt): it comes back as a failed `TaskResult` with its one-line message, and the next run
retries it.

Convention:
    A task function is a module-level function ``f(payload: dict) -> dict`` that is
    idempotent: it writes only through atomic writes into its own run directory, so running it
    again after a kill gives the same files. Workers are long-lived, so functions may cache
    models and opened datasets per process (`ovrecon.scale.tasks`). Engines never look inside
    payloads or results.
"""

from __future__ import annotations

import logging
import os
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

from ovrecon.errors import ConfigError, OvreconError

log = logging.getLogger(__name__)

RAY_INSTALL_HINT = "pip install -c constraints.txt -e '.[distributed]'"


@dataclass(frozen=True)
class Task:
    """One unit of work: a unique `key` (a scene name) and the payload the task function receives."""

    key: str
    payload: dict


@dataclass(frozen=True)
class TaskResult:
    """What became of a task: `ok` with the function's `value`, or the `error` line; `attempts` counts worker deaths + 1."""

    key: str
    ok: bool
    value: dict | None
    error: str | None
    attempts: int
    seconds: float


def error_line(exc: BaseException, limit: int = 500) -> str:
    """Return ``exc`` as one line: the message of an OvreconError, ``Type: message`` for anything else."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    if not isinstance(exc, OvreconError):
        text = f"{type(exc).__name__}: {text}"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def call_task(function: Callable[[dict], dict], payload: dict) -> tuple[bool, object]:
    """Run `function(payload)` and return (True, value) or (False, one-line error); a worker's inner call."""
    try:
        return True, function(payload)
    except Exception as exc:  # one bad scene must never stop the worker
        log.debug("task failed", exc_info=True)
        return False, error_line(exc)


class Engine:
    """Runs ``function(payload)`` for every task, `jobs` at a time; `run` yields results as tasks finish."""

    name = "engine"

    def __init__(self, jobs: int = 1, max_retries: int = 2):
        if jobs < 1:
            raise ConfigError(f"jobs: expected at least 1, got {jobs}")
        if max_retries < 0:
            raise ConfigError(f"max_retries: expected 0 or more, got {max_retries}")
        self.jobs = int(jobs)
        self.max_retries = int(max_retries)
        self._busy: dict[str, int] = {}  # task key -> pid of the worker running it

    def busy(self) -> dict[str, int]:
        """Return {task key: worker pid} of the tasks in flight now (a snapshot; for monitoring and tests)."""
        return dict(self._busy)

    def describe(self) -> dict:
        return {"engine": self.name, "jobs": self.jobs, "max_retries": self.max_retries}

    def run(self, function: Callable[[dict], dict], tasks: Iterable[Task]) -> Iterator[TaskResult]:
        raise NotImplementedError

    def _schedule(self, tasks, start_worker, submit, wait_any, stop_worker, jobs: int | None = None) -> Iterator[TaskResult]:
        """The scheduling loop both engines share: one task per worker, a dead worker replaced and its task requeued.

        `start_worker()` returns a worker handle with a ``pid``; `submit(worker, task)` starts a
        task on it; `wait_any(busy)` blocks until one busy worker has news and returns
        ``(worker, outcome)`` with outcome ``("done", ok, value)`` or ``("died", reason)``. `jobs`
        (default ``self.jobs``) is the number of workers.
        """
        jobs = self.jobs if jobs is None else jobs
        queue = deque(tasks)
        if not queue:
            return
        attempts: dict[str, int] = {}
        started: dict[str, float] = {}
        idle = [start_worker() for _ in range(min(jobs, len(queue)))]
        busy: dict = {}  # worker -> task
        try:
            while queue or busy:
                while idle and queue:
                    worker, task = idle.pop(), queue.popleft()
                    attempts[task.key] = attempts.get(task.key, 0) + 1
                    started.setdefault(task.key, time.perf_counter())
                    submit(worker, task)
                    busy[worker] = task
                    self._busy[task.key] = worker.pid
                worker, outcome = wait_any(busy)
                task = busy.pop(worker)
                self._busy.pop(task.key, None)
                if outcome[0] == "done":
                    _, ok, value = outcome
                    idle.append(worker)
                    yield TaskResult(task.key, ok, value if ok else None, None if ok else str(value),
                                     attempts.pop(task.key), round(time.perf_counter() - started.pop(task.key), 3))
                    continue
                reason = outcome[1]
                stop_worker(worker)
                log.warning("worker %s running %s died (%s); attempt %d of %d", worker.pid, task.key, reason,
                            attempts[task.key], self.max_retries + 1)
                if attempts[task.key] <= self.max_retries:
                    queue.appendleft(task)
                else:
                    yield TaskResult(task.key, False, None,
                                     f"worker died {attempts[task.key]} times ({reason}); giving up after "
                                     f"max_retries={self.max_retries}", attempts.pop(task.key),
                                     round(time.perf_counter() - started.pop(task.key), 3))
                if queue and len(idle) + len(busy) < min(jobs, len(queue) + len(busy)):
                    idle.append(start_worker())
        finally:
            for worker in [*idle, *busy]:
                stop_worker(worker)
            self._busy.clear()


# Local process pool -----------------------------------------------------------------------------

def _local_worker_main(conn, parent_pid: int) -> None:
    """A pool worker: receive (function, payload), send back (ok, value), until told to stop or the pipe closes."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ["OVRECON_NO_PROGRESS"] = "1"  # the driver's bar over scenes is the progress; N workers' bars would interleave
    from ovrecon.workers import exit_with_parent

    exit_with_parent(parent_pid)
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        function, payload = message
        conn.send(call_task(function, payload))


class _LocalWorker:
    def __init__(self, ctx):
        parent, child = ctx.Pipe()
        self.conn = parent
        self.process = ctx.Process(target=_local_worker_main, args=(child, os.getpid()), daemon=True,
                                   name="ovrecon-worker")
        self.process.start()
        child.close()
        self.pid = self.process.pid


class LocalEngine(Engine):
    """A pool of `jobs` spawned worker processes on this machine (the default engine).

    Unlike ``multiprocessing.Pool``, which hangs on a task whose worker was killed, each worker
    has its own pipe, so a death is seen at once (its process sentinel) and charged to the task
    it held.
    """

    name = "local"

    def run(self, function, tasks):
        import multiprocessing as mp
        from multiprocessing.connection import wait

        ctx = mp.get_context("spawn")

        def submit(worker, task):
            worker.conn.send((function, task.payload))

        def wait_any(busy):
            by_handle = {}
            for worker in busy:
                by_handle[worker.conn] = worker
                by_handle[worker.process.sentinel] = worker
            ready = wait(list(by_handle))
            for handle in ready:  # a finished result first: a worker may exit right after sending it
                if not isinstance(handle, int):
                    worker = by_handle[handle]
                    try:
                        ok, value = worker.conn.recv()
                    except (EOFError, OSError):
                        worker.process.join(5)
                        return worker, ("died", f"exit code {worker.process.exitcode}")
                    return worker, ("done", ok, value)
            worker = by_handle[ready[0]]
            worker.process.join(5)
            return worker, ("died", f"exit code {worker.process.exitcode}")

        def stop_worker(worker):
            try:
                if worker.process.is_alive():
                    worker.conn.send(None)
            except (BrokenPipeError, OSError):
                pass
            worker.conn.close()
            worker.process.join(10)
            if worker.process.is_alive():
                worker.process.kill()
                worker.process.join()

        yield from self._schedule(tasks, lambda: _LocalWorker(ctx), submit, wait_any, stop_worker)


# Ray -------------------------------------------------------------------------------------------

def import_ray():
    """Return the ``ray`` module, or raise ConfigError saying how to install the optional extra."""
    try:
        import ray
    except ImportError:
        raise ConfigError(f"--engine ray needs Ray, an optional extra: {RAY_INSTALL_HINT}") from None
    return ray


class _RayWorkerBody:
    """The actor class body (decorated with ``ray.remote`` at run time, so importing this module never needs Ray)."""

    def pid(self) -> int:
        return os.getpid()

    def run(self, function, payload):
        return call_task(function, payload)


class RayEngine(Engine):
    """A pool of `jobs` Ray actors, each holding `cpus_per_worker` CPUs and `gpus_per_worker` GPUs.

    Actors (rather than one stateless task per scene) keep their process, so the models a task
    function caches (SAM, CLIP) load once per worker; `gpus_per_worker` > 0 places workers on
    GPU nodes (Ray sets ``CUDA_VISIBLE_DEVICES`` for them). `address` is passed to
    ``ray.init`` (``"auto"``, ``ray://host:10001``, ``host:6379``); None starts a local
    cluster unless one is already initialised in this process.
    """

    name = "ray"

    def __init__(self, jobs: int = 1, max_retries: int = 2, address: str | None = None,
                 cpus_per_worker: float = 1.0, gpus_per_worker: float = 0.0):
        super().__init__(jobs, max_retries)
        if cpus_per_worker < 0 or gpus_per_worker < 0:
            raise ConfigError("cpus/gpus per worker must not be negative")
        self.address = address
        self.cpus_per_worker = float(cpus_per_worker)
        self.gpus_per_worker = float(gpus_per_worker)

    def describe(self) -> dict:
        return {**super().describe(), "address": self.address, "cpus_per_worker": self.cpus_per_worker,
                "gpus_per_worker": self.gpus_per_worker}

    def run(self, function, tasks):
        ray = import_ray()
        if not ray.is_initialized():
            ray.init(address=self.address, log_to_driver=False, include_dashboard=False,
                     runtime_env={"env_vars": {"OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1"),
                                               "OVRECON_NO_PROGRESS": "1"}})
        jobs = self._placeable_workers(ray.cluster_resources())
        actor_class = ray.remote(_RayWorkerBody)
        function_ref = ray.put(function)

        class Handle:
            def __init__(self):
                self.actor = actor_class.options(num_cpus=self.cpus, num_gpus=self.gpus, max_restarts=0,
                                                 max_task_retries=0).remote()
                self.pid = ray.get(self.actor.pid.remote())
                self.ref = None

        Handle.cpus, Handle.gpus = self.cpus_per_worker, self.gpus_per_worker

        def submit(worker, task):
            worker.ref = worker.actor.run.remote(function_ref, task.payload)

        def wait_any(busy):
            by_ref = {worker.ref: worker for worker in busy}
            ready, _ = ray.wait(list(by_ref), num_returns=1)
            worker = by_ref[ready[0]]
            try:
                ok, value = ray.get(ready[0])
            except ray.exceptions.RayActorError as exc:
                return worker, ("died", f"Ray actor died: {type(exc).__name__}")
            except ray.exceptions.RayError as exc:
                return worker, ("died", error_line(exc, 200))
            return worker, ("done", ok, value)

        def stop_worker(worker):
            ray.kill(worker.actor, no_restart=True)

        yield from self._schedule(tasks, Handle, submit, wait_any, stop_worker, jobs=jobs)

    def _placeable_workers(self, resources: dict) -> int:
        """Return how many of the `jobs` workers the cluster can hold now (more would wait forever to be placed)."""
        import math

        fits = [self.jobs]
        for name, need in (("CPU", self.cpus_per_worker), ("GPU", self.gpus_per_worker)):
            if need > 0:
                fits.append(math.floor(resources.get(name, 0.0) / need + 1e-9))
        jobs = min(fits)
        if jobs < 1:
            raise ConfigError(f"the Ray cluster has {resources.get('GPU', 0.0):g} GPU(s) and "
                              f"{resources.get('CPU', 0.0):g} CPU(s): no room for one worker of "
                              f"{self.cpus_per_worker:g} CPU(s) and {self.gpus_per_worker:g} GPU(s)")
        if jobs < self.jobs:
            log.warning("the Ray cluster holds %d worker(s) of %g CPU(s) and %g GPU(s), not the %d asked for",
                        jobs, self.cpus_per_worker, self.gpus_per_worker, self.jobs)
        return jobs


ADDRESS_PROBE_SECONDS = 5.0


def check_ray_address(address: str | None, timeout: float = ADDRESS_PROBE_SECONDS) -> None:
    """Refuse a Ray ``--address`` that is malformed or where nothing listens, within `timeout` seconds.

    ``ray.init`` retries an unreachable address for minutes (still retrying after 240 s), so
    ``HOST:PORT`` and ``ray://HOST:PORT`` are parsed here (port 1..65535) and probed with one
    bounded TCP connect first. ``auto``, ``local`` and None are left to Ray (they name no host).
    """
    import socket

    if address is None or address.strip() in ("auto", "local"):
        return
    text = address.strip()
    rest = text[len("ray://"):] if text.startswith("ray://") else text
    host, sep, port_text = rest.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or "/" in rest:
        raise ConfigError(f"--address {text[:80]!r}: expected auto, HOST:PORT or ray://HOST:PORT")
    if not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise ConfigError(f"--address {text[:80]}: port {port_text[:20]!r} is not a port number (1..65535)")
    try:
        with socket.create_connection((host, int(port_text)), timeout=timeout):
            pass
    except socket.timeout:
        raise ConfigError(f"--address {text[:80]}: no answer within {timeout:g} s; is the Ray cluster running "
                          "(`ray start --head`) and reachable?") from None
    except OSError as exc:
        raise ConfigError(f"--address {text[:80]}: cannot connect ({exc.strerror or exc}); is the Ray cluster "
                          "running there (`ray start --head`)?") from None


def get_engine(name: str, jobs: int = 1, max_retries: int = 2, address: str | None = None,
               gpus_per_worker: float = 0.0) -> Engine:
    """Return the engine called `name` (``local`` or ``ray``)."""
    if name == "local":
        if address:
            raise ConfigError("--address applies to --engine ray only")
        if gpus_per_worker:
            raise ConfigError("--gpus-per-worker applies to --engine ray only")
        return LocalEngine(jobs, max_retries)
    if name == "ray":
        check_ray_address(address)  # before Ray is imported: a bad address fails in seconds, not minutes
        import_ray()
        return RayEngine(jobs, max_retries, address=address, gpus_per_worker=gpus_per_worker)
    raise ConfigError(f"unknown engine '{name}' (choose local or ray)")
