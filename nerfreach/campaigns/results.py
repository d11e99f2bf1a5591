"""A campaign's results on disk: one JSON row per run, merged into ``results.csv``.

Layout of a campaign folder::

    DIR/campaign.json        the campaign as read (files, lists)
    DIR/runs/<run_id>.json   one row per finished run (written atomically by the driver)
    DIR/runs/<run_id>.started  marker of a run in flight (left behind when the campaign is
                             killed; the next start reports such runs as interrupted)
    DIR/recordings/<run_id>/ recording.html and trajectory.csv (with --record)
    DIR/results.csv          every row: campaign keys, status, every metrics.json field
    DIR/summary.md, DIR/figures/*.png

A row is a JSON object: the campaign keys (:meth:`RunSpec.keys`), ``status``
(:data:`~nerfreach.campaigns.runner.ROW_STATUSES`), ``error``, ``metrics`` (the run's
``metrics.json``), ``tick_ms`` (the MPC solve time of every tick), ``run_wall_s`` and
``worker``. In ``results.csv`` nested metrics are flattened with ``_``
(``mpc_solve_ms_median``) and ``tick_ms`` is summarised by ``tick_ms_p50`` / ``tick_ms_p99``.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from nerfreach.campaigns.schema import RunSpec
from nerfreach.io_utils import atomic_write_json, atomic_write_text

__all__ = [
    "KEY_COLUMNS",
    "TIMING_COLUMNS",
    "flatten_row",
    "is_timing_column",
    "read_rows",
    "results_table",
    "write_results_csv",
    "write_row",
]

KEY_COLUMNS = (
    "run_id",
    "scenario",
    "seed",
    "mode",
    "actuation_error_scale",
    "estimation_error_scale",
    "errors",
    "error_scale",
    "variant",
    "agent_controller",
    "status",
    "error",
)
"""The first columns of ``results.csv``."""

TIMING_COLUMNS = frozenset(
    {
        "sim_wall_s",
        "realtime_factor",
        "run_wall_s",
        "worker",
        "guide_build_s",
    }
)
"""Columns that measure wall-clock time (or where a run ran), besides every column whose name
ends in ``_ms`` or holds a solve time (:func:`is_timing_column`)."""


def is_timing_column(name: str) -> bool:
    """Whether a ``results.csv`` column measures wall-clock time (or where a run ran): such
    columns differ between two executions of the same campaign; every other is reproducible."""
    return (
        name in TIMING_COLUMNS
        or name.startswith(("mpc_solve_ms", "tick_ms"))
        or name.endswith("_ms")
    )


def runs_folder(out_dir: Path) -> Path:
    """``DIR/runs``."""
    return Path(out_dir) / "runs"


def write_row(out_dir: Path, row: dict[str, Any]) -> Path:
    """Writes a finished run's row (atomically) and clears its in-flight marker."""
    folder = runs_folder(out_dir)
    files = row.pop("files", None)
    if files:
        recording = Path(out_dir) / "recordings" / row["run_id"]
        for name, text in files.items():
            atomic_write_text(recording / name, text)
    path = atomic_write_json(folder / f"{row['run_id']}.json", row, indent=None)
    (folder / f"{row['run_id']}.started").unlink(missing_ok=True)
    return path


def mark_started(out_dir: Path, run: RunSpec) -> None:
    """Leaves the in-flight marker of ``run``."""
    atomic_write_text(runs_folder(out_dir) / f"{run.run_id}.started", "")


def interrupted_runs(out_dir: Path) -> list[str]:
    """Run ids with an in-flight marker and no row: runs a killed campaign left unfinished."""
    folder = runs_folder(out_dir)
    if not folder.is_dir():
        return []
    return sorted(
        path.stem
        for path in folder.glob("*.started")
        if not (folder / f"{path.stem}.json").exists()
    )


def read_rows(out_dir: Path) -> dict[str, dict[str, Any]]:
    """The rows written so far, by run id (unreadable files are skipped: rerun)."""
    folder = runs_folder(out_dir)
    rows: dict[str, dict[str, Any]] = {}
    if not folder.is_dir():
        return rows
    for path in sorted(folder.glob("*.json")):
        try:
            row = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if isinstance(row, dict) and row.get("run_id") == path.stem:
            rows[path.stem] = row
    return rows


def _quantile(values: Sequence[float], q: float) -> float | None:
    return float(np.quantile(np.asarray(values, dtype=float), q)) if len(values) else None


def flatten_row(row: dict[str, Any]) -> dict[str, Any]:
    """A row as ``results.csv`` columns (nested metrics joined with ``_``)."""
    flat: dict[str, Any] = {name: row.get(name, "") for name in KEY_COLUMNS}
    for key, value in (row.get("metrics") or {}).items():
        if isinstance(value, dict):
            for inner, item in value.items():
                flat[f"{key}_{inner}"] = item
        else:
            flat[key] = value
    ticks = row.get("tick_ms") or []
    flat["tick_ms_p50"] = _quantile(ticks, 0.5)
    flat["tick_ms_p99"] = _quantile(ticks, 0.99)
    flat["run_wall_s"] = row.get("run_wall_s")
    flat["worker"] = row.get("worker", "")
    return flat


def results_table(rows: Iterable[dict[str, Any]]) -> tuple[list[str], list[dict[str, Any]]]:
    """The columns (keys first, then every metric in first-seen order) and flat rows."""
    flat = [flatten_row(row) for row in rows]
    columns: list[str] = list(KEY_COLUMNS)
    for item in flat:
        for key in item:
            if key not in columns:
                columns.append(key)
    return columns, flat


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    return str(value)


def write_results_csv(out_dir: Path, rows: Sequence[dict[str, Any]]) -> Path:
    """Writes ``DIR/results.csv`` (atomically), one line per row in the given order."""
    columns, flat = results_table(rows)
    stream = io.StringIO()
    writer = csv.writer(stream, lineterminator="\n")
    writer.writerow(columns)
    for item in flat:
        writer.writerow([_cell(item.get(column)) for column in columns])
    return atomic_write_text(Path(out_dir) / "results.csv", stream.getvalue())
