"""Run independent sweep points with resume: each finished point is stored at once.

A point's result is a JSON file named by a hash of its full input, written
atomically, so an interrupted sweep resumes without redoing finished points and
a changed input never reuses a stale result.  Points run in this process (the
numba kernels use every core) or through Dask: a LocalCluster with
`scheduler="local"` or an existing cluster by address.  A failing point is
retried, then reported, without losing the others.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from tqdm.auto import tqdm

from .errors import InputError
from .io import read_json, write_json


class PointFailed(RuntimeError):
    """A point that failed for a reason a retry cannot change (e.g. a DEM blow-up):
    reported at once, not retried, and the sweep goes on."""


def point_key(task: dict) -> str:
    blob = json.dumps(task, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


@dataclass
class SweepOutcome:
    results: list          # result dicts in task order (None where failed)
    failed: list           # (task, error message)
    reused: int            # points taken from the store


def _run_with_retries(fn, task, retries):
    err = None
    for _ in range(retries + 1):
        try:
            return fn(task), None
        except PointFailed as exc:
            return None, f"{type(exc).__name__}: {exc}"
        except InputError:
            raise  # bad input is the user's to fix, not a failed point: stop at once
        except Exception as exc:  # a failed point must not kill the sweep
            err = f"{type(exc).__name__}: {exc}"
    return None, err


def run_points(fn: Callable[[dict], dict], tasks: list[dict], store_dir: str | Path | None = None,
               *, scheduler: str | None = None, retries: int = 1, progress: bool = True,
               desc: str = "points", workers: int | None = None) -> SweepOutcome:
    store = Path(store_dir) if store_dir is not None else None
    if store is not None:
        store.mkdir(parents=True, exist_ok=True)
    results: list = [None] * len(tasks)
    todo, reused = [], 0
    for idx, task in enumerate(tasks):
        f = store / f"{point_key(task)}.json" if store is not None else None
        if f is not None and f.is_file():
            try:
                rec = read_json(f)
                if rec.get("task") == json.loads(json.dumps(task, default=str)):
                    results[idx] = rec["result"]
                    reused += 1
                    continue
            except Exception:
                pass  # unreadable record: recompute
        todo.append(idx)

    failed = []

    def done(idx, res, err):
        if err is not None:
            failed.append((tasks[idx], err))
            return
        results[idx] = res
        if store is not None:
            write_json(store / f"{point_key(tasks[idx])}.json", {"task": tasks[idx], "result": res})

    bar = tqdm(total=len(tasks), initial=reused, desc=desc, disable=not progress, unit="pt")
    if scheduler is None:
        for idx in todo:
            res, err = _run_with_retries(fn, tasks[idx], retries)
            done(idx, res, err)
            bar.update(1)
    else:
        from dask.distributed import Client, LocalCluster, as_completed   # dask: only for a cluster
        cluster = None
        if scheduler == "local":
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None)
            client = Client(cluster)
        else:
            client = Client(scheduler)
        try:
            futs = {client.submit(_run_with_retries, fn, tasks[i], retries, pure=False): i for i in todo}
            for fut in as_completed(futs):
                res, err = fut.result()
                done(futs[fut], res, err)
                bar.update(1)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    bar.close()
    return SweepOutcome(results=results, failed=failed, reused=reused)
