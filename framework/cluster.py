"""One way to get a dask.distributed client: a running scheduler's address, or a LocalCluster.

``mgmpc campaign`` and ``mgmpc check --scheduler`` share it, so a cluster is set up the same way
for both (docs/campaigns.md: ``dask scheduler`` / ``dask worker``).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from mgmpc.errors import ConfigError

__all__ = ["dask_client"]


@contextmanager
def dask_client(scheduler: str | None = None, workers: int = 2, client: Any = None
                ) -> Iterator[Any]:
    """A ``distributed.Client`` for the body; closed (with its LocalCluster) afterwards.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running ``dask scheduler`` (``tcp://host:8786``); default: a LocalCluster.
    workers : int
        Worker processes of the LocalCluster (one thread each); ignored with ``scheduler``.
    client : distributed.Client, optional
        Use this client (tests): no cluster is started and the client is not closed.

    Yields
    ------
    distributed.Client
        The client.

    Raises
    ------
    ConfigError
        ``workers`` is not an integer >= 1.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers must be an integer >= 1, found {workers!r}.")
    if client is not None:
        yield client
        return
    from distributed import Client, LocalCluster

    cluster = None
    if scheduler is not None:
        own = Client(scheduler)
    else:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=":0")
        own = Client(cluster)
    try:
        yield own
    finally:
        own.close()
        if cluster is not None:
            cluster.close()
