"""Run folders: what `rockwalk sim` and `rockwalk run` write, and what `replay` / `compare` read.

    RUN_DIR/config.toml     everything needed to repeat the run (gait, scene or robot, seeds, versions)
    RUN_DIR/signals.csv     one row per control period: time; q, target_q; tcp pose; commanded apex; estimated
                            phi, theta, psi, phi_dot; amplitude; controller phase (and, in the twin, the truth)
    RUN_DIR/events.jsonl    one JSON object per line: zero-velocity events, relocations with their targets,
                            phase changes, faults, warnings
    RUN_DIR/summary.json    the figures of the run (twin.runs.summary)
    RUN_DIR/*.png           plots (twin.runs.plots)

Writing survives interruption: each event line is flushed as it is written, the signals every `flush_rows` rows
and at close; summary.json is written atomically (temporary file + rename) when the run ends, also after
Ctrl-C, SIGTERM or a fault (the caller closes the writer in a `finally`).
"""
from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path
from typing import Any, Iterable

import numpy as np

SIGNALS = "signals.csv"
EVENTS = "events.jsonl"
SUMMARY = "summary.json"
CONFIG = "config.toml"


def _jsonable(v: Any):
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.ndarray):
        return [_jsonable(x) for x in v.tolist()]
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if hasattr(v, "value") and not isinstance(v, (str, bytes)):  # enums
        return v.value
    return v


def _toml_ready(v: Any):
    """Values tomli_w can write: None dropped, tuples as lists, numpy scalars as floats."""
    if isinstance(v, dict):
        return {str(k): _toml_ready(x) for k, x in v.items() if x is not None}
    if isinstance(v, (list, tuple)):
        return [_toml_ready(x) for x in v if x is not None]
    if isinstance(v, np.generic):
        return v.item()
    if hasattr(v, "value") and not isinstance(v, (str, bytes, int, float, bool)):
        return v.value
    return v


def write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


class RunWriter:
    """Writes one run folder (see the module docstring). Use as a context manager or call close()."""

    def __init__(self, path: str | Path, config: dict, *, columns: Iterable[str] | None = None,
                 flush_rows: int = 250, exist_ok: bool = True):
        import tomli_w

        self.path = Path(path)
        if self.path.exists() and not self.path.is_dir():
            raise ValueError(f"--out {self.path}: exists and is not a folder")
        if self.path.is_dir() and any(self.path.iterdir()) and not exist_ok:
            raise ValueError(f"--out {self.path}: the folder is not empty")
        parent = self.path.parent
        if not parent.exists():
            raise ValueError(f"--out {self.path}: the parent folder {parent} does not exist")
        self.path.mkdir(exist_ok=True)
        for name in (SIGNALS, EVENTS, SUMMARY):  # a new run replaces an old one in the same folder
            old = self.path / name
            if old.exists():
                old.unlink()
        write_atomic(self.path / CONFIG, tomli_w.dumps(_toml_ready(config)))
        self._columns = list(columns) if columns is not None else None
        self._sig = open(self.path / SIGNALS, "w", newline="")
        self._csv: csv.writer | None = None
        self._ev = open(self.path / EVENTS, "w")
        self.flush_rows = flush_rows
        self.rows = 0
        self.events = 0
        self.closed = False

    # ---- the controller's RunLog --------------------------------------------------------------------------
    def signal(self, row: dict) -> None:
        if self.closed:
            return
        if self._csv is None:
            if self._columns is None:
                self._columns = list(row)
            self._csv = csv.writer(self._sig)
            self._csv.writerow(self._columns)
            # one format string for the row: text columns as they are, numbers with 10 significant digits
            self._fmt = ",".join("{}" if isinstance(row.get(c), str) else "{:.10g}" for c in self._columns) + "\n"
        try:
            line = self._fmt.format(*(row.get(c, math.nan) for c in self._columns))
        except (ValueError, TypeError):  # a column changed kind: the slow, general path
            line = ",".join(_fmt(row.get(c, math.nan)) for c in self._columns) + "\n"
        self._sig.write(line)
        self.rows += 1
        if self.rows % self.flush_rows == 0:
            self._sig.flush()

    def event(self, kind: str, t: float, **data: Any) -> None:
        if self.closed:
            return
        rec = {"event": kind, "t": _jsonable(t)}
        rec.update({k: _jsonable(v) for k, v in data.items()})
        self._ev.write(json.dumps(rec) + "\n")
        self._ev.flush()
        self.events += 1

    # ---- end ----------------------------------------------------------------------------------------------
    def flush(self) -> None:
        if not self.closed:
            self._sig.flush()
            self._ev.flush()

    def write_summary(self, summary: dict) -> None:
        write_atomic(self.path / SUMMARY, json.dumps(_jsonable(summary), indent=2) + "\n")

    def close(self, summary: dict | None = None) -> None:
        if self.closed:
            return
        self.closed = True
        for fh in (self._sig, self._ev):
            try:
                fh.flush()
                fh.close()
            except OSError:
                pass
        if summary is not None:
            self.write_summary(summary)

    def __enter__(self) -> "RunWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _fmt(v) -> str:
    if isinstance(v, str):
        return v
    if isinstance(v, (bool, np.bool_)):
        return str(int(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    return repr(f) if math.isfinite(f) else "nan"


# ---- reading -----------------------------------------------------------------------------------------------
class RunFolder:
    """A run folder read back: config (dict), signals (column -> numpy array; text columns as lists), events,
    summary."""

    def __init__(self, path: str | Path):
        import tomllib

        self.path = Path(path)
        if not self.path.is_dir():
            raise ValueError(f"{self.path}: not a run folder (no such directory)")
        missing = [n for n in (CONFIG, SIGNALS, EVENTS) if not (self.path / n).exists()]
        if missing:
            raise ValueError(f"{self.path}: not a complete run folder (missing {', '.join(missing)})")
        with open(self.path / CONFIG, "rb") as fh:
            self.config = tomllib.load(fh)
        self.events = []
        with open(self.path / EVENTS) as fh:
            for line in fh:
                line = line.strip()
                if line:
                    self.events.append(json.loads(line))
        summary = self.path / SUMMARY
        self.summary = json.loads(summary.read_text()) if summary.exists() else None
        self.signals = read_signals(self.path / SIGNALS)

    def events_of(self, kind: str) -> list[dict]:
        return [e for e in self.events if e.get("event") == kind]


def read_signals(path: Path) -> dict:
    with open(path, newline="") as fh:
        text = fh.read()
    reader = csv.reader(io.StringIO(text))
    try:
        header = next(reader)
    except StopIteration:
        return {}
    cols: list[list] = [[] for _ in header]
    for row in reader:
        if len(row) != len(header):
            continue  # a line cut short by an interruption
        for i, v in enumerate(row):
            cols[i].append(v)
    out = {}
    for name, vals in zip(header, cols):
        try:
            out[name] = np.array([float(v) for v in vals])
        except ValueError:
            out[name] = vals
    return out


__all__ = ["RunFolder", "RunWriter", "read_signals", "write_atomic"]
