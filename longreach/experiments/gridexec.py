"""Where a grid's chunks run: serially, on local processes (``workers``) or on a Dask cluster.

Each executor is a generator of ``(chunk index, [finished (trial row, samples)])`` in the
order they finish, closed early when the run stops (Ctrl-C, ``--on-fault stop``, an
error): the serial one shuts the open driver down there and then, the others cancel what
is queued. ``on_motion(trial_id, seconds)`` hears the lap motion of running trials between
finished ones — from the chunk in this process, or from the workers through a queue
(a ``multiprocessing`` manager queue read by a thread here; Dask's worker events, a topic
the client subscribes to).

A Dask worker hands its chunk back encoded (``trials.encode_trials``: every trial's samples
file as parquet bytes, its samples as arrow): the conversion and encoding run where the
trials ran, in parallel, and the run's one writer (on the client) only writes bytes, so a
second worker is not held back by a client that converts and encodes every trial alone.
The client still writes every file (temporary name, then rename) and the index: a worker
never writes into the RUN, so a cancelled run has no writer left behind.
"""

from __future__ import annotations

import contextlib
import os
import queue as queue_mod
import threading
import time

from ..errors import ConfigError
from . import gridchunk
from .gridchunk import run_chunk


def _serial(ctx, chunks, on_motion=None):
    for i, ch in enumerate(chunks):
        # closed at once when the run stops early: the open driver shuts down there and then
        with contextlib.closing(gridchunk.iter_chunk(ctx, ch, on_motion)) as batches:
            for batch in batches:
                yield i, batch


def _quiet_worker() -> None:
    """Worker start-up: Ctrl-C and SIGTERM are the parent's to handle (it cancels, keeps what
    finished and ends the workers), so a worker never prints a traceback of them: it ignores
    a Ctrl-C and ends at a SIGTERM as by default (``io.stops.worker_start``)."""
    from ..io import stops

    stops.worker_start()


@contextlib.contextmanager
def _ctrl_c_deferred():
    """Hold a Ctrl-C (and a SIGTERM the command line takes as one) back while worker processes
    start (yielded list: non-empty if one came).

    The main thread blocks them (its children inherit the block: a worker unblocks them once
    it has ignored a Ctrl-C and given SIGTERM its default, so a SIGTERM that came meanwhile
    ends it, as the parent's ``terminate`` expects) and, because the kernel then hands the
    signal to another thread of the process (numpy's BLAS threads), Python's handlers are
    swapped for one that only notes it."""
    import signal

    from ..io import stops

    interrupted: list = []
    main = threading.current_thread() is threading.main_thread()
    held = stops.signals()

    def note(signum, frame):
        stops.note(signum)
        interrupted.append(signum)

    old_handlers = {sig: signal.signal(sig, note) for sig in held} if main else {}
    old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, set(held))
    try:
        yield interrupted
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
        for sig, handler in old_handlers.items():
            signal.signal(sig, handler)


@contextlib.contextmanager
def _listening(get, on_motion):
    """A thread handing ``get(timeout)``'s (trial_id, seconds) events to ``on_motion`` until
    the block ends (none if ``on_motion`` is None)."""
    stop = threading.Event()

    def listen():
        while not stop.is_set():
            try:
                key, seconds = get(0.2)
            except (queue_mod.Empty, TimeoutError):
                continue
            except Exception:  # the queue went away (the run is ending): progress is a courtesy
                return
            on_motion(key, seconds)

    thread = None
    if on_motion is not None:
        thread = threading.Thread(target=listen, name="run-grid-progress", daemon=True)
        thread.start()
    try:
        yield
    finally:
        stop.set()
        if thread is not None:
            thread.join(timeout=2.0)


def start_method() -> str:
    """How the local workers start: ``fork`` on Linux while this process runs one thread (a
    worker then begins with numpy, pandas and longreach already imported: no 0.7–2.4 s of
    imports each), else ``spawn`` (a fresh interpreter; forking a process with threads can
    copy a lock another thread held). The numbers are the same either way (tested)."""
    import multiprocessing as mp
    import sys

    forced = os.environ.get("LONGREACH_START_METHOD", "")
    if forced in ("fork", "spawn"):
        return forced
    if sys.platform.startswith("linux") and "fork" in mp.get_all_start_methods() and threading.active_count() == 1:
        return "fork"
    return "spawn"


def _processes(ctx, chunks, workers, on_motion=None):
    import concurrent.futures as cf
    import multiprocessing as mp

    start = mp.get_context(start_method())
    manager = events = None
    with _ctrl_c_deferred() as interrupted:
        if on_motion is not None:  # the workers' progress events (the manager, too, leaves Ctrl-C to us)
            manager = start.Manager()
            events = manager.Queue()
        # the workers start here with SIGINT blocked: they start with it blocked (the mask
        # survives fork and exec) until _quiet_worker ignores it, so a Ctrl-C while they start
        # cannot kill them with a traceback, nor interrupt a start before the child got its
        # data; a forked pool starts all its workers at the first submit, before its own thread
        pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=start, initializer=_quiet_worker)
        futs = {pool.submit(run_chunk, ctx, ch, events): i for i, ch in enumerate(chunks)}
    seen = set()
    try:
        with _listening(lambda t: events.get(timeout=t), on_motion):
            if interrupted:
                raise KeyboardInterrupt
            yield from _as_completed(futs, seen)
    finally:
        _end_pool(pool, futs, seen)
        if manager is not None:
            manager.shutdown()


def _as_completed(futs, seen):
    import concurrent.futures as cf

    try:
        for f in cf.as_completed(futs):
            seen.add(f)
            yield futs[f], f.result()
    except KeyboardInterrupt:
        # chunks that finished while we were waiting are kept: hand them over before stopping
        for f in futs:
            if f not in seen and f.done() and not f.cancelled() and f.exception() is None:
                seen.add(f)
                yield futs[f], f.result()
        raise


def _end_pool(pool, futs, seen) -> None:
    if len(seen) == len(futs):
        pool.shutdown(wait=True)
        return
    # stopped early (Ctrl-C, --on-fault stop, an error): running chunks are abandoned
    workers_alive = list((getattr(pool, "_processes", None) or {}).values())
    manager_thread = getattr(pool, "_executor_manager_thread", None)  # shutdown forgets it
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in workers_alive:
        proc.terminate()
    # the pool's manager thread closes its wake-up pipe once it sees the workers gone; until it
    # has, the interpreter's exit hook may write to that pipe as it closes ("Exception ignored
    # ... Bad file descriptor" after a Ctrl-C on a loaded machine): wait for it, and take the
    # pipe out of the hook's list (CPython 3.11's hook checks "closed" and writes without a lock)
    import concurrent.futures.process as cfp

    if manager_thread is not None:
        manager_thread.join(timeout=30.0)
        getattr(cfp, "_threads_wakeups", {}).pop(manager_thread, None)


class _TopicSink:
    """A Dask worker's progress events: ``log_event`` on a topic the client subscribes to
    (fire and forget: a worker never waits on the client's progress bar)."""

    def __init__(self, topic: str):
        self.topic = topic

    def put(self, msg) -> None:
        from distributed import get_worker

        get_worker().log_event(self.topic, list(msg))


def _encoded_chunk(ctx, trials, events=None, provenance=None):
    """A Dask task: run the chunk and encode its trials here, on the worker (see the module)."""
    from . import trials as trials_io

    results = run_chunk(ctx, trials, events)
    return trials_io.encode_trials([r for r, _ in results], [s for _, s in results], provenance)


def _dask(ctx, chunks, address, on_motion=None, provenance=None):
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ConfigError("--scheduler needs dask.distributed: pip install 'longreach[cluster]'") from None
    try:
        client = Client(address, timeout=10)
    except (OSError, TimeoutError, ValueError) as exc:  # ValueError: not an address (no port, unknown scheme)
        raise ConfigError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    tag = f"{os.getpid()}-{time.time_ns()}"
    topic = f"longreach-progress-{tag}"
    try:
        events = None
        if on_motion is not None:
            client.subscribe_topic(topic, lambda event: on_motion(*event[1]))
            events = _TopicSink(topic)
        futs = [client.submit(_encoded_chunk, ctx, ch, events, provenance, pure=False,
                              key=f"longreach-chunk-{i}-{tag}") for i, ch in enumerate(chunks)]
        index = {f.key: i for i, f in enumerate(futs)}
        left = {f.key: f for f in futs}
        del futs
        try:
            for f in as_completed(list(left.values())):
                result = f.result()
                # let go of the chunk once it is here: the worker frees its copy, and this process
                # holds only the chunks still being written, not the whole sweep
                del left[f.key]
                f.release()
                yield index[f.key], result
                del result
        except BaseException:
            client.cancel(list(left.values()))
            raise
    finally:
        if on_motion is not None:
            with contextlib.suppress(Exception):
                client.unsubscribe_topic(topic)
        client.close()


#: Dask settings for a cluster the toolkit starts itself (``LocalCluster``: the bench,
#: ``fit-plant --scheduler local``): a worker's statistical profiler samples the running task's
#: stack every 10 ms, and the event-loop ticks and the memory and system monitors run every
#: 20–500 ms in the client's process (it hosts the scheduler and the nannies). Measured (CPU,
#: psutil): an idle two-worker cluster took 3.8 % of a core in the client's process and 5.9 % in
#: the workers, 0.8 % and 0.7 % with these; in a 600-trial sweep on two workers the client's
#: process took 4.7–6.5 s with the defaults and 2.0–2.7 s with these (the workers' CPU did not
#: differ beyond the load's noise). On two cores every such percent is the workers'. A user's
#: own cluster keeps its settings.
CLUSTER_CONFIG = {"distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "1s",
                  "distributed.worker.memory.monitor-interval": "1s",
                  "distributed.admin.system-monitor.interval": "2s"}


def warm_workers(client, ctx, trials) -> int:
    """Run ``trials`` (a tiny chunk: one short trial) once on every worker of ``client``'s
    cluster and drop the results: each worker then has imported longreach and loaded the
    compiled kernels (the numba cache), as a cluster that has already run has. Returns the
    number of workers warmed."""
    futs = [client.submit(run_chunk, ctx, trials, workers=[w], allow_other_workers=False, pure=False)
            for w in client.scheduler_info()["workers"]]
    client.gather(futs)
    client.cancel(futs)
    return len(futs)


def parallelism(workers: int = 1, scheduler: str | None = None) -> int:
    """How many chunks can run at once: the local workers, or the Dask cluster's worker
    threads (asked before anything is written; no dask or no scheduler: a ConfigError)."""
    if not scheduler:
        return max(1, int(workers))
    try:
        from distributed import Client
    except ImportError:
        raise ConfigError("--scheduler needs dask.distributed: pip install 'longreach[cluster]'") from None
    try:
        with Client(scheduler, timeout=10) as client:
            return max(1, sum(client.nthreads().values()))
    except (OSError, TimeoutError, ValueError) as exc:  # ValueError: 'nowhere', 'http://…' are no addresses
        raise ConfigError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None


def executor(ctx, chunks, workers: int = 1, scheduler: str | None = None, on_motion=None, provenance=None):
    """The generator of finished chunks for this run (see the module): lists of (trial row,
    samples), or on Dask ``trials.EncodedTrials`` (``provenance`` goes into each file)."""
    if scheduler:
        return _dask(ctx, chunks, scheduler, on_motion, provenance)
    if workers > 1 and len(chunks) > 1:
        return _processes(ctx, chunks, workers, on_motion)
    return _serial(ctx, chunks, on_motion)
