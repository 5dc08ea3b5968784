"""Running a campaign: every missing run, in this process, on a local process pool or on a Dask
cluster, each finished run written at once to the results database; then the report.

Execution: a local process pool by default (``concurrent.futures.ProcessPoolExecutor``), or an
existing Dask cluster (``dask="tcp://..."``, ``"local"`` for a LocalCluster) through the same
``concurrent.futures`` interface (``Client.get_executor(pure=False)``). Each finished run is
written at once to ``DIR/campaign.sqlite`` (`campaign_store`), so an interrupted campaign loses
only the runs in flight and ``resume=True`` runs the missing ones. A run that raises (an FMU
error, a metric that raises) is recorded as failed with its message; the campaign goes on. A
run whose worker process dies (a crash inside an FMU) is re-run alone once, then recorded as
failed. Ctrl-C stops the pool's workers at once; the runs in flight are then missing, not
failed, and the report written then says it covers only part of the planned runs. Workers
keep their extracted FMUs per process (the master's FMUUnit cache) and record every
communication step (the scenario's output_interval is not used: the metrics need every step);
traces are decimated to every ``trace_every``-th row.
"""

from __future__ import annotations

import concurrent.futures as cf
import datetime as _dt
import json
import math
import multiprocessing
import os
import socket
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from . import metrics as _metrics
from .campaign import BACKENDS, Campaign, CampaignError, RunPlan, _flat_parameters, check_runs
from .campaign_store import DB_NAME, Store

EXIT_REQUIREMENT_FAILED = 1
EXIT_INTERRUPTED = 130

_WORKER_METRICS: dict[str, object] = {}        # per process: dotted name -> function


# ==============================================================================================
# One run (in a worker process, a Dask worker, or here)
# ==============================================================================================

def execute_run(plan: RunPlan, index: int, factors: dict) -> dict:
    """Fly run `index` with its factor values; never raises: failures come back as records."""
    from .master import CoSimError, run
    if _STARTED is not None:
        _STARTED.put(index)
    t0 = time.perf_counter()
    rec = {"index": index, "status": "ok", "error": None, "metrics": {}, "stop_reason": None,
           "sim_time_s": None, "worker": f"{socket.gethostname()}:{os.getpid()}", "trace": None}
    res = None
    try:
        spec = plan.spec_for(index, factors)
        flat = _flat_parameters(plan.spec.system, plan.spec.parameters, plan.fixed, factors)
        customs = []
        for ref in plan.custom_metrics:
            if ref not in _WORKER_METRICS:
                _WORKER_METRICS[ref] = _metrics.resolve(ref, plan.search_dir)
            customs.append((ref, _WORKER_METRICS[ref]))
        res = run(spec, progress=False)
        rec["stop_reason"], rec["sim_time_s"] = res.stop_reason, res.final_time
        rec["metrics"] = _metrics.compute(res, flat, list(plan.builtin_metrics), customs)
    except CoSimError as exc:
        rec["status"], rec["error"] = "failed", str(exc)
        rec["stop_reason"] = "error"
        if res is None and exc.partial is not None:
            res = exc.partial
            rec["sim_time_s"] = res.final_time
    except Exception as exc:  # noqa: BLE001 - every failure is recorded, the campaign goes on
        rec["status"], rec["error"] = "failed", f"{type(exc).__name__}: {exc}"
        rec["stop_reason"] = rec["stop_reason"] or "error"
    if res is not None and len(res.time) and plan.wants_trace(index, rec["status"] != "ok"):
        n = len(res.time)
        keep = list(range(0, n, plan.trace_every))
        if keep[-1] != n - 1:
            keep.append(n - 1)
        rec["trace"] = (list(res.columns), res.time[keep].copy(), res.data[keep].copy())
    rec["wall_time_s"] = time.perf_counter() - t0
    return rec


# ==============================================================================================
# The campaign run
# ==============================================================================================

@dataclass
class Outcome:
    summary: dict
    report: str
    exit_status: int
    interrupted: bool = False
    ran: int = 0


def _write_trace(out_dir: Path, rec: dict):
    cols, t, data = rec["trace"]
    d = out_dir / "traces"
    d.mkdir(exist_ok=True)
    table = np.column_stack([t, data]) if len(t) else np.empty((0, 1 + len(cols)))
    np.savetxt(d / f"run_{rec['index']:05d}.csv", table, delimiter=",", header=",".join(["time"] + cols),
               comments="", fmt="%.10g")


def _open_store(campaign: Campaign, out_dir: Path, backend: str, resume: bool, warn: Callable[[str], None]) -> Store:
    from .files import source_hash
    out_dir.mkdir(parents=True, exist_ok=True)
    store = Store(out_dir / DB_NAME)
    meta, done = store.meta(), store.done()
    dhash = campaign.definition_hash(backend)
    if "definition_hash" in meta and meta["definition_hash"] != dhash:
        if resume or done:
            store.close()
            raise CampaignError(
                f"{out_dir / DB_NAME} holds campaign {meta.get('name')!r} (definition {meta.get('definition_hash')}), "
                f"not this definition of {campaign.name!r} ({dhash}, backend {backend}); its runs would not "
                f"match: use another --out folder")
    if done and not resume:
        store.close()
        raise CampaignError(f"{out_dir / DB_NAME} already holds {len(done)} run(s) of this campaign: "
                            f"use --resume to run the missing ones, or another --out folder")
    src = source_hash()[:12]
    if done and meta.get("model_source_hash") not in (None, src):
        warn(f"campaign {campaign.name}: the models changed since the recorded runs "
             f"({meta['model_source_hash']} -> {src}); resumed runs use the new models")
    if not done:                         # a new database, or one whose campaign never finished a run
        store.set_meta({"name": campaign.name, "definition_hash": dhash, "source": campaign.source,
                        "seed": campaign.seed, "backend": backend, "model_source_hash": src,
                        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                        "campaign_toml": campaign.doc.get("__text__", json.dumps(
                            {k: v for k, v in campaign.doc.items() if k != "__text__"}, default=str))})
    return store


_STARTED_CTX = multiprocessing.get_context()
_STARTED = None        # in a pool worker: the queue that learns which runs started


def _pool_worker_init(started):
    """Pool workers leave Ctrl-C to the campaign process, which stops them (see _shutdown), and
    report each run they start (to find the run that was in flight when a worker died)."""
    import signal
    global _STARTED
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _STARTED = started


def _make_executor(workers: int, dask, started=None):
    """(executor, closer): a process pool, or the concurrent.futures face of a Dask client."""
    if dask is None:
        return cf.ProcessPoolExecutor(max_workers=workers, mp_context=_STARTED_CTX, initializer=_pool_worker_init,
                                      initargs=(started,)), None
    try:
        from distributed import Client, LocalCluster
    except ImportError:  # pragma: no cover
        raise CampaignError("--dask needs the 'distributed' package (pip install distributed)") from None
    closers = []
    if isinstance(dask, Client):
        client = dask
    elif dask == "local":
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
        closers += [client.close, cluster.close]
    else:
        try:
            client = Client(str(dask), timeout="10s")
        except (OSError, ValueError, TypeError) as exc:   # unreachable, or not an address
            raise CampaignError(f"--dask {dask!r}: cannot reach a Dask scheduler there (expected 'local' or an "
                                f"address such as tcp://host:8786): {' '.join(str(exc).split())}") from None
        closers.append(client.close)

    def close():
        for c in closers:
            try:
                c()
            except Exception:  # noqa: BLE001
                pass
    # pure=False: runs with equal arguments must never be merged into one task
    return client.get_executor(pure=False), close


def _progress(total: int, enabled: bool | None, name: str):
    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled or total == 0:
        return None
    from tqdm import tqdm
    return tqdm(total=total, unit="run", desc=name, dynamic_ncols=True, mininterval=0.5)


def run_campaign(campaign: Campaign, out_dir: str | Path, *, workers: int | None = None, dask=None,
                 resume: bool = False, runs: int | None = None, backend: str | None = None,
                 fmu_dir: str | Path | None = None, progress: bool | None = None, plots: bool = True,
                 traces=None, warn: Callable[[str], None] | None = None) -> Outcome:
    """Run the campaign's missing runs into out_dir, then write its report.

    workers: processes of the local pool (default: the CPU count); 0 runs in this process.
    dask: None, "local" (a LocalCluster of `workers` processes), a scheduler address or a
    distributed.Client. runs: only the first N runs (default: the campaign's `runs`).
    warn: called with each warning (default: `warnings.warn`).
    """
    out_dir = Path(out_dir)
    backend = backend or campaign.backend
    if backend not in BACKENDS:
        raise CampaignError(f"backend = {backend!r}; allowed: {', '.join(BACKENDS)}")
    n = check_runs(campaign.runs if runs is None else runs)
    if workers is None:
        workers = os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
        raise CampaignError(f"--workers = {workers!r} must be an integer >= 0 (0: in this process)")
    all_factors = campaign.all_factors(n)          # every run's values, checked before anything runs
    store = _open_store(campaign, out_dir, backend, resume, warn or (lambda m: warnings.warn(m, stacklevel=3)))
    try:
        done = store.done()
        todo = [i for i in range(n) if i not in done]
        factors = {i: all_factors[i] for i in todo}
        fdir = None
        if backend == "fmu" and todo:
            from .runner import default_fmu_dir, ensure_fmus
            d = Path(fmu_dir) if fmu_dir else default_fmu_dir()
            ensure_fmus(d, sorted(set(campaign.system.components.values())))   # build once, here
            # the same machine (a pool, a LocalCluster) shares this folder; remote Dask workers use
            # their own per-version cache unless --fmus names a (shared) folder
            fdir = str(d.resolve()) if (dask is None or dask == "local" or fmu_dir) else None
        plan = campaign.plan(fdir, backend, traces)
        interrupted = False
        t_start = time.perf_counter()
        ui = {"bar": None}                  # the progress bar, made once the workers exist
        counts = {"ok": 0, "failed": 0}

        def make_bar():
            if ui["bar"] is None:
                ui["bar"] = _progress(len(todo), progress, campaign.name)

        def record(rec):
            i = rec["index"]
            store.record({k: v for k, v in rec.items() if k != "trace"}, campaign.group_of(factors[i]), factors[i])
            if rec.get("trace") is not None:
                _write_trace(out_dir, rec)
            counts[rec["status"]] += 1
            bar = ui["bar"]
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(f"ok {counts['ok']}, failed {counts['failed']}, "
                                    f"remaining {len(todo) - counts['ok'] - counts['failed']}")

        try:
            if todo and workers == 0 and dask is None:
                make_bar()
                for i in todo:
                    record(execute_run(plan, i, factors[i]))
            elif todo:
                n_workers = min(workers or 1, len(todo)) if dask is None else (workers or 2)
                _run_pool(plan, todo, factors, n_workers, dask, record, make_bar)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            if ui["bar"] is not None:
                ui["bar"].close()
        elapsed = time.perf_counter() - t_start
        from .campaign_report import write_report
        summary, text = write_report(campaign, store, out_dir, plots=plots, runs_planned=n, factors=all_factors,
                                     extra={"backend": backend, "elapsed_s": elapsed, "runs_this_session":
                                            counts["ok"] + counts["failed"], "interrupted": interrupted,
                                            "executor": "in-process" if (workers == 0 and dask is None) else
                                            ("dask" if dask is not None else f"process pool ({workers})")})
    finally:
        store.close()
    status = EXIT_INTERRUPTED if interrupted else exit_status(summary)
    return Outcome(summary, text, status, interrupted, counts["ok"] + counts["failed"])


def exit_status(summary: dict) -> int:
    """0 when every requirement is met, EXIT_REQUIREMENT_FAILED when one fails or cannot be
    decided yet (a report over part of the planned runs)."""
    return 0 if summary["requirements_passed"] is True else EXIT_REQUIREMENT_FAILED


def _failed(i: int, error: str) -> dict:
    return {"index": i, "status": "failed", "error": error, "metrics": {}, "stop_reason": "error",
            "sim_time_s": None, "wall_time_s": None, "worker": None, "trace": None}


def _run_pool(plan, todo, factors, workers, dask, record, make_bar):
    """Submit every run, record each as it finishes.

    A worker process that dies (a crash inside an FMU) breaks a ProcessPoolExecutor and every
    unfinished run in it. The runs that had started and not finished are the suspects: each is
    re-run alone in a fresh one-process pool (a second death records it as failed); the runs
    that had not started go to a new pool.
    """
    from concurrent.futures.process import BrokenProcessPool
    pending = list(todo)
    idle_breaks = 0
    while pending:
        started = _STARTED_CTX.SimpleQueue() if dask is None else None
        executor, close = _make_executor(workers, dask, started)
        broken = []
        try:
            futures = {executor.submit(execute_run, plan, i, factors[i]): i for i in pending}
            pending = []
            make_bar()                       # after the pool has forked its workers
            for fut in cf.as_completed(futures):
                i = futures[fut]
                try:
                    rec = fut.result()
                except BrokenProcessPool:
                    broken.append(i)
                    continue
                except Exception as exc:  # noqa: BLE001 - e.g. a Dask worker lost: the run failed
                    rec = _failed(i, f"executor: {type(exc).__name__}: {exc}")
                record(rec)
        except BaseException:
            _shutdown(executor, cancel=True)
            if close:
                close()
            raise
        _shutdown(executor, cancel=False)
        if close:
            close()
        if not broken:
            continue
        ran = set()
        while not started.empty():
            ran.add(started.get())
        ran &= set(broken)
        idle_breaks = 0 if ran else idle_breaks + 1
        if idle_breaks >= 2:
            raise CampaignError("the worker processes died twice before starting a run: the process pool "
                                "cannot work here (memory? a broken installation?)")
        for i in sorted(broken):
            if i not in ran:
                pending.append(i)
                continue
            alone, _ = _make_executor(1, None, None)
            try:
                record(alone.submit(execute_run, plan, i, factors[i]).result())
            except BrokenProcessPool:
                record(_failed(i, "the worker process died during this run (twice, the second time alone): "
                                  "a crash inside an FMU?"))
            finally:
                _shutdown(alone, cancel=False)


def _shutdown(executor, cancel: bool):
    """Shut an executor down; with cancel (an interrupt), stop this pool's own worker processes
    at once: the runs in flight are lost (not recorded) and a resume runs them again."""
    if cancel and isinstance(executor, cf.ProcessPoolExecutor):
        for proc in list((getattr(executor, "_processes", None) or {}).values()):
            try:
                proc.terminate()
            except Exception:  # noqa: BLE001
                pass
    try:
        executor.shutdown(wait=not cancel, cancel_futures=cancel)
    except TypeError:            # distributed's ClientExecutor: no cancel_futures
        if cancel:
            for f in list(getattr(executor, "_futures", ())):
                try:
                    f.cancel()
                except Exception:  # noqa: BLE001
                    pass
        executor.shutdown(wait=not cancel)


def run_single(campaign: Campaign, index: int, *, backend: str | None = None, fmu_dir=None):
    """Re-run one run of the campaign here, from the file and its index: (record, factors).

    The record is what a campaign stores for the run (status, metrics, ...), with a full-rate
    trace.
    """
    facs = campaign.factors(index)          # checked like every run's values
    backend = backend or campaign.backend
    fdir = None
    if backend == "fmu":
        from .runner import default_fmu_dir
        fdir = str(Path(fmu_dir) if fmu_dir else default_fmu_dir())
    plan = campaign.plan(fdir, backend, "all")
    plan.trace_every = 1
    rec = execute_run(plan, index, facs)
    return rec, facs


def open_results(campaign: Campaign, out_dir: str | Path) -> Store:
    """The existing results database in out_dir, of this campaign's definition (CampaignError
    else: a report of other runs would be misread)."""
    store = Store(Path(out_dir) / DB_NAME, create=False)
    meta = store.meta()
    backend = meta.get("backend", campaign.backend)
    if "definition_hash" in meta and meta["definition_hash"] != campaign.definition_hash(backend):
        store.close()
        raise CampaignError(f"{store.path} holds campaign {meta.get('name')!r} (definition "
                            f"{meta['definition_hash']}), not this definition of {campaign.name!r} "
                            f"({campaign.definition_hash(backend)}, backend {backend}): its report would "
                            f"not describe these runs")
    return store


def recorded_runs(campaign: Campaign, out_dir: str | Path, indices, backend: str | None = None) -> dict[int, dict]:
    """The runs `indices` as out_dir's database recorded them, if it holds this definition
    (else none: there is nothing to compare with)."""
    path = Path(out_dir) / DB_NAME
    if not path.exists():
        return {}
    store = Store(path, create=False)
    try:
        if store.meta().get("definition_hash") != campaign.definition_hash(backend or campaign.backend):
            return {}
        wanted = set(indices)
        return {r["index"]: r for r in store.rows() if r["index"] in wanted}
    finally:
        store.close()


def same_result(recorded: dict, rec: dict) -> bool:
    """Whether a re-run gave the recorded status and, bit for bit, the recorded metrics."""
    new = rec["metrics"]
    return (recorded["status"] == rec["status"] and set(recorded["metrics"]) == set(new)
            and all((math.isnan(a) and math.isnan(new[k])) or a == new[k] for k, a in recorded["metrics"].items()))
