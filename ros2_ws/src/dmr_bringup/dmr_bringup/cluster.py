"""Where batches of library runs execute: a Dask cluster, embedded or real.

Without a scheduler address, an embedded LocalCluster with one single-threaded worker process
per core (no dashboard); with one (`tcp://HOST:8786`), an existing cluster that the user runs
(`dask scheduler` and `dask worker` by hand, dask-jobqueue, Kubernetes). Workers must have
this workspace installed (the same ./dmr environment). Sweeps, `./dmr bench paper` and
`./dmr tune` all go through here.
"""

from __future__ import annotations

import os
from contextlib import contextmanager


@contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None):
    """A distributed.Client on `scheduler`, or on a LocalCluster of `workers` processes."""
    import logging

    from distributed import Client, LocalCluster

    if scheduler:
        client = Client(scheduler, timeout="30s")
        try:
            yield client
        finally:
            client.close()
        return
    n = workers or os.cpu_count() or 1
    # quiet: a worker's routine log lines are not the user's business
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=logging.ERROR)
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def as_completed_results(client, fn, items):
    """(index, result) of fn(item) for every item, as they finish. A worker lost mid-task has its
    tasks rerun elsewhere by the scheduler; fn must therefore be a pure function of its item."""
    from distributed import as_completed

    futures = client.map(fn, list(items), pure=False)
    index = {f.key: i for i, f in enumerate(futures)}
    for future in as_completed(futures):
        yield index[future.key], future.result()
        future.release()


def ordered_map(client):
    """A map(fn, iterable) -> list in order, on the cluster (what scipy's workers= takes)."""

    def _map(fn, iterable):
        return client.gather(client.map(fn, list(iterable), pure=False))

    return _map
