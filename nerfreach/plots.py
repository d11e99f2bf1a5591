"""Figures of a navigation run: a 3-D view of the scene and path, and time series.

Usage::

    from nerfreach.plots import plot_timeseries, plot_trajectory_3d

    plot_trajectory_3d(
        "run/trajectory.png", resolved.arena, resolved.obstacles, resolved.goal, resolved.body,
        positions,                                     # (K, 3) executed path
        reachable_sets=[(2.0, reach_polytope), ...],   # R(T) at a few times, world frame
        route=corridor.route.waypoints,                # corridor mode: (K, 3) route
        regions=corridor.regions,                      # and the corridor's regions
        title="S1, seed 0",
    )
    plot_timeseries(
        "run/timeseries.png", times, speeds, inputs,   # (K,), (K,), (K or K-1, 3)
        report.sample_clearance_m, clearance_times=report.sample_times,
        speed_limit=v_max, input_limit=u_max,
    )

Figures are drawn on ``matplotlib.figure.Figure`` objects with the Agg canvas (no pyplot,
so no global backend state and no display is needed) and written through
``nerfreach.io_utils.atomic_save``; the file format follows the suffix (.png, .pdf, .svg).
Polytopes are drawn from their facets (``Polytope.faces()``: each facet's vertices in cyclic
order).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope
from nerfreach.io_utils import atomic_save

__all__ = ["plot_timeseries", "plot_trajectory_3d"]

REGION_COLOR = "#7b3fb5"
"""Colour of the route and the corridor's regions."""


def _polygons(polytope: Polytope) -> list[np.ndarray]:
    """The facets of a 3-D polytope as polygons (each (k, 3), vertices in cyclic order)."""
    vertices = np.asarray(polytope.vertices, dtype=float)
    return [vertices[face] for face in polytope.faces() if len(face) >= 3]


def _check_output(path: str | os.PathLike, figure: Figure) -> Path:
    path = Path(path)
    if path.is_dir():
        raise NerfreachError(f"figure path {path} is a directory, expected a file name")
    suffix = path.suffix.lower().lstrip(".")
    supported = figure.canvas.get_supported_filetypes()
    if suffix not in supported:
        raise NerfreachError(
            f"figure path {path}: unsupported suffix {path.suffix or '(none)'!r} "
            f"(expected one of .png, .pdf, .svg)"
        )
    return path


def _save(figure: Figure, path: str | os.PathLike, dpi: int) -> Path:
    path = _check_output(path, figure)
    try:
        return atomic_save(path, lambda temporary: figure.savefig(temporary, dpi=dpi))
    except OSError as error:
        raise NerfreachError(
            f"figure path {path}: cannot write: {error.strerror or error}"
        ) from None


def _add_polytope(axes, polytope: Polytope, color, alpha: float, edge_alpha: float = 0.6):
    faces = _polygons(polytope)
    if not faces:
        return
    collection = Poly3DCollection(
        faces, facecolors=color, edgecolors=color, linewidths=0.4, alpha=alpha
    )
    collection.set_edgecolor((*_rgb(color), edge_alpha))
    axes.add_collection3d(collection)


def _rgb(color) -> tuple[float, float, float]:
    from matplotlib.colors import to_rgb

    return to_rgb(color)


def _positions(name: str, value, allow_empty: bool = False) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise NerfreachError(f"{name}: expected an array of numbers") from None
    if array.ndim != 2 or array.shape[1] != 3 or (len(array) == 0 and not allow_empty):
        raise NerfreachError(f"{name}: expected shape (K, 3) with K >= 1, got {array.shape}")
    return array


def plot_trajectory_3d(
    path: str | os.PathLike,
    arena: Polytope,
    obstacles: Sequence[Polytope],
    goal: Polytope,
    body: Polytope,
    positions,
    reachable_sets: Sequence[tuple[float, Polytope]] = (),
    title: str = "",
    body_poses: int = 5,
    planned_positions=None,
    route=None,
    regions: Sequence[Polytope] = (),
    dpi: int = 120,
) -> Path:
    """3-D view: obstacles, goal, the executed path, the body at a few poses, reachable sets,
    and in corridor mode the route and the corridor's regions.

    Args:
        path: Output image (.png, .pdf or .svg).
        arena: The arena polytope (sets the view limits; drawn as a wire box).
        obstacles: World-frame obstacles (translucent grey-red).
        goal: The goal set (green).
        body: The robot body in its own frame (blue), drawn at ``body_poses`` poses along
            the path, the first and last included.
        positions: (K, 3) executed positions.
        reachable_sets: (time, polytope) pairs, e.g. R(T) computed at a few times (orange to
            purple by time).
        title: Figure title.
        body_poses: Number of body poses drawn (0 for none).
        planned_positions: Optional (N+1, 3) plan drawn dashed (e.g. the last MPC plan).
        route: Optional (K, 3) route polyline (corridor mode), drawn dotted in purple.
        regions: The corridor's regions (polytopes in W), drawn faintly in purple.
        dpi: Resolution of raster output.

    Returns:
        The written path.

    Raises:
        NerfreachError: bad arrays or an unwritable path or unsupported suffix.
    """
    positions = _positions("positions", positions)
    figure = Figure(figsize=(7.0, 6.0))
    FigureCanvasAgg(figure)
    _check_output(path, figure)
    axes = figure.add_subplot(projection="3d")

    arena_vertices = np.asarray(arena.vertices, dtype=float)
    for face in _polygons(arena):
        loop = np.vstack([face, face[:1]])
        axes.plot(loop[:, 0], loop[:, 1], loop[:, 2], color="0.6", linewidth=0.5)
    for obstacle in obstacles:
        _add_polytope(axes, obstacle, "#b5534f", alpha=0.25)
    _add_polytope(axes, goal, "#2e9e4f", alpha=0.45)
    for region in regions:
        _add_polytope(axes, region, REGION_COLOR, alpha=0.06, edge_alpha=0.25)
    route_points = None
    if route is not None:
        route_points = _positions("route", route, allow_empty=True)
        if len(route_points) >= 2:
            axes.plot(
                route_points[:, 0],
                route_points[:, 1],
                route_points[:, 2],
                color=REGION_COLOR,
                linestyle=":",
                linewidth=1.6,
            )

    colormap = _colormap("plasma")
    times = [float(time) for time, _ in reachable_sets]
    span = (max(times) - min(times)) if len(times) > 1 else 1.0
    for time, polytope in reachable_sets:
        fraction = 0.0 if len(times) < 2 else (float(time) - min(times)) / span
        _add_polytope(axes, polytope, colormap(0.15 + 0.7 * fraction), alpha=0.3)

    if body_poses > 0:
        indices = np.unique(np.linspace(0, len(positions) - 1, body_poses).round().astype(int))
        for index in indices:
            _add_polytope(axes, body.translate(positions[index]), "#3465a4", alpha=0.55)

    axes.plot(positions[:, 0], positions[:, 1], positions[:, 2], color="#1f3b73", linewidth=1.6)
    axes.scatter(*positions[0], color="black", marker="o", s=20)
    axes.scatter(*positions[-1], color="#1f3b73", marker="^", s=24)
    if planned_positions is not None:
        planned = _positions("planned_positions", planned_positions)
        axes.plot(
            planned[:, 0],
            planned[:, 1],
            planned[:, 2],
            color="#e07b00",
            linestyle="--",
            linewidth=1.2,
        )

    low, high = arena_vertices.min(axis=0), arena_vertices.max(axis=0)
    axes.set_xlim(low[0], high[0])
    axes.set_ylim(low[1], high[1])
    axes.set_zlim(low[2], high[2])
    axes.set_box_aspect(tuple(np.maximum(high - low, 1e-6)))
    axes.set_xlabel("x [m]")
    axes.set_ylabel("y [m]")
    axes.set_zlabel("z [m]")
    axes.view_init(elev=24.0, azim=-60.0)
    handles = [
        Patch(color="#b5534f", alpha=0.5, label="obstacles"),
        Patch(color="#2e9e4f", alpha=0.6, label="goal set"),
        Patch(color="#3465a4", alpha=0.7, label="robot body"),
    ]
    if route_points is not None and len(route_points) >= 2:
        handles.append(Patch(color=REGION_COLOR, label="route"))
    if len(regions):
        handles.append(Patch(color=REGION_COLOR, alpha=0.2, label=f"corridor ({len(regions)})"))
    if reachable_sets:
        label = "reachable sets R(T) at t = " + ", ".join(f"{time:g}" for time in times[:6])
        if len(times) > 6:
            label += ", ..."
        handles.append(Patch(color=colormap(0.5), alpha=0.5, label=label + " s"))
    axes.legend(handles=handles, loc="upper left", fontsize=8)
    if title:
        axes.set_title(title)
    figure.tight_layout()
    return _save(figure, path, dpi)


def _colormap(name: str):
    from matplotlib import colormaps

    return colormaps[name]


def plot_timeseries(
    path: str | os.PathLike,
    times,
    speeds,
    inputs,
    clearances,
    clearance_times=None,
    title: str = "",
    speed_limit: float | None = None,
    input_limit: float | None = None,
    dpi: int = 120,
) -> Path:
    """Speed, input components and clearance against time (a zero line under the clearance).

    Args:
        path: Output image (.png, .pdf or .svg).
        times: (K,) sample times.
        speeds: (K,) speed |v| (or (K, 3) velocities, whose norms are taken).
        inputs: (K, 3) or (K−1, 3) accelerations held from each sample (drawn as steps).
        clearances: Distances to the nearest obstacle, at ``times`` or at ``clearance_times``
            (``inf`` values, when there are no obstacles, are not drawn).
        clearance_times: Times of ``clearances`` when they differ from ``times`` (e.g. the
            dense times of a ClearanceReport).
        title: Figure title.
        speed_limit: Optional speed bound drawn dashed.
        input_limit: Optional per-axis input bound drawn dashed at ±.
        dpi: Resolution of raster output.

    Returns:
        The written path.
    """
    times = np.asarray(times, dtype=float)
    if times.ndim != 1 or len(times) < 1:
        raise NerfreachError(f"times: expected shape (K,) with K >= 1, got {times.shape}")
    speeds = np.asarray(speeds, dtype=float)
    if speeds.ndim == 2 and speeds.shape[1] == 3:
        speeds = np.linalg.norm(speeds, axis=1)
    if speeds.shape != times.shape:
        raise NerfreachError(f"speeds: expected shape {times.shape}, got {speeds.shape}")
    inputs = np.asarray(inputs, dtype=float)
    if inputs.ndim != 2 or inputs.shape[1] != 3 or len(inputs) not in (len(times), len(times) - 1):
        raise NerfreachError(
            f"inputs: expected shape ({len(times)}, 3) or ({len(times) - 1}, 3), got {inputs.shape}"
        )
    clearances = np.asarray(clearances, dtype=float)
    clearance_times = times if clearance_times is None else np.asarray(clearance_times, float)
    if clearances.shape != clearance_times.shape:
        raise NerfreachError(
            f"clearances: expected shape {clearance_times.shape} like its times, "
            f"got {clearances.shape}"
        )

    figure = Figure(figsize=(7.0, 6.5))
    FigureCanvasAgg(figure)
    _check_output(path, figure)
    speed_axes, input_axes, clearance_axes = figure.subplots(3, 1, sharex=True)

    speed_axes.plot(times, speeds, color="#1f3b73", linewidth=1.3, label="|v|")
    if speed_limit is not None:
        speed_axes.axhline(speed_limit, color="0.4", linestyle="--", linewidth=0.8)
        speed_axes.axhline(speed_limit * np.sqrt(3.0), color="0.7", linestyle=":", linewidth=0.8)
    speed_axes.set_ylabel("speed [m/s]")

    held = inputs[: max(len(times) - 1, 1)] if len(times) > 1 else inputs[:1]
    step_times = times[: len(held)]
    for component, (name, color) in enumerate(
        zip("xyz", ("#c0392b", "#27ae60", "#2c6fbb"), strict=True)
    ):
        values = held[:, component]
        if len(times) > 1:
            values = np.append(values, values[-1])
            stairs_times = np.append(step_times, times[-1])
        else:
            stairs_times = step_times
        input_axes.plot(
            stairs_times,
            values,
            drawstyle="steps-post",
            color=color,
            linewidth=1.0,
            label=f"u_{name}",
        )
    if input_limit is not None:
        for sign in (1.0, -1.0):
            input_axes.axhline(sign * input_limit, color="0.4", linestyle="--", linewidth=0.8)
    input_axes.set_ylabel("input [m/s²]")
    input_axes.legend(loc="upper right", fontsize=8, ncol=3)

    shown = np.where(np.isfinite(clearances), clearances, np.nan)
    clearance_axes.plot(clearance_times, shown, color="#8e44ad", linewidth=1.2)
    clearance_axes.axhline(0.0, color="black", linewidth=0.8)
    clearance_axes.set_ylabel("clearance [m]")
    clearance_axes.set_xlabel("time [s]")
    if not np.any(np.isfinite(clearances)):
        clearance_axes.text(
            0.5, 0.5, "no obstacles", transform=clearance_axes.transAxes, ha="center"
        )
    for axes in (speed_axes, input_axes, clearance_axes):
        axes.grid(True, linewidth=0.3)
    if title:
        figure.suptitle(title)
    figure.tight_layout()
    return _save(figure, path, dpi)
