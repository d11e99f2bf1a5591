"""The benchmarks' results file: figures, targets and the machine they were measured on.

Every ``benchmarks/bench_*.py`` ends with :func:`write_results`, which writes
``outputs/bench/<name>.json`` (or under ``$NERFREACH_BENCH_OUT``) and returns the process's
exit code: 1 when a target counted in this mode is missed, else 0. A full run counts every
target. A ``--quick`` run (tiny sizes, seconds; what ``make test`` runs) reports every target
but counts only the correctness targets (``Target.correctness``: a collision, a wrong answer),
since timings and qualities of tiny runs say nothing about the targets' sizes.
``benchmarks/report.py`` turns the files into ``docs/benchmarks.md``.
"""

from __future__ import annotations

import math
import os
import platform
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from nerfreach.io_utils import atomic_write_json

ROOT = Path(__file__).resolve().parents[1]
OUT_VARIABLE = "NERFREACH_BENCH_OUT"
"""Environment variable naming the folder the results go to (default ``outputs/bench``)."""

OPERATORS = {
    "<=": lambda value, threshold: value <= threshold,
    ">=": lambda value, threshold: value >= threshold,
    "==": lambda value, threshold: value == threshold,
}

_LOAD_AT_START = os.getloadavg() if hasattr(os, "getloadavg") else None
_STARTED = time.time()


@dataclass(frozen=True)
class Target:
    """One figure against its target."""

    name: str
    """What is measured, e.g. ``"hull of 1e5 points"``."""
    value: float | int | bool | None
    """The measured value (None: not measured, which misses the target)."""
    op: str
    """How the value must compare with the threshold: ``"<="``, ``">="`` or ``"=="``."""
    threshold: float | int | bool
    """The target's bound."""
    unit: str = ""
    """Unit of value and threshold (``"ms"``, ``"s"``, ``""``)."""
    correctness: bool = False
    """A wrong result rather than a slow or coarse one: counted in ``--quick`` runs too."""

    def met(self) -> bool:
        """Whether the value meets the target (a missing or NaN value does not)."""
        if self.value is None:
            return False
        if isinstance(self.value, float) and math.isnan(self.value):
            return False
        return bool(OPERATORS[self.op](self.value, self.threshold))


def results_dir() -> Path:
    """The folder the results files go to."""
    return Path(os.environ.get(OUT_VARIABLE) or ROOT / "outputs" / "bench")


def _commit() -> dict[str, Any] | None:
    """This tree's commit and whether it has uncommitted changes (None outside git)."""
    try:
        head = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
        status = subprocess.run(
            ["git", "-C", str(ROOT), "status", "--porcelain", "--", "nerfreach", "benchmarks"],
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    return {"sha": head, "dirty": bool(status.strip())}


def _machine() -> dict[str, Any]:
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
    }


def _load() -> list[float] | None:
    return [round(v, 2) for v in os.getloadavg()] if hasattr(os, "getloadavg") else None


def _plain(value: Any) -> Any:
    """``value`` with numpy scalars and arrays, tuples and paths made JSON-ready."""
    if isinstance(value, Mapping):
        return {str(key): _plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(item) for item in value]
    if hasattr(value, "tolist"):
        return _plain(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return str(value)


def write_results(
    name: str,
    figures: Mapping[str, Any],
    targets: Sequence[Target],
    *,
    quick: bool = False,
) -> int:
    """Writes ``<results_dir>/<name>.json``, prints the targets, returns the exit code.

    Args:
        name: the benchmark's name (``bench_mpc.py`` is ``"mpc"``).
        figures: everything measured, JSON-ready after numpy values are converted.
        targets: the figures that have targets.
        quick: a ``--quick`` run, which counts only the correctness targets.

    Returns:
        1 when a counted target is missed, else 0.
    """
    rows = []
    failed = []
    for target in targets:
        met = target.met()
        counted = target.correctness or not quick
        if counted and not met:
            failed.append(target.name)
        rows.append(
            {
                "name": target.name,
                "value": _plain(target.value),
                "op": target.op,
                "threshold": _plain(target.threshold),
                "unit": target.unit,
                "correctness": target.correctness,
                "met": met,
                "counted": counted,
            }
        )
    exit_code = 1 if failed else 0
    record = {
        "benchmark": name,
        "quick": bool(quick),
        "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "wall_s": round(time.time() - _STARTED, 2),
        "machine": _machine(),
        "commit": _commit(),
        "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
        "load_average": {
            "start": None if _LOAD_AT_START is None else [round(v, 2) for v in _LOAD_AT_START],
            "end": _load(),
        },
        "figures": _plain(figures),
        "targets": rows,
        "passed": not failed,
        "exit_code": exit_code,
    }
    folder = results_dir()
    folder.mkdir(parents=True, exist_ok=True)
    path = atomic_write_json(folder / f"{name}.json", record)

    print(f"\ntargets ({'quick run: only correctness targets count' if quick else 'all count'}):")
    for row in rows:
        verdict = "met   " if row["met"] else ("MISSED" if row["counted"] else "missed")
        unit = f" {row['unit']}" if row["unit"] else ""
        print(
            f"  {verdict} {row['name']}: {row['value']}{unit} "
            f"(target {row['op']} {row['threshold']}{unit})"
        )
    print(f"results: {path}; exit {exit_code}")
    return exit_code
