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
from collections import OrderedDict

from .errors import GonioError
from .mesh import build_tile
from .scene import Scene
from .tracer import Tracer

POLL = 0.05  # seconds between looks at finished tasks and at Ctrl-C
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

    scenes = [client.scatter(run.scene.to_toml(), broadcast=True) for run in runs]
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
    try:
        finished = as_completed(futures, loop=client.loop)
        while not finished.is_empty():
            if stop.is_set():
                from .run import interruption

                raise interruption(stop)
            if not finished.has_ready():
                time.sleep(POLL)
                continue
            for future in finished.next_batch(block=False):
                yield futures[future], future.result()
    except BaseException:
        client.cancel(list(futures))
        raise
