"""Where ``simulate_conditions`` runs its chunks: here, one after another, or on a Dask cluster.

``fit-plant --scheduler tcp://HOST:PORT`` (a running scheduler) or ``--scheduler local[:N]``
(a ``LocalCluster`` of N single-threaded worker processes, default 2) sends every
simulation's chunks (trials of one speed, as ``run-grid`` batches them) to the cluster and
takes the results back in chunk order. A trial's numbers depend only on its seed (the run
seed and its id), never on where or with which others it ran, so the fit's parameters are
the same as the local fit's, bit for bit.
"""

from __future__ import annotations

import contextlib
import os
import time

from ..errors import ConfigError

_CLIENT = None


def run_chunks(ctx, chunks) -> list:
    """[run_chunk(ctx, chunk) for chunk in chunks], on the active cluster if there is one."""
    from ..experiments.grid import run_chunk

    if _CLIENT is None or len(chunks) < 2:
        return [run_chunk(ctx, ch) for ch in chunks]
    tag = f"{os.getpid()}-{time.time_ns()}"
    futs = [_CLIENT.submit(run_chunk, ctx, ch, pure=False, key=f"longreach-sim-{i}-{tag}")
            for i, ch in enumerate(chunks)]
    try:
        return _CLIENT.gather(futs)
    except BaseException:
        _CLIENT.cancel(futs)
        raise


def _parse(address: str) -> tuple[str, int]:
    if address == "local" or address.startswith("local:"):
        n = address.partition(":")[2] or "2"
        if not n.isdigit() or int(n) < 1:
            raise ConfigError(f"--scheduler '{address}': local takes a number of workers >= 1 (local:2)")
        return "local", int(n)
    if "://" not in address:
        raise ConfigError(f"--scheduler '{address}' must be a scheduler address (tcp://HOST:PORT) or local[:N]")
    return address, 0


@contextlib.contextmanager
def cluster(address: str | None):
    """Run the simulations inside on ``address`` (None: here)."""
    global _CLIENT
    if not address:
        yield None
        return
    where, n = _parse(address)
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ConfigError("--scheduler needs dask.distributed: pip install 'longreach[cluster]'") from None
    lc = None
    try:
        if where == "local":  # the toolkit's own cluster: without the profiler and the fast monitors
            import dask

            from ..experiments.gridexec import CLUSTER_CONFIG

            with dask.config.set(CLUSTER_CONFIG):  # the nannies hand it to their workers at start
                lc = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0")
            client = Client(lc)
        else:
            client = Client(where, timeout=10)
    except (OSError, TimeoutError, ValueError) as exc:  # ValueError: an unknown scheme (http://…)
        if lc is not None:
            lc.close()
        raise ConfigError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    prev, _CLIENT = _CLIENT, client
    try:
        yield client
    finally:
        _CLIENT = prev
        client.close()
        if lc is not None:
            lc.close()
