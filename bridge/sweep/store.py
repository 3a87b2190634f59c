"""A sweep's output folder: what is done, so that a stopped sweep resumes where it was.

    OUT/sweep.json      the sweep (its file's tables) and every run's id and digest: a folder holding a
                        different sweep is refused
    OUT/results.csv     one row per finished run (ok, invalid, or failed / hung after its last retry):
                        parameters, perturbation case, speed, fell, amplitude held, steps, wall time, ...
    OUT/attempts.jsonl  every attempt, also the failed and hung ones that were retried (numbered over all the
                        sessions of the sweep)

A run whose row is failed or hung is pending again when the sweep resumes (`pending`): it is retried, its
attempts numbered on from those already in attempts.jsonl, and its new row replaces the old one (the table is
rewritten whole then, to a temporary file moved over it, so it keeps one row per run).
    OUT/runs/RUN_ID/    the run folders, when the sweep keeps them (keep_runs)

Rows are appended whole (one write each, flushed and synced), so a sweep killed at any moment leaves a table of
complete rows (a torn last line, if the machine itself went down mid-write, is dropped on reading). Why CSV and
not Parquet: it is appended a row at a time as runs finish (a Parquet file is written whole), it is read by
anything, and it needs no dependency.
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path

from bridge.sweep.design import PERTURBATION_KEYS, RunSpec

RESULTS = "results.csv"
ATTEMPTS = "attempts.jsonl"
MANIFEST = "sweep.json"
METRICS = ("speed_cm_s", "fell", "amplitude_held", "amplitude_deg_mean", "amplitude_deg_sd", "steps",
           "stopped_because", "displacement_m", "duration_s", "predicted_speed_cm_s", "wall_s")
FINAL = ("ok", "invalid")  # statuses that are never retried


def columns(param_names) -> list[str]:
    return (["run_id", "point", "case", "status", "attempts"] + [f"param.{n}" for n in param_names]
            + [f"case.{k}" for k in PERTURBATION_KEYS] + list(METRICS) + ["message", "worker", "digest"])


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    return str(v)


def parse_cell(s: str):
    """A results.csv cell back to a value: '' -> None, true/false -> bool, numbers -> int/float."""
    if s == "":
        return None
    if s in ("true", "false"):
        return s == "true"
    try:
        return int(s)
    except ValueError:
        pass
    try:
        return float(s)
    except ValueError:
        return s


class ResultStore:
    """The output folder of one sweep (module docstring)."""

    def __init__(self, folder: str | Path, manifest: dict, run_specs: list[RunSpec], param_names, *,
                 fixed: bool = True):
        """`fixed`: the runs are known up front (a sweep: the folder must hold the same ones); otherwise (the
        optimiser's trials, made as it goes) the manifest itself must match and runs are `register`ed."""
        self.folder = Path(folder)
        self.fixed = fixed
        if self.folder.exists() and not self.folder.is_dir():
            raise ValueError(f"--out {self.folder}: exists and is not a folder")
        if not self.folder.parent.exists():
            raise ValueError(f"--out {self.folder}: the parent folder {self.folder.parent} does not exist")
        self.folder.mkdir(exist_ok=True)
        self.columns = columns(param_names)
        self.specs = {s.run_id: s for s in run_specs}
        digests = {s.run_id: s.digest for s in run_specs}
        man_path = self.folder / MANIFEST
        if man_path.exists():
            old = json.loads(man_path.read_text())
            same = (old.get("digests") == digests) if fixed else (
                json.loads(json.dumps(dict(manifest, runs=0, digests={}), default=str)) ==
                dict(old, runs=0, digests={}))
            if not same:
                raise ValueError(f"--out {self.folder}: holds a different sweep (its {MANIFEST} has other runs); "
                                 f"give another folder, or delete it to start again")
        else:
            if (self.folder / RESULTS).exists():
                raise ValueError(f"--out {self.folder}: has a {RESULTS} but no {MANIFEST}: not a sweep folder")
            body = dict(manifest, runs=len(run_specs), digests=digests)
            tmp = man_path.with_name(MANIFEST + ".tmp")
            tmp.write_text(json.dumps(body, indent=1, default=str))
            os.replace(tmp, man_path)
        self.rows: dict[str, dict] = {}
        self._in_file: set[str] = set()  # run ids with a row in results.csv (superseding one rewrites the table)
        self._load()
        self.tries: dict[str, int] = {}  # run id -> attempts recorded so far, over all sessions
        self._load_attempts()
        new = not (self.folder / RESULTS).exists() or (self.folder / RESULTS).stat().st_size == 0
        self._fh = open(self.folder / RESULTS, "a", newline="")
        if new:
            self._write_line(self.columns)
        self._attempts = open(self.folder / ATTEMPTS, "a")

    def _load(self) -> None:
        path = self.folder / RESULTS
        if not path.exists():
            return
        text = path.read_text()
        if text and not text.endswith("\n"):  # a torn last line: drop it
            text = text[: text.rfind("\n") + 1]
            with open(path, "w", newline="") as fh:
                fh.write(text)
        rows = list(csv.reader(io.StringIO(text)))
        if not rows:
            return
        header = rows[0]
        if header != self.columns:
            raise ValueError(f"--out {self.folder}: {RESULTS} has other columns than this sweep's")
        for r in rows[1:]:
            if len(r) != len(header):
                continue
            row = {k: parse_cell(v) for k, v in zip(header, r)}
            self._in_file.add(row["run_id"])
            if not self.fixed or (row["run_id"] in self.specs and row["digest"] == self.specs[row["run_id"]].digest):
                self.rows[row["run_id"]] = row  # a later row of the same run (a retry) supersedes an earlier one

    def _load_attempts(self) -> None:
        path = self.folder / ATTEMPTS
        if not path.exists():
            return
        for line in path.read_text().splitlines():
            try:
                rec = json.loads(line)
            except ValueError:  # a torn last line
                continue
            rid = rec.get("run_id")
            spec = self.specs.get(rid)
            if spec is not None and rec.get("digest", spec.digest) != spec.digest:
                continue  # an attempt of another version of the run
            self.tries[rid] = max(self.tries.get(rid, 0), int(rec.get("attempt", 0)))

    def register(self, run_specs: list[RunSpec]) -> None:
        """Runs made as the optimiser goes (fixed=False)."""
        for s in run_specs:
            self.specs[s.run_id] = s

    def _write_line(self, cells) -> None:
        buf = io.StringIO()
        csv.writer(buf).writerow(cells)
        self._fh.write(buf.getvalue())
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def pending(self) -> list[RunSpec]:
        """What a resumed sweep does: the runs without a row (never run, or interrupted) and those whose row is
        failed or hung (retried)."""
        return [s for rid, s in self.specs.items() if rid not in self.rows or self.rows[rid]["status"] not in FINAL]

    def failed(self) -> list[str]:
        """Run ids whose row is failed or hung."""
        return [rid for rid, r in self.rows.items() if r["status"] not in FINAL]

    def attempt(self, spec: RunSpec, number: int, row: dict) -> None:
        rec = {"run_id": spec.run_id, "attempt": number, "digest": spec.digest,
               **{k: row.get(k) for k in ("status", "message", "wall_s", "cpu_s", "worker")}}
        self._attempts.write(json.dumps(rec, default=str) + "\n")
        self._attempts.flush()
        os.fsync(self._attempts.fileno())
        self.tries[spec.run_id] = max(self.tries.get(spec.run_id, 0), number)

    def record(self, spec: RunSpec, attempts: int, row: dict) -> dict:
        """The run's final row (appended to results.csv)."""
        full = {"run_id": spec.run_id, "point": spec.point, "case": spec.case, "status": row.get("status"),
                "attempts": attempts, "digest": spec.digest, "message": row.get("message", ""),
                "worker": row.get("worker", "")}
        for n, v in spec.params.items():
            full[f"param.{n}"] = v
        for k in PERTURBATION_KEYS:
            full[f"case.{k}"] = spec.case_values.get(k)
        for k in METRICS:
            full[k] = row.get(k)
        superseded = spec.run_id in self._in_file
        self.rows[spec.run_id] = {c: full.get(c) for c in self.columns}
        if superseded:
            self._rewrite()
        else:
            self._write_line([_cell(full.get(c)) for c in self.columns])
            self._in_file.add(spec.run_id)
        return self.rows[spec.run_id]

    def _rewrite(self) -> None:
        """results.csv from `rows` (one row per run), atomically: a temporary file moved over it."""
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(self.columns)
        for r in self.rows.values():
            w.writerow([_cell(r.get(c)) for c in self.columns])
        path = self.folder / RESULTS
        tmp = path.with_name(RESULTS + ".tmp")
        with open(tmp, "w", newline="") as fh:
            fh.write(buf.getvalue())
            fh.flush()
            os.fsync(fh.fileno())
        self._fh.close()
        os.replace(tmp, path)
        self._fh = open(path, "a", newline="")
        self._in_file = set(self.rows)

    def close(self) -> None:
        for fh in (self._fh, self._attempts):
            if not fh.closed:
                fh.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_results(folder: str | Path) -> list[dict]:
    """The rows of OUT/results.csv (values parsed; complete lines only)."""
    path = Path(folder) / RESULTS
    text = path.read_text()
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        return []
    header = rows[0]
    return [{k: parse_cell(v) for k, v in zip(header, r)} for r in rows[1:] if len(r) == len(header)]


def good(row: dict) -> bool:
    """A run that walked its steps without falling and held its amplitude."""
    return (row.get("status") == "ok" and row.get("fell") is False and row.get("amplitude_held") is True
            and row.get("stopped_because") in ("steps", "goal"))


__all__ = ["ATTEMPTS", "MANIFEST", "RESULTS", "ResultStore", "columns", "good", "parse_cell", "read_results"]
