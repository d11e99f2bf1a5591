"""Figures of a campaign (``DIR/figures``): success by scene and mode, the minimum-clearance
histogram, the tick-latency CDF and the time to goal, one colour per mode × variant.

Drawn on ``matplotlib.figure.Figure`` with the Agg canvas (no pyplot) and written atomically.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from nerfreach.campaigns.summary import GroupStats
from nerfreach.io_utils import atomic_save

__all__ = ["FIGURE_FILES", "write_figures"]

FIGURE_FILES = (
    "success_by_scene.png",
    "min_clearance_hist.png",
    "tick_latency_cdf.png",
    "time_to_goal.png",
)
"""The files :func:`write_figures` writes into ``DIR/figures``."""


def _legend(axes, series: Sequence[str], colors: dict[str, str]) -> None:
    if series:
        handles = [Patch(color=colors[label], label=label) for label in series]
        axes.legend(handles=handles, fontsize="small", loc="upper right")


def _save(figure: Figure, path: Path) -> None:
    FigureCanvasAgg(figure)
    figure.tight_layout()
    atomic_save(path, lambda temporary: figure.savefig(temporary, dpi=120))


def _series(rows: Sequence[dict[str, Any]]) -> tuple[list[str], list[str]]:
    scenes: list[str] = []
    series: list[str] = []
    for row in rows:
        if row["scenario"] not in scenes:
            scenes.append(row["scenario"])
        label = f"{row['mode']} / {row['variant']}"
        if label not in series:
            series.append(label)
    return scenes, series


def _select(rows, scene=None, label=None):
    return [
        row
        for row in rows
        if (scene is None or row["scenario"] == scene)
        and (label is None or f"{row['mode']} / {row['variant']}" == label)
    ]


def write_figures(out_dir: Path, rows: Sequence[dict[str, Any]]) -> list[Path]:
    """Writes :data:`FIGURE_FILES` into ``DIR/figures`` and returns their paths."""
    folder = Path(out_dir) / "figures"
    folder.mkdir(parents=True, exist_ok=True)
    rows = list(rows)
    scenes, series = _series(rows)
    colors = {label: f"C{index % 10}" for index, label in enumerate(series)}
    paths = [folder / name for name in FIGURE_FILES]

    # Success rate by scene, one bar per mode / variant; collided runs hatched on top.
    figure = Figure(figsize=(max(6.0, 1.2 * len(scenes) * max(1, len(series)) ** 0.5 + 3), 4))
    axes = figure.add_subplot()
    width = 0.8 / max(1, len(series))
    for index, label in enumerate(series):
        rates, collided = [], []
        for scene in scenes:
            group = GroupStats(_select(rows, scene, label))
            rates.append(group.success_rate or 0.0)
            collided.append(group.collided_runs / group.runs if group.runs else 0.0)
        x = np.arange(len(scenes)) + (index - (len(series) - 1) / 2) * width
        axes.bar(x, rates, width, color=colors[label], label=label)
        axes.bar(x, collided, width, bottom=rates, color="none", edgecolor="k", hatch="//")
    axes.set_xticks(np.arange(len(scenes)), scenes)
    axes.set_ylim(0, 1.05)
    axes.set_ylabel("success rate (hatched: runs with a collision)")
    axes.set_title("Success by scene and mode")
    _legend(axes, series, colors)
    _save(figure, paths[0])

    # Minimum clearance over each run.
    figure = Figure(figsize=(6.5, 4))
    axes = figure.add_subplot()
    clearances = {label: GroupStats(_select(rows, label=label)).clearance for label in series}
    values = np.concatenate([v for v in clearances.values() if v.size] or [np.zeros(1)])
    bins = np.linspace(min(0.0, values.min()), max(values.max(), 1e-3), 30)
    for label, value in clearances.items():
        if value.size:
            axes.hist(value, bins=bins, alpha=0.55, color=colors[label], label=label)
    axes.axvline(0.0, color="k", lw=1)
    axes.set_xlabel("minimum clearance of a run (m; < 0: collision)")
    axes.set_ylabel("runs")
    axes.set_title("Minimum clearance")
    _legend(axes, series, colors)
    _save(figure, paths[1])

    # Tick latency CDF over every tick.
    figure = Figure(figsize=(6.5, 4))
    axes = figure.add_subplot()
    for label in series:
        ticks = np.sort(GroupStats(_select(rows, label=label)).ticks)
        if ticks.size:
            axes.step(
                ticks,
                np.arange(1, ticks.size + 1) / ticks.size,
                where="post",
                color=colors[label],
                label=label,
            )
    axes.set_xscale("log")
    axes.set_xlabel("MPC tick solve time (ms)")
    axes.set_ylabel("fraction of ticks")
    axes.set_title("Tick latency CDF")
    axes.grid(True, which="both", alpha=0.3)
    _legend(axes, series, colors)
    _save(figure, paths[2])

    # Time to goal per scene and mode / variant.
    figure = Figure(figsize=(max(6.0, 1.2 * len(scenes) + 3), 4))
    axes = figure.add_subplot()
    for index, label in enumerate(series):
        for position, scene in enumerate(scenes):
            times = GroupStats(_select(rows, scene, label)).time_to_goal
            if times.size:
                x = position + (index - (len(series) - 1) / 2) * width
                parts = axes.boxplot(
                    [times],
                    positions=[x],
                    widths=width * 0.9,
                    patch_artist=True,
                    manage_ticks=False,
                )
                for box in parts["boxes"]:
                    box.set_facecolor(colors[label])
    axes.set_xticks(np.arange(len(scenes)), scenes)
    axes.set_ylabel("time to goal (s, runs that reached it)")
    axes.set_title("Time to goal")
    _legend(axes, series, colors)
    _save(figure, paths[3])
    return paths
