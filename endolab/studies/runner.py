"""Running a study: in this process, on a Dask ``LocalCluster``, or on any Dask scheduler.

:func:`run_study` looks up which trials the store already holds, cuts the rest into **chunks** (one
Dask task each, so that the scheduler's per-task cost, about a millisecond, is shared by many cheap
trials), keeps about two chunks per worker in flight and collects them with
:func:`distributed.as_completed` as they finish, in any order. Finished rows are buffered and written
to the store as one Parquet part every ``flush_s`` seconds (and at the end, and on Ctrl-C), so a
killed study loses at most the last few seconds of work and resumes where it stopped.

Chunk size: fixed with ``chunk_size``, or adaptive (default): the first chunks are small; later ones
are sized from the measured time per trial so that a chunk takes about ``target_chunk_s`` seconds, at
most ``max(1, pending / (4 workers))`` trials (every worker gets several chunks) and at most 10,000.
The results do not depend on it: each trial's seed comes from its coordinates only.

A trial that raises is recorded (``status="error"`` with the exception's type and message) and the
study goes on. A chunk whose task fails on the cluster (a worker killed, a function that cannot be
sent) is recorded the same way for each of its trials; ``retry_errors=True`` runs such trials again.
"""

from __future__ import annotations

import contextlib
import importlib.util
import math
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io import study_files
from ..io.provenance import git_state, package_versions, worker_name
from .claims import Claims
from .core import RESERVED_COLUMNS, Study, trial_seed
from .progress import make_progress
from .report import load_results
from .store import StudyStore

__all__ = ["StudyRun", "run_study", "run_in_process", "run_chunk", "default_workers"]

_MAX_CHUNK = 10_000
_FLUSH_ROWS = 50_000
_ERROR_CHARS = 2000


@dataclass(frozen=True)
class StudyRun:
    """What one :func:`run_study` call did.

    Attributes
    ----------
    study_id : str
    path : pathlib.Path
        The study's store directory.
    n_trials : int
        Trials in the study.
    n_skipped : int
        Trials already in the store (not run again).
    n_run : int
        Trials run by this call.
    n_failed : int
        Of those, trials that raised (recorded with ``status="error"``).
    wall_s : float
        Wall-clock time of this call, s.
    scheduler : str
        Where it ran (``"in-process"``, ``"LocalCluster (2 worker processes)"``, ``"Dask scheduler
        tcp://..."``), or ``"none"`` when every trial was already stored.
    dashboard_link : str or None
        The Dask dashboard, if there was one.
    n_elsewhere : int
        Trials this call left to another run on the same store, which held them when it got to them
        (see :mod:`endolab.studies.claims`).
    quarantined : tuple of str
        Parts this call found damaged or foreign and moved into ``parts/quarantine/`` (which and why);
        their trials were run again.
    """

    study_id: str
    path: Path
    n_trials: int
    n_skipped: int
    n_run: int
    n_failed: int
    wall_s: float
    scheduler: str
    dashboard_link: str | None = None
    n_elsewhere: int = 0
    quarantined: tuple = ()


def default_workers() -> int:
    """CPUs this process may use (its affinity mask where the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # macOS, Windows
        return max(1, os.cpu_count() or 1)


# ---- what runs on a worker -------------------------------------------------------------------------


def run_chunk(trial, entropy: int, items: list) -> list[dict]:
    """Run the trials ``items`` (``[(grid_index, trial_index, params), ...]``); one row dict each.

    This is the Dask task. Every row carries the parameters, the results (or the error), the
    coordinates, the seed, the trial's own run time and the worker.
    """
    worker = worker_name()
    return [_run_one(trial, entropy, g, t, params, worker) for g, t, params in items]


def _run_one(trial, entropy: int, g: int, t: int, params: dict, worker: str) -> dict:
    t0 = time.perf_counter()
    try:
        result = _check_row(trial(dict(params), trial_seed(entropy, g, t)), params)
        status, etype, emsg = "ok", None, None
    except Exception as exc:  # a failing trial is a result, not the end of the study
        result, status, etype, emsg = {}, "error", type(exc).__name__, str(exc)[:_ERROR_CHARS]
    elapsed = time.perf_counter() - t0
    return {
        **params,
        **result,
        "grid_index": g,
        "trial_index": t,
        "seed_entropy": int(entropy),
        "spawn_key": [g, t],
        "status": status,
        "error_type": etype,
        "error_message": emsg,
        "elapsed_s": elapsed,
        "worker": worker,
    }


def _check_row(row, params: dict) -> dict:
    if not isinstance(row, Mapping):
        raise InputError(
            f"the trial function must return a dict of results; it returned {type(row).__name__}"
        )
    out = {}
    for k, v in row.items():
        if not isinstance(k, str) or not k:
            raise InputError(f"the trial returned the key {k!r}; result names must be non-empty strings")
        if k in params or k in RESERVED_COLUMNS:
            raise InputError(f"the trial returned {k!r}, which is a parameter or reserved column; rename it")
        if isinstance(v, np.generic):
            v = v.item()
        if not isinstance(v, (bool, int, float, str, type(None))):
            raise InputError(
                f"the trial returned {k!r} = {type(v).__name__}; results must be numbers, strings, bools or "
                "None (reduce arrays to summary numbers inside the trial)"
            )
        out[k] = v
    return out


def _failed_rows(items: list, exc: BaseException) -> list[dict]:
    msg = f"the task failed on the cluster: {exc}"[:_ERROR_CHARS]
    return [
        {
            **params,
            "grid_index": g,
            "trial_index": t,
            "spawn_key": [g, t],
            "status": "error",
            "error_type": type(exc).__name__,
            "error_message": msg,
            "elapsed_s": float("nan"),
            "worker": None,
        }
        for g, t, params in items
    ]


# ---- chunking --------------------------------------------------------------------------------------


class _Chunker:
    """Hands out the pending trials in chunks, sized from the measured time per trial, claimed first."""

    def __init__(self, study: Study, pending: list, n_workers: int, chunk_size, target_s: float):
        self.study, self.pending, self.claims = study, pending, None
        self.fixed = None if chunk_size is None else _positive_int(chunk_size, "chunk_size")
        self.cap = max(1, min(_MAX_CHUNK, math.ceil(len(pending) / (4 * n_workers))))
        self.target_s, self.trial_s, self.n_seen = target_s, 0.0, 0

    def observe(self, rows: list[dict]) -> None:
        times = [r["elapsed_s"] for r in rows if math.isfinite(r["elapsed_s"])]
        self.trial_s += sum(times)
        self.n_seen += len(times)

    def size(self) -> int:
        if self.fixed is not None:
            return self.fixed
        if not self.n_seen:
            return max(1, min(self.cap, 4))
        per = max(self.trial_s / self.n_seen, 1e-6)
        return int(max(1, min(self.cap, self.target_s / per)))

    def next(self) -> list | None:
        keys = self.claims.take(self.size())  # no other run on this store computes them
        if not keys:
            return None
        return [(g, t, self.study.points[g]) for g, t in keys]


def _positive_int(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InputError(f"{name} must be an integer >= 1 or None (adaptive); got {value!r}")
    return int(value)


# ---- the store side: buffer, stamp and flush -------------------------------------------------------


class _Sink:
    """Collects rows, stamps them with the code version and writes a part every ``flush_s`` seconds."""

    def __init__(self, store: StudyStore, study: Study, chunker: _Chunker, progress, flush_s: float):
        self.store, self.study, self.chunker, self.progress = store, study, chunker, progress
        self.flush_s, self.buffer, self.t_flush = flush_s, [], time.monotonic()
        git = git_state()
        self.stamp = {
            "study_id": study.study_id,
            "seed_entropy": study.seed,
            "code_version": package_versions()["endolab"],
            "git_commit": git["commit"],
            "git_dirty": git["dirty"],
        }
        self.n_run = self.n_failed = 0

    def add(self, rows: list[dict]) -> None:
        self.chunker.observe(rows)
        failed = sum(r["status"] != "ok" for r in rows)
        self.n_run += len(rows)
        self.n_failed += failed
        self.buffer.extend(rows)
        self.progress.update(len(rows), failed)
        if len(self.buffer) >= _FLUSH_ROWS or time.monotonic() - self.t_flush >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        if self.buffer:
            done = {"finished_utc": time.strftime("%Y-%m-%dT%H:%M:%S+00:00", time.gmtime())}
            self.store.append(
                [{**r, **self.stamp, **done} for r in self.buffer], study_id=self.study.study_id
            )
            self.buffer = []
        self.t_flush = time.monotonic()


# ---- backends ------------------------------------------------------------------------------------


class _InProcess:
    label, dashboard_link, n_workers = "in-process", None, 1

    def run(self, study: Study, chunker: _Chunker, sink: _Sink) -> None:
        while (items := chunker.next()) is not None:
            sink.add(run_chunk(study.trial, study.seed, items))

    def close(self) -> None:
        pass


class _Dask:
    def __init__(self, client, *, owned: bool = False, cluster=None, label: str = ""):
        self.client, self.owned, self.cluster = client, owned, cluster
        self.n_workers = max(1, sum(int(n) for n in client.nthreads().values()))
        self.label = label or f"Dask scheduler {client.scheduler.address} ({self.n_workers} threads)"
        self.dashboard_link = _dashboard(client, local=cluster is not None)

    def run(self, study: Study, chunker: _Chunker, sink: _Sink) -> None:
        from distributed import as_completed

        futures, ac = {}, as_completed()

        def submit() -> None:
            items = chunker.next()
            if items is not None:
                fut = self.client.submit(run_chunk, study.trial, study.seed, items, pure=False)
                futures[fut] = items
                ac.add(fut)

        try:
            for _ in range(2 * self.n_workers):
                submit()
            for fut in ac:
                items = futures.pop(fut)
                try:
                    rows = fut.result()
                except Exception as exc:  # the task (not a trial) failed: record its trials
                    rows = _failed_rows(items, exc)
                sink.add(rows)
                submit()
        finally:
            if futures:
                self.client.cancel(list(futures))

    def close(self) -> None:
        if self.owned:
            with contextlib.suppress(Exception):
                self.client.close()
            if self.cluster is not None:
                with contextlib.suppress(Exception):
                    self.cluster.close()


def _dashboard(client, *, local: bool) -> str | None:
    if local and importlib.util.find_spec("bokeh") is None:
        return None  # distributed serves its dashboard only with bokeh installed
    with contextlib.suppress(Exception):
        return client.dashboard_link
    return None


def _backend(client, n_workers):
    if isinstance(client, str) and client == "inprocess":
        return _InProcess()
    if client is None or (isinstance(client, str) and client == "local"):
        return _local_cluster(n_workers)
    from distributed import Client

    if isinstance(client, Client):
        return _Dask(client)
    if isinstance(client, str) and client:
        try:
            c = Client(client, timeout="10s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError(
                f"client: could not connect to the Dask scheduler {client!r} ({exc}); check the address "
                "(e.g. tcp://host:8786) and that `dask scheduler` runs there"
            ) from None
        return _Dask(c, owned=True, label=f"Dask scheduler {client}")
    raise InputError(
        f"client must be None or 'local' (a LocalCluster), 'inprocess', a scheduler address such as "
        f"'tcp://host:8786', or a distributed.Client; got {client!r}"
    )


def _local_cluster(n_workers) -> _Dask:
    from distributed import Client, LocalCluster

    n = default_workers() if n_workers is None else _positive_int(n_workers, "n_workers")
    # dashboard on a free port: another cluster (or another user's) may hold the default 8787
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0")
    return _Dask(Client(cluster), owned=True, cluster=cluster, label=f"LocalCluster ({n} worker processes)")


# ---- the entry point -------------------------------------------------------------------------------


def run_study(
    study: Study,
    *,
    store=None,
    client=None,
    n_workers: int | None = None,
    chunk_size: int | None = None,
    progress=True,
    retry_errors: bool = False,
    flush_s: float = 2.0,
    target_chunk_s: float = 0.5,
) -> StudyRun:
    """Run every trial of ``study`` not yet in its store, streaming the rows into the store.

    Parameters
    ----------
    study : Study
    store : str or pathlib.Path, optional
        Store root; the study's results go to ``<store>/<name>-<study_id>/``. Default
        ``$ENDOLAB_STUDIES_DIR`` if set, else ``studies`` (relative to the working directory).
    client : None, "local", "inprocess", str or distributed.Client
        ``None`` / ``"local"``: a :class:`distributed.LocalCluster` of ``n_workers`` processes with one
        thread each, started for this call and closed after it. ``"inprocess"``: a plain loop in this
        process (for debugging: breakpoints and tracebacks work). A scheduler address
        (``"tcp://host:8786"``): connect to that cluster. A :class:`distributed.Client`: use it (it is
        not closed).
    n_workers : int, optional
        Worker processes of the LocalCluster (default: the CPUs this process may use).
    chunk_size : int, optional
        Trials per task; default adaptive (see the module docstring).
    progress : bool or callable
        ``True``: a tqdm bar with trials/s and the time left (notebook widget in Jupyter); ``False``:
        silent; a callable receives a dict per update (see :func:`~endolab.studies.progress.make_progress`).
    retry_errors : bool
        Run again the trials stored with ``status="error"`` (their newer rows supersede the old).
    flush_s : float
        Seconds between writes of a Parquet part.
    target_chunk_s : float
        Aimed-for run time of one adaptive chunk, s.

    Returns
    -------
    StudyRun

    Raises
    ------
    InputError
        ``study`` is not a :class:`Study`, a bad ``client`` / ``n_workers`` / ``chunk_size``, an
        unreachable scheduler, or a store that belongs to another study.
    """
    if not isinstance(study, Study):
        raise InputError(f"study must be an endolab.studies.Study; got {type(study).__name__}")
    t0 = time.perf_counter()
    st = StudyStore.for_study(study, store)
    st.open(study)
    done = st.done_keys(include_errors=not retry_errors)
    pending = [k for k in study.keys() if k not in done]
    skipped = study.n_trials - len(pending)
    if not pending:  # an unchanged, finished study costs nothing: no cluster, no write
        return StudyRun(
            study.study_id,
            st.path,
            study.n_trials,
            skipped,
            0,
            0,
            time.perf_counter() - t0,
            "none",
            quarantined=tuple(st.quarantined),
        )
    backend = _backend(client, n_workers)
    try:
        prog = make_progress(progress, study.name, study.n_trials, skipped)
        chunker = _Chunker(study, pending, backend.n_workers, chunk_size, float(target_chunk_s))
        claims = chunker.claims = Claims(
            st.path / "claims",
            list(study.keys()),
            pending,
            lambda: st.done_keys(include_errors=not retry_errors),
        )
    except BaseException:
        backend.close()
        raise
    sink = _Sink(st, study, chunker, prog, float(flush_s))
    try:
        prog.start(backend.dashboard_link, backend.label)
        backend.run(study, chunker, sink)
    finally:
        try:
            sink.flush()
        finally:
            claims.release()  # after the last rows are stored: another run may take over what is left
            prog.close()
            backend.close()
    return StudyRun(
        study.study_id,
        st.path,
        study.n_trials,
        skipped,
        sink.n_run,
        sink.n_failed,
        time.perf_counter() - t0,
        backend.label,
        backend.dashboard_link,
        n_elsewhere=claims.n_elsewhere,
        quarantined=tuple(st.quarantined),
    )


def run_in_process(study: Study, *, progress=False):
    """Every trial of ``study``, run in this process in a temporary store; the rows as stored.

    The direct path of an experiment's Monte-Carlo table: the same trials, seeds and stored rows as
    ``run_study(study, client=...)`` on any cluster, read back with :func:`~endolab.studies.load_results`
    (so the experiment's converter sees exactly what it sees after a cluster run), with nothing left
    on disk.

    Parameters
    ----------
    study : Study
    progress : bool or callable
        As for :func:`run_study` (default silent).

    Returns
    -------
    pandas.DataFrame
        One row per trial, sorted by ``(grid_index, trial_index)``.
    """
    if not isinstance(study, Study):
        raise InputError(f"study must be an endolab.studies.Study; got {type(study).__name__}")
    with study_files.temporary_store() as root:
        run_study(study, store=root, client="inprocess", progress=progress)
        return load_results(study, root)
