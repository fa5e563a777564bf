"""Run a study's units of work in-process, in local processes or on a Dask cluster.

A study names its units of work by key (``chunk-000003``) and gives a picklable, top-level
function and each unit's arguments. :func:`run_tasks` skips the keys already in the study's
folder, runs the rest on the chosen backend and writes each result to the folder, from the
main process, as soon as it arrives: an interrupted study resumes where it stopped. The
function must return a ``DataFrame`` that depends on its arguments only (never on the
worker), so every backend writes the same parts.

Backends
--------
``vmap``
    In this process, one unit after another (a unit of ``sbc`` runs a chain per host device).
``processes``
    ``workers`` local processes (``concurrent.futures``, the ``spawn`` start method), each
    with the CLI's JAX settings (float64).
``dask``
    ``distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True)``, or
    the existing cluster at ``scheduler``; every worker gets the same JAX settings through a
    worker plugin. Workers need rowbayes installed (the same version).
"""

from __future__ import annotations

import logging
import multiprocessing
from collections.abc import Callable, Mapping
from concurrent.futures import ProcessPoolExecutor, as_completed

import pandas as pd

from .._errors import InputError
from .._jax import STUDY_HOST_DEVICES, configure_jax

__all__ = ["BACKENDS", "run_tasks", "require_study_settings", "process_settings"]

BACKENDS = ("vmap", "processes", "dask")

#: Set in a study's worker processes (by their initializer or Dask plugin): a worker must
#: also have the study's host devices, an in-process study has its caller's.
_WORKER = False


def process_settings() -> dict:
    """The settings of this process that a study's numbers depend on: ``float64``
    (``jax_enable_x64``), ``host_devices`` (JAX's local devices) and ``worker`` (a study's
    worker process)."""
    import jax

    return {
        "float64": bool(jax.config.jax_enable_x64),
        "host_devices": jax.local_device_count(),
        "worker": _WORKER,
    }


def require_study_settings() -> None:
    """Raise unless this process can run a study's task with the numbers of every other
    backend (a task's first call): JAX in float64 (in float32 the chains diverge far more),
    and in a worker the study's host devices (the draws differ in the last bits with their
    number, and the chains amplify that)."""
    s = process_settings()
    if not s["float64"]:
        raise RuntimeError(
            "this worker's JAX is not in float64 (jax_enable_x64 is off): start it through "
            "rowbayes (the CLI, or rowbayes.study's executor, which configures its workers), or "
            'call jax.config.update("jax_enable_x64", True) before the task runs'
        )
    if s["worker"] and s["host_devices"] != STUDY_HOST_DEVICES:
        raise RuntimeError(
            f"this worker has {s['host_devices']} JAX devices, a study's workers "
            f"{STUDY_HOST_DEVICES}, so its draws would differ from every other backend's: start "
            "it without --xla_force_host_platform_device_count in XLA_FLAGS, and before "
            "anything in it has used JAX"
        )


def _setup_worker() -> None:
    """A worker process's initializer: the CLI's JAX settings (float64, compile cache) with
    a study's host devices (the in-process study's count, so that both run the same program)."""
    global _WORKER
    _WORKER = True
    configure_jax(STUDY_HOST_DEVICES)


def _dask_plugin():
    from distributed.diagnostics.plugin import WorkerPlugin

    class Float64(WorkerPlugin):
        """Each (present and future) Dask worker gets rowbayes's JAX settings."""

        name = "rowbayes-float64"

        def setup(self, worker):
            _setup_worker()

    return Float64()


def run_tasks(
    fn: Callable[..., pd.DataFrame],
    tasks: Mapping[str, tuple],
    folder,
    *,
    backend: str = "vmap",
    workers: int = 2,
    scheduler: str | None = None,
    progress: bool = True,
    desc: str = "units",
) -> dict[str, pd.DataFrame]:
    """``fn(*tasks[key])`` for every key not yet in ``folder`` (a
    :class:`~rowbayes.study.StudyFolder`), each result written with ``folder.write_part(key,
    ...)`` as it finishes; returns every key's part, in the order of ``tasks``.

    ``backend``: ``vmap``, ``processes`` or ``dask`` (see the module docstring); ``workers``:
    processes or LocalCluster workers; ``scheduler``: the address of an existing Dask
    scheduler (``tcp://host:8786``), for ``dask``. A failing task stops the run; the parts
    written before it stay.
    """
    from tqdm.auto import tqdm

    if backend not in BACKENDS:
        raise ValueError(f"backend {backend!r} is not one of {', '.join(BACKENDS)}")
    todo = [k for k in tasks if not folder.has_part(k)]
    bar = tqdm(
        total=len(tasks),
        initial=len(tasks) - len(todo),
        desc=desc,
        unit="unit",
        disable=not progress,
    )

    def done(key, frame):
        folder.write_part(key, frame)
        bar.update()

    try:
        if todo and backend == "vmap":
            for key in todo:
                done(key, fn(*tasks[key]))
        elif todo and backend == "processes":
            _run_processes(fn, tasks, todo, workers, done)
        elif todo:
            _run_dask(fn, tasks, todo, workers, scheduler, done)
    finally:
        bar.close()
    return {k: folder.read_part(k) for k in tasks}


def _run_processes(fn, tasks, todo, workers, done) -> None:
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(workers, mp_context=context, initializer=_setup_worker)
    try:
        futures = {pool.submit(fn, *tasks[k]): k for k in todo}
        for future in as_completed(futures):
            done(futures[future], future.result())
    except BaseException:
        # an error or Ctrl-C: drop the queued chunks and do not wait for the running ones
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()


def _run_dask(fn, tasks, todo, workers, scheduler, done) -> None:
    from distributed import Client, LocalCluster
    from distributed import as_completed as dask_completed

    if scheduler is None:
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
    else:
        cluster = None
    try:
        try:
            client = Client(cluster if cluster is not None else scheduler, timeout="30s")
        except OSError as err:
            raise InputError(
                f"no Dask scheduler answered at {scheduler} ({err})",
                fix="start one (`dask scheduler`, then `dask worker ADDRESS`), or leave out "
                "--scheduler for a local cluster",
            ) from None
        with client:
            client.register_plugin(_dask_plugin())
            # pure=False: a unique Dask key per submission, so that two studies on one cluster
            # never share a result
            futures = {client.submit(fn, *tasks[k], pure=False): k for k in todo}
            try:
                for future in dask_completed(futures):
                    done(futures[future], future.result())
            except BaseException:
                client.cancel(list(futures))
                raise
    finally:
        if cluster is not None:
            cluster.close()
