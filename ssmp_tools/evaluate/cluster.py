"""Where a study's jobs run: a local process pool (the default) or a Dask distributed cluster.

Both are ``concurrent.futures`` executors, so the study submits the same jobs
(:func:`ssmp_tools.evaluate.spec.run_one`, the track calibrations) the same way and gets the same
results: every job carries its seed and reads the study's config snapshot, and nothing depends
on which worker runs it. With ``scheduler`` the jobs go to the Dask scheduler at that address
(``tcp://host:8786``); its workers need this project installed (``pip install '.[cluster]'``)
and the study's output directory at the same path (a shared file system), because each job
reads the config snapshot there and writes its figure there.
"""

from __future__ import annotations

from collections.abc import Iterator
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import contextmanager

from ssmp_tools.evaluate.spec import EvaluationError

CONNECT_TIMEOUT_S = 30.0  # how long to wait for the scheduler before giving up


@contextmanager
def job_executor(workers: int, scheduler: str | None = None) -> Iterator[Executor]:
    """A process pool of ``workers`` processes, or with ``scheduler`` an executor on the Dask
    cluster there (``workers`` is then the cluster's business). :class:`EvaluationError`, one
    line, if ``distributed`` is not installed or the scheduler cannot be reached."""
    if scheduler is None:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            yield pool
        return
    try:
        from distributed import Client
    except ImportError:
        raise EvaluationError(
            f"scheduler: {scheduler!r} needs Dask distributed: pip install '.[cluster]'"
        ) from None
    try:
        client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as exc:
        raise EvaluationError(f"scheduler: cannot reach {scheduler!r} ({exc})") from None
    try:
        with client.get_executor(pure=False) as executor:  # every job runs, none is deduplicated
            yield executor
    finally:
        client.close()
