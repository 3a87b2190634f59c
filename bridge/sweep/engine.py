"""The distributed engine: Dask.

Embedded by default: `Engine()` makes a `distributed.LocalCluster` on 127.0.0.1 (one single-threaded worker
process per core, or `workers`; no dashboard), used for the command and closed with it. `Engine(address=
"tcp://HOST:8786")` joins an existing scheduler instead (`dask scheduler` / `dask worker` started by whoever
runs the cluster; every worker needs this project installed). Each task is `bridge.sweep.worker.run_isolated`:
the run itself in a fresh process with a wall-time limit, so a crashed or hung run never takes a worker down.

`Engine.run_all(specs, ...)` submits runs, records every attempt and every final row in the ResultStore as
they finish (in any order), resubmits failed and hung runs up to `retries` times (a worker lost under a task
counts as a failed attempt too), and keeps a progress bar: runs done, failed, and the best speed so far among
the good runs (no fall, amplitude held, all steps walked). The bound is per session: a run still failed or hung
after its `retries` is recorded with that status, and a resumed sweep (ResultStore.pending) gives it another
`1 + retries` attempts, numbered on from the ones already recorded.
"""
from __future__ import annotations

import logging
import math
import os
import sys
from typing import Callable

from bridge.sweep.design import RunSpec
from bridge.sweep.store import FINAL, ResultStore, good
from bridge.sweep.worker import ROOT, run_isolated


def _ensure_importable() -> None:
    """Worker processes of the local cluster start fresh interpreters: give them this checkout first on the
    path (as the command has it), so they import the same code."""
    parts = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    if str(ROOT) not in parts:
        os.environ["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + parts)


class Engine:
    """A Dask client on an embedded local cluster or an existing one (module docstring)."""

    def __init__(self, address: str | None = None, workers: int | None = None, connect_timeout: float = 20.0):
        from dask.distributed import Client, LocalCluster

        self.address = address
        self.cluster = None
        if address is None:
            _ensure_importable()
            n = workers or max(1, os.cpu_count() or 1)
            self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                        dashboard_address=None, silence_logs=logging.ERROR)
            self.client = Client(self.cluster)
        else:
            try:
                self.client = Client(address, timeout=connect_timeout)
            except OSError as e:  # distributed raises a bare OSError on a timeout
                raise ConnectionError(f"--address {address}: no Dask scheduler answered within "
                                      f"{connect_timeout:g} s ({e})") from None
        self.workers = len(self.client.scheduler_info().get("workers", {})) or (workers or 1)

    def close(self) -> None:
        try:
            self.client.close()
        finally:
            if self.cluster is not None:
                self.cluster.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ---- generic tasks (the optimiser's model screen) -------------------------------------------------------
    def map(self, fn: Callable, items: list) -> list:
        futures = self.client.map(fn, items, pure=False)
        return self.client.gather(futures)

    # ---- sweep runs -------------------------------------------------------------------------------------
    def run_all(self, store: ResultStore, run_specs: list[RunSpec], *, timeout: float, retries: int,
                keep_runs: bool = False, progress: bool = True, desc: str = "sweep",
                on_row: Callable[[dict], None] | None = None) -> dict:
        """Run `run_specs` (see the module docstring); counts {"done", "failed", "best"}. Stopping it (Ctrl-C,
        SIGTERM) cancels what is in flight: the rows recorded stay, a resumed sweep does the rest."""
        from dask.distributed import as_completed

        total = len(store.specs)
        already = len(store.rows)
        counts = {"done": already, "failed": sum(1 for r in store.rows.values() if r["status"] not in FINAL),
                  "best": max((r["speed_cm_s"] for r in store.rows.values() if good(r)), default=math.nan)}
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=total, initial=already, unit="run", desc=desc, file=sys.stderr, dynamic_ncols=True)
            bar.set_postfix_str(self._postfix(counts))
        tries: dict[str, int] = {}  # attempts in this session
        specs_by_id = {s.run_id: s for s in run_specs}
        run_of: dict[str, tuple[str, int]] = {}  # task key -> (run id, attempt number over all sessions)
        live: list = []

        def submit(spec: RunSpec):
            tries[spec.run_id] = tries.get(spec.run_id, 0) + 1
            number = store.tries.get(spec.run_id, 0) + 1
            store.tries[spec.run_id] = number  # reserved: the attempt is recorded under it when it ends
            run_dir = str(store.folder / "runs" / spec.run_id) if keep_runs else None
            if run_dir is not None:
                (store.folder / "runs").mkdir(exist_ok=True)
            fut = self.client.submit(run_isolated, spec.to_dict(), timeout, run_dir, pure=False,
                                     key=f"run-{spec.run_id}-{number}-{os.getpid()}-{id(store)}")
            run_of[fut.key] = (spec.run_id, number)
            live.append(fut)
            return fut

        pending = as_completed([submit(s) for s in run_specs])
        try:
            for fut in pending:
                rid, number = run_of[fut.key]
                spec = specs_by_id[rid]
                try:
                    row = fut.result()
                except Exception as e:  # the task itself failed (a worker lost under it, a serialisation error)
                    row = {"status": "failed", "message": f"task failed: {type(e).__name__}: {e}"[:300]}
                fut.release()
                store.attempt(spec, number, row)
                if row.get("status") not in FINAL and tries[rid] <= retries:
                    pending.add(submit(spec))
                    continue
                before = store.rows.get(rid)
                final = store.record(spec, number, row)
                if before is None:
                    counts["done"] += 1
                elif before["status"] not in FINAL:
                    counts["failed"] -= 1  # a failed run of an earlier session, retried: counted once
                if final["status"] not in FINAL:
                    counts["failed"] += 1
                if good(final) and not (final["speed_cm_s"] <= counts["best"]):
                    counts["best"] = final["speed_cm_s"]
                if on_row is not None:
                    on_row(final)
                if bar is not None:
                    bar.update(1 if before is None else 0)
                    bar.set_postfix_str(self._postfix(counts))
        finally:
            if bar is not None:
                bar.close()
            for f in live:
                if not f.done():
                    f.cancel()
        return counts

    @staticmethod
    def _postfix(c: dict) -> str:
        best = f"{c['best']:.2f} cm/s" if math.isfinite(c["best"]) else "-"
        return f"failed {c['failed']}, best {best}"


__all__ = ["Engine"]
