"""Where the parallel parts of ``demos``, ``eval`` and ``benchmark`` run: ``--backend local | ray``.

``local`` (the default) is torchrl's collectors and ParallelEnv on this machine's processes. ``ray``
fans the same work out as Ray tasks (``pip install -e ".[ray]"``), on a local Ray instance or on the
cluster at ``--address``: one task per demo attempt, per evaluation episode, or per benchmark cell
(a training cell asks for its threads' CPUs and, with ``--device cuda``, one GPU). Each unit is seeded
by its own index exactly as locally, and writes its result into the output folder as locally, so the
outcome is the same file for file (demos) or episode for episode (eval), and ``--resume`` works as
before. On a cluster the output folder must be on a file system every node sees.
"""
from __future__ import annotations

import concurrent.futures as cf
import os

from vitacbullet.errors import VitacError, check_choice

BACKENDS = ("local", "ray")
INSTALL = 'pip install -e ".[ray]"'


def check_backend(name: str) -> str:
    check_choice("backend", name, BACKENDS)
    return name


def add_backend_arguments(p) -> None:
    p.add_argument("--backend", default="local", help="local | ray (Ray tasks: pip install -e \".[ray]\")")
    p.add_argument("--address", default=None, help="with --backend ray: a running Ray cluster's address "
                                                   "(default: start a local Ray instance)")


def ray_init(address: str | None = None):
    """The ``ray`` module, connected to ``address`` or to a local instance (an already connected
    driver, such as a test's, is kept)."""
    try:
        import ray
    except ImportError:
        raise VitacError(f"--backend ray needs Ray, which is not installed; {INSTALL}") from None
    if not ray.is_initialized():
        try:
            ray.init(address=address, include_dashboard=False, log_to_driver=True,
                     runtime_env={"env_vars": {"OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}})
        except (ConnectionError, RuntimeError, ValueError) as e:
            raise VitacError(f"could not start or reach Ray{f' at {address}' if address else ''} "
                             f"({type(e).__name__}: {e}); check --address or start one with `ray start --head`") from None
    return ray


class RayPool:
    """A ``concurrent.futures``-style pool over Ray tasks: ``submit(fn, *args, num_cpus=1, num_gpus=0)``
    returns a Future (ObjectRef.future()); ``shutdown(cancel_futures=True)`` cancels what has not run."""

    def __init__(self, address: str | None = None):
        self.ray = ray_init(address)
        self._refs: dict = {}
        self._remote: dict = {}  # fn -> its Ray remote function, made (and exported to the cluster) once

    def submit(self, fn, *args, num_cpus: float = 1, num_gpus: float = 0) -> cf.Future:
        if fn not in self._remote:
            self._remote[fn] = self.ray.remote(fn)
        ref = self._remote[fn].options(num_cpus=num_cpus, num_gpus=num_gpus, max_retries=0).remote(*args)
        fut = ref.future()
        self._refs[fut] = ref
        return fut

    def shutdown(self, wait: bool = True, cancel_futures: bool = False) -> None:
        if cancel_futures:
            for fut, ref in self._refs.items():
                if not fut.done():
                    self.ray.cancel(ref, force=True)
        if wait:
            cf.wait([f for f in self._refs if not f.cancelled()])

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.shutdown(wait=True)
        return False


def run_all(pool, fn, jobs: list, on_result, limit: int, num_cpus: float = 1) -> None:
    """``fn(*job)`` for every job on ``pool``, at most ``limit`` at once, ``on_result(job, result)`` in the
    order they finish; ``on_result`` returning True stops submitting (the rest are cancelled)."""
    todo, running = list(jobs), {}
    try:
        while todo or running:
            while todo and len(running) < limit:
                job = todo.pop(0)
                running[pool.submit(fn, *job, num_cpus=num_cpus)] = job
            finished, _ = cf.wait(running, return_when=cf.FIRST_COMPLETED)
            for f in finished:
                if on_result(running.pop(f), f.result()):
                    todo.clear()
        pool.shutdown(wait=False)
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        raise
