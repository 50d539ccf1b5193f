"""Where trials run: in this process, a local process pool, or a Ray cluster.

Every backend takes the same picklable task function and (task, args) list and yields
``(index, result)`` as tasks finish, in any order; the runner does the bookkeeping, so the
result schema cannot depend on the backend. Registry: ``BACKENDS``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, Protocol

from study.errors import StudyError


class Backend(Protocol):
    name: str

    def share_file(self, path: Path) -> Any:
        """A task argument standing for the file at ``path`` (the path, or its bytes remotely)."""
        ...

    def run(self, fn: Callable[..., Any], tasks: Sequence[tuple]) -> Iterator[tuple[int, Any]]:
        """Call ``fn(*tasks[i])`` for every i; yield (i, result) as each finishes."""
        ...

    def close(self) -> None: ...


def _init_worker() -> None:
    # One intra-op thread per trial: trials are the unit of parallelism, and oversubscribing
    # a small machine makes every trial slower.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)


class SerialBackend:
    """In this process, one task after another (``--workers 1``): simplest to debug."""

    name = "serial"

    def share_file(self, path: Path) -> Any:
        return str(path)

    def run(self, fn, tasks):
        for i, args in enumerate(tasks):
            yield i, fn(*args)

    def close(self) -> None:
        pass


class LocalPoolBackend:
    """A pool of ``workers`` spawned processes on this machine (the default backend)."""

    name = "local"

    def __init__(self, workers: int) -> None:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        # spawn, not fork: torch and threads do not survive fork reliably.
        self._pool = ProcessPoolExecutor(
            max_workers=workers, mp_context=mp.get_context("spawn"), initializer=_init_worker
        )

    def share_file(self, path: Path) -> Any:
        return str(path)

    def run(self, fn, tasks):
        from concurrent.futures import as_completed

        futures = {self._pool.submit(fn, *args): i for i, args in enumerate(tasks)}
        try:
            for fut in as_completed(futures):
                yield futures[fut], fut.result()
        finally:
            for fut in futures:
                fut.cancel()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class RayBackend:
    """Each task a Ray remote function (1 CPU; 1 GPU each if ``gpus_per_task``).

    ``address`` None starts a local Ray instance with ``workers`` CPUs; otherwise connects to
    an existing cluster ("auto" or "ray://host:10001"). Large shared inputs (the dataset bytes)
    are put into the object store once by the runner via :meth:`share_file`.
    """

    name = "ray"

    def __init__(self, workers: int | None, address: str | None, gpus_per_task: float = 0) -> None:
        try:
            import ray
        except ImportError:
            raise StudyError(
                "backend 'ray' needs the ray package: pip install '.[cluster]'"
            ) from None
        self._ray = ray
        self._started_here = not ray.is_initialized()
        if self._started_here:
            kwargs: dict[str, Any] = {
                "include_dashboard": False,
                "log_to_driver": False,
                "runtime_env": {"env_vars": {"OMP_NUM_THREADS": "1"}},
            }
            if address:
                kwargs["address"] = address
            elif workers:
                kwargs["num_cpus"] = workers
            try:
                ray.init(**kwargs)
            except Exception as exc:  # ray raises ConnectionError, RuntimeError, ValueError...
                raise StudyError(
                    f"backend 'ray': cannot start/connect (address={address!r}): {exc}"
                ) from None
        self._gpus = gpus_per_task

    def share_file(self, path: Path) -> Any:
        """The file's bytes in the object store: remote nodes need not share our file system."""
        return self._ray.put(Path(path).read_bytes())

    def run(self, fn, tasks):
        ray = self._ray
        remote = ray.remote(num_cpus=1, num_gpus=self._gpus, max_retries=0)(_ray_call)
        refs = {remote.remote(fn, *args): i for i, args in enumerate(tasks)}
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    try:
                        value = ray.get(ref)
                    except ray.exceptions.RayTaskError as exc:
                        # Re-raise the task's own error (one clear line), not Ray's wrapper.
                        if isinstance(exc.cause, Exception):
                            raise exc.cause from None
                        raise
                    yield refs[ref], value
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)

    def close(self) -> None:
        if self._started_here:
            self._ray.shutdown()


def _ray_call(fn, *args):
    _init_worker()
    return fn(*args)


def make_backend(
    name: str, workers: int | None = None, address: str | None = None, gpus_per_task: float = 0
) -> Backend:
    """``local`` with workers <= 1 runs serially in this process."""
    if name == "local":
        n = workers or 1
        return SerialBackend() if n <= 1 else LocalPoolBackend(n)
    if name == "ray":
        return RayBackend(workers, address, gpus_per_task)
    raise StudyError(f"backend: expected one of {list(BACKENDS)}, found {name!r}")


BACKENDS = {"local": LocalPoolBackend, "ray": RayBackend}
