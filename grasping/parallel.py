"""One executor option for every embarrassingly parallel job of the project (data generation, experiments).

``map_tasks(fn, items, executor="local", workers=N)`` applies a picklable top-level function to each item
and yields ``(index, result)`` pairs as they finish (``ordered=True``: in input order). Executors:

- ``serial``: in this process (what ``local`` with ``workers=1`` does too);
- ``local``: a ``concurrent.futures`` process pool (spawned workers; each worker runs torch and BLAS on one
  thread so that N workers use N cores);
- ``ray``: Ray tasks (``pip install ray``; ``address`` = an existing cluster, e.g. "auto"), when installed.

Results do not depend on the executor or the worker count: each task must derive its randomness from its
item (a seed in it), never from global state.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import sys
from collections.abc import Callable, Iterable, Iterator
from typing import Any

EXECUTORS = ("serial", "local", "ray")


class WorkerDied(RuntimeError):
    """A worker process of the local pool ended abruptly (killed, out of memory) while tasks were running; the
    pool's other workers are stopped with it. What tasks wrote before is kept: a resumable job reruns."""


def ray_available() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def _die_with_parent(parent: int) -> None:
    """Ask Linux to kill this worker when the process `parent` that started it dies (even by SIGKILL), so that no
    worker keeps running, and appending results, after its run was killed; elsewhere a no-op."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - no libc prctl
        return
    if os.getppid() != parent:  # the parent died before the request took effect (this worker was reparented)
        os._exit(1)


def _init_worker(parent: int) -> None:
    _die_with_parent(parent)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("MKL_NUM_THREADS", "1")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass


def _call(fn_item):
    fn, item = fn_item
    return fn(item)


def map_tasks(fn: Callable[[Any], Any], items: Iterable[Any], executor: str = "local", workers: int = 1,
              ordered: bool = False, address: str | None = None) -> Iterator[tuple[int, Any]]:
    """Yield (index, fn(item)) for every item; see the module docstring. Exceptions propagate."""
    items = list(items)
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor {executor!r}; expected one of {EXECUTORS}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if executor == "serial" or (executor == "local" and workers == 1):
        for i, item in enumerate(items):
            yield i, fn(item)
        return
    if executor == "local":
        with cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                                    initializer=_init_worker, initargs=(os.getpid(),)) as pool:
            futures = {pool.submit(fn, item): i for i, item in enumerate(items)}
            done = sorted(futures.items(), key=lambda kv: kv[1]) if ordered else (
                (fut, futures[fut]) for fut in cf.as_completed(futures))
            try:
                for fut, i in done:
                    yield i, fut.result()
            except cf.process.BrokenProcessPool:
                finished = sum(f.done() and not f.cancelled() and f.exception() is None for f in futures)
                raise WorkerDied(f"a worker process ended abruptly (killed or out of memory) with "
                                 f"{len(futures) - finished} of {len(futures)} tasks unfinished; "
                                 f"rerun to resume from what was written") from None
        return
    yield from _map_ray(fn, items, workers, ordered, address)


def _map_ray(fn, items, workers, ordered, address):
    if not ray_available():
        raise RuntimeError("executor 'ray' needs the ray package (pip install ray)")
    import ray

    if not ray.is_initialized():
        ray.init(address=address, num_cpus=None if address else workers, include_dashboard=False,
                 log_to_driver=False, ignore_reinit_error=True)
    remote = ray.remote(num_cpus=1)(_call)
    refs = [remote.remote((fn, item)) for item in items]
    index = {ref: i for i, ref in enumerate(refs)}
    if ordered:
        for i, ref in enumerate(refs):
            yield i, ray.get(ref)
        return
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        for ref in done:
            yield index[ref], ray.get(ref)


def add_executor_arguments(parser) -> None:
    """--executor / --workers / --ray-address for argparse CLIs."""
    parser.add_argument("--executor", choices=EXECUTORS, default="local",
                        help="where tasks run: serial, local process pool (default), or ray")
    parser.add_argument("--workers", type=int, default=1, help="parallel workers (default 1)")
    parser.add_argument("--ray-address", default=None, help="ray cluster address (executor ray), e.g. auto")
