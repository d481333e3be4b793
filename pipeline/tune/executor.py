"""One task interface for tuning trials and batch jobs: in-process or on Ray.

``submit(fn, *args)`` starts a task and returns a handle; ``wait_any(handles)`` blocks until
one is finished and returns it with its `Outcome` (the value, or the error as text: a task
that raises is reported, never kills the caller). `LocalExecutor` runs each task at submit
time, in this process (one slot: small jobs, tests, no start-up cost); `RayExecutor` runs them
as Ray tasks, one CPU each, on a local Ray (``ray.init(num_cpus=N)``, workers at normal
priority) or the cluster at an address (``ray://head:10001`` or ``head:6379``). Task functions must be module-level and take
and return picklable plain data.

On a cluster the workers import ``pipeline`` from the copy this process ships with the job
(``runtime_env.py_modules``), and the session paths must be readable on every node (a shared
filesystem); see docs/tuning.md.
"""

from __future__ import annotations

import os
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

PACKAGE_DIR = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Outcome:
    """A finished task: ``value`` (None on error) and ``error`` (one line, None on success)."""

    value: Any
    error: str | None = None


def _error_text(exc: BaseException) -> str:
    last = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
    where = f" ({Path(last[0].filename).name}:{last[0].lineno})" if last else ""
    return f"{type(exc).__name__}: {exc}{where}"


def run_task(fn: Callable[..., Any], args: tuple[Any, ...]) -> Outcome:
    """Call ``fn(*args)``; an exception becomes an `Outcome` with its one-line text."""
    try:
        return Outcome(fn(*args))
    except Exception as exc:  # the task's failure is data for the caller
        return Outcome(None, _error_text(exc))


class Executor(Protocol):
    """What `pipeline.tune.study` and `pipeline.batch` need from an executor."""

    slots: int
    name: str

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any: ...

    def wait_any(self, handles: Sequence[Any]) -> tuple[Any, Outcome]: ...

    def cancel(self, handles: Sequence[Any]) -> None: ...

    def close(self) -> None: ...


class LocalExecutor:
    """Runs every task in this process when it is submitted (one slot)."""

    slots = 1
    name = "in-process"

    def __init__(self) -> None:
        self._done: dict[int, Outcome] = {}
        self._next = 0

    def submit(self, fn: Callable[..., Any], *args: Any) -> int:
        h = self._next
        self._next += 1
        self._done[h] = run_task(fn, args)
        return h

    def wait_any(self, handles: Sequence[Any]) -> tuple[Any, Outcome]:
        if not handles:
            raise ValueError("wait_any: no task is running")
        h = handles[0]
        return h, self._done.pop(h)

    def cancel(self, handles: Sequence[Any]) -> None:
        for h in handles:
            self._done.pop(h, None)

    def close(self) -> None:
        self._done.clear()


def ray_runtime_env(address: str | None) -> dict[str, Any]:
    """Worker environment: one numeric thread per task (tasks are the parallelism); the
    ``pipeline`` package on the workers' path (local: this checkout; cluster: shipped)."""
    env_vars = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    if address is None:
        root = str(PACKAGE_DIR.parent)
        path = os.environ.get("PYTHONPATH")
        env_vars["PYTHONPATH"] = root if not path else f"{root}{os.pathsep}{path}"
        return {"env_vars": env_vars}
    return {"env_vars": env_vars, "py_modules": [str(PACKAGE_DIR)]}


class RayExecutor:
    """Runs tasks on Ray, one CPU each. ``address``: None for a local Ray started here with
    ``num_cpus`` CPUs (default: all cores), or a cluster address. A Ray already initialised
    in this process (e.g. by the caller) is used as it is and left running by `close`."""

    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: int | None = None) -> None:
        import ray

        self._ray = ray
        self._owns = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {
                "runtime_env": ray_runtime_env(address),
                "include_dashboard": False,
                "log_to_driver": False,
                "configure_logging": False,
            }
            if address is None:
                kwargs["num_cpus"] = num_cpus or os.cpu_count() or 1
                # Ray starts workers at niceness 15 by default: on a machine with other work
                # they would get a fraction of a core each, and the tasks are the job here
                kwargs["_system_config"] = {"worker_niceness": 0}
            else:
                kwargs["address"] = address
            ray.init(**kwargs)
            self._owns = True
        self.slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
        if num_cpus is not None:
            self.slots = min(self.slots, num_cpus)
        self.name = f"ray ({self.slots} workers)"
        self._remote: dict[Callable[..., Any], Any] = {}

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        remote = self._remote.get(fn)
        if remote is None:
            remote = self._ray.remote(num_cpus=1, max_retries=0)(run_task)
            self._remote[fn] = remote
        return remote.remote(fn, args)

    def wait_any(self, handles: Sequence[Any]) -> tuple[Any, Outcome]:
        if not handles:
            raise ValueError("wait_any: no task is running")
        ready, _ = self._ray.wait(list(handles), num_returns=1)
        h = ready[0]
        try:
            return h, self._ray.get(h)
        except Exception as exc:  # a worker crash (the task itself catches its own errors)
            return h, Outcome(None, _error_text(exc).splitlines()[0])

    def cancel(self, handles: Sequence[Any]) -> None:
        for h in handles:
            try:
                self._ray.cancel(h, force=True)
            except Exception:  # already finished or gone: nothing to cancel
                pass

    def close(self) -> None:
        if self._owns:
            self._ray.shutdown()
            self._owns = False


def make_executor(ray: str | None, workers: int | None = None) -> Executor:
    """`LocalExecutor` when ``ray`` is None; else a `RayExecutor` on a local Ray (``ray ==
    "local"``, ``workers`` CPUs, default all cores) or the cluster at address ``ray``."""
    if ray is None:
        return LocalExecutor()
    return RayExecutor(None if ray == "local" else ray, workers)
