"""The run folder of an arm run: metrics, the executed trajectory and the Meshcat recording."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from nerfreach.arm.run import ArmRun
from nerfreach.io_utils import atomic_write_json, atomic_write_text

__all__ = ["write_arm_run"]


def write_arm_run(run: ArmRun, out_dir: str | os.PathLike, recording: str | None) -> Path:
    """Writes ``metrics.json``, ``trajectory.csv`` (t, q1..qn) and ``recording.html``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "metrics.json", run.metrics())
    rows = np.column_stack([run.times, run.positions])
    header = "t," + ",".join(f"q{i + 1}" for i in range(run.positions.shape[1]))
    lines = [header] + [",".join(f"{v:.6f}" for v in row) for row in rows]
    atomic_write_text(out / "trajectory.csv", "\n".join(lines) + "\n")
    if recording is not None:
        atomic_write_text(out / "recording.html", recording)
    return out
