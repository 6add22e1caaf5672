"""Incident cells as tasks on Dask (``dask.distributed``, the ``gonio[dask]`` extra).

``scheduler = "local:N"`` starts a local cluster of N single-threaded worker
processes for the run; ``"tcp://HOST:PORT"`` (or any address
``distributed.Client`` takes) joins a running one. Each task traces one
incident cell on one realisation (:class:`gonio.simulate.CellJob`) on a worker,
which builds that surface and its Embree scene once and keeps the last few; the results
come back to the client, which stores and writes each cell as it arrives (the
checkpoint of :mod:`gonio.table`). A cell's rays come from its own stream
(:func:`gonio.rays.child`), so the table is the same as with threads.

Surface files named by the scene (``generator = "image"`` or ``"file"``) are
read by the workers at the same absolute path: on a cluster they must sit
on a shared file system.
"""

from __future__ import annotations

import logging
import re
import threading
import time
import uuid
import warnings
from collections import OrderedDict

from .errors import GonioError, GonioWarning, Interrupted, StorageError
from .mesh import build_tile
from .scene import Scene
from .tracer import Tracer

POLL = 0.05  # seconds between looks at finished tasks and at Ctrl-C
NO_WORKERS = 30.0  # seconds with no worker after which a run stops (its finished cells kept)
KEEP = 2  # Embree scenes a worker keeps (a sweep moves through its points in order)
_tracers: OrderedDict[str, Tracer] = OrderedDict()
_lock = threading.Lock()


def _tracer(scene_toml: str, realisation: int) -> Tracer:
    """This worker's tracer for a realisation of a scene's surface, built on first use."""
    scene = Scene.from_toml_text(scene_toml)
    key = repr((sorted(scene.surface.items()), realisation))
    with _lock:
        if key not in _tracers:
            _tracers[key] = Tracer(build_tile(scene.heightfield(realisation)))
            while len(_tracers) > KEEP:
                _tracers.popitem(last=False)
        _tracers.move_to_end(key)
        return _tracers[key]


def trace_task(scene_toml: str, job):
    """What a worker runs: one incident cell of the scene on one realisation. ``-> CellResult``"""
    return job.run(_tracer(scene_toml, job.realisation))


def connect(scheduler: str):
    """A ``distributed.Client`` for ``"local:N"`` or a scheduler address."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise GonioError("--scheduler needs Dask: pip install 'gonio[dask]'") from None
    local = re.fullmatch(r"local:(\d+)", scheduler)
    if local:
        workers = int(local.group(1))
        if workers < 1:
            raise GonioError(f"--scheduler {scheduler!r}: local:N needs N >= 1 workers")
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            worker_dashboard_address=None,
            silence_logs=logging.ERROR,
        )
        return Client(cluster, set_as_default=False)
    if not re.fullmatch(r"(tcp|tls|inproc|ucx|ws|wss)://\S+", scheduler):
        raise GonioError(f"--scheduler {scheduler!r}: must be local:N or a scheduler address such as tcp://HOST:8786")
    try:
        return Client(scheduler, timeout=30, set_as_default=False)
    except OSError as err:
        raise GonioError(f"--scheduler {scheduler!r}: cannot reach the scheduler ({err})") from None


def disconnect(client) -> None:
    """Close the client, and the local cluster if it started one."""
    cluster = client.cluster
    client.close()
    if cluster is not None:
        cluster.close()


def on_dask(runs, jobs, client, stop: threading.Event):
    """Yield ``(run, CellResult)`` as the workers finish cells; cancel what is left on the way out.

    Units go in the order of ``jobs`` (earlier sweep points first, then
    realisation by realisation), so tables complete in order and a worker
    moves through the realisations with few surfaces alive. Once ``stop`` is
    set (Ctrl-C) this raises KeyboardInterrupt.
    """
    from dask.distributed import as_completed

    scenes = [run.scene.to_toml() for run in runs]  # a few KiB, in each task: a scattered copy dies with its worker
    token = uuid.uuid4().hex[:12]  # keys unique to this run on a shared scheduler
    futures = {
        client.submit(
            trace_task,
            scenes[r],
            job,
            priority=-k,
            key=f"gonio-{token}-{r}-realisation-{job.realisation}-cell-{job.cell}",
        ): r
        for k, (r, job) in enumerate(jobs)
    }
    alone_since = None  # when the cluster was last seen without a worker
    try:
        finished = as_completed(futures, loop=client.loop)
        while not finished.is_empty():
            if stop.is_set():
                raise Interrupted.of(stop)
            if not finished.has_ready():
                time.sleep(POLL)
                alone_since = _check_workers(client, alone_since)
                continue
            for future in finished.next_batch(block=False):
                yield futures[future], future.result()
        rescheduled = _rescheduled(client, [future.key for future in futures])
        if rescheduled:
            warnings.warn(
                f"Dask lost a worker: {rescheduled} cell(s) were traced again on the others (the table is the same)",
                ClusterWarning,
                stacklevel=2,
            )
    except BaseException:
        client.cancel(list(futures))
        raise


class ClusterWarning(GonioWarning):
    """Something the Dask cluster did that the user should know of (a lost worker, its cells traced again)."""


def _check_workers(client, alone_since: float | None) -> float | None:
    """The time since which the cluster has had no worker (None while it has some); stop after :data:`NO_WORKERS`."""
    if client.scheduler_info().get("workers"):
        return None
    now = time.monotonic()
    if alone_since is None:
        return now
    if now - alone_since > NO_WORKERS:
        raise StorageError(
            f"every Dask worker is lost ({NO_WORKERS:.0f} s without one); the finished cells are kept: rerun with "
            "--resume (and --scheduler) once workers are back"
        )
    return alone_since


def _rescheduled(client, keys: list[str]) -> int:
    """How many of the run's tasks Dask started again after losing the worker that ran them."""
    wanted = set(keys)

    def count(dask_scheduler=None) -> int:
        return sum(1 for key, ts in dask_scheduler.tasks.items() if key in wanted and ts.suspicious > 0)

    try:
        return int(client.run_on_scheduler(count))
    except Exception:
        return 0
