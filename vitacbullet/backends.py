"""Where the parallel parts of ``demos``, ``eval`` and ``benchmark`` run: ``--backend local | ray``.

The unit of work is one demo attempt, one evaluation episode, or one benchmark cell, each seeded by its
own index and writing its result into the output folder, so the outcome is the same file for file
(demos) or episode for episode (eval) wherever it runs, and ``--resume`` works as before.

``local`` (the default): with ``--workers 1`` the work runs in this process (torchrl's ``Collector``,
an in-process env); with ``--workers N`` as N independent one-env processes (``ProcessPool``) that
each record attempts or run episodes by themselves. Why not torchrl's ``ParallelEnv`` /
``MultiSyncCollector``: their parent steps every env in lock step and spin-waits on its workers, so
on 2 cores two workers were no faster than one env (``vitacbullet bench --only demos evaluation``
measures both). ``ray`` fans the same units out as Ray tasks (``pip install -e ".[ray]"``), on a local
Ray instance or on the cluster at ``--address`` (a training cell asks for its threads' CPUs and, with
``--device cuda``, one GPU). On a cluster the output folder must be on a file system every node sees.
"""
from __future__ import annotations

import concurrent.futures as cf
import concurrent.futures.process  # noqa: F401  (cf.process.BrokenProcessPool)
import multiprocessing as mp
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


class ProcessPool(cf.ProcessPoolExecutor):
    """``workers`` processes on this machine with ``RayPool``'s ``submit`` signature (the local backend's
    ``--workers N``); each unit sets itself to one thread, as its env does (``make_demo_env``,
    ``make_eval_env``). Spawned, not forked: a fork of a process whose OpenMP threads have run can hang
    in the child."""

    def __init__(self, workers: int):
        super().__init__(max_workers=int(workers), mp_context=mp.get_context("spawn"))

    def submit(self, fn, *args, num_cpus: float = 1, num_gpus: float = 0) -> cf.Future:
        return super().submit(fn, *args)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """``cancel_futures`` also stops the running units (their workers are terminated), as RayPool does."""
        if cancel_futures:
            for proc in list((self._processes or {}).values()):
                proc.terminate()
        super().shutdown(wait=wait, cancel_futures=cancel_futures)


def pool_for(backend: str, workers: int, address: str | None = None):
    """The pool the units of a job run on: Ray tasks, ``workers`` local processes, or None (in this
    process, for ``--workers 1`` on the local backend)."""
    if check_backend(backend) == "ray":
        return RayPool(address)
    return ProcessPool(workers) if workers > 1 else None


def run_all(pool, fn, jobs: list, on_result, limit: int, num_cpus: float = 1) -> None:
    """``fn(*job)`` for every job on ``pool``, at most ``limit`` at once, ``on_result(job, result)`` in the
    order they finish; ``on_result`` returning True stops: the units still running are stopped and the
    rest never start (a unit writes its result atomically, so a stopped one leaves nothing half-done)."""
    todo, running = list(jobs), {}
    try:
        while todo or running:
            while todo and len(running) < limit:
                job = todo.pop(0)
                running[pool.submit(fn, *job, num_cpus=num_cpus)] = job
            finished, _ = cf.wait(running, return_when=cf.FIRST_COMPLETED)
            stop = False
            for f in finished:
                stop = bool(on_result(running.pop(f), f.result())) or stop
            if stop:
                pool.shutdown(wait=True, cancel_futures=True)
                return
        pool.shutdown(wait=False)
    except cf.process.BrokenProcessPool:
        pool.shutdown(wait=True, cancel_futures=True)
        raise VitacError("a worker process died (killed, or out of memory); finished units are kept: "
                         "rerun with --resume, with fewer --workers if memory ran out") from None
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        raise
