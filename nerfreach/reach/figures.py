"""The reachable-set figure (like the paper's Fig. 1) for the example and ``nerfreach demo``.

The 3-D double integrator starts in a small box of positions and velocities (moving along
+x, +y) with accelerations |u_i| <= 1 m/s^2. Each panel is a 2-D projection of R(t) at
t = 0.25, 0.5, 1.0 s computed from its support function (closed form); dots are Monte-Carlo
trajectory end points (random initial states; random bang-bang, one-switch bang-bang and
piecewise-constant inputs) and black crosses are the Lemma-1 contact points, which touch the
boundary. Panels: x-y and x-z positions, and the x-xdot phase plane, where the set is bounded
by parabolic arcs.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.io_utils import atomic_save
from nerfreach.reach.lemma1 import lemma1_contact
from nerfreach.reach.sets import Box
from nerfreach.reach.support import support_function
from nerfreach.reach.systems import LinearSystem

TIMES = (0.25, 0.5, 1.0)
COLOURS = ("tab:blue", "tab:orange", "tab:green")
# Panels: (state index on the horizontal axis, on the vertical axis, labels). State [p; v].
PANELS = ((0, 1, "x [m]", "y [m]"), (0, 2, "x [m]", "z [m]"), (0, 3, "x [m]", "xdot [m/s]"))


def projection_polygon(system, initial_set, input_set, t, pair, count):
    """Vertices of the outer polygon of R(t) projected on two state coordinates.

    Support lines at ``count`` equally spaced angles; consecutive lines meet at the vertices
    (every line touches the convex set, so each is active).
    """
    angles = np.linspace(0.0, 2.0 * np.pi, count, endpoint=False)
    normals = np.column_stack([np.cos(angles), np.sin(angles)])
    directions = np.zeros((count, system.state_dim))
    directions[:, pair[0]] = normals[:, 0]
    directions[:, pair[1]] = normals[:, 1]
    values = np.asarray(support_function(system, initial_set, input_set, t, directions))
    following = np.roll(np.arange(count), -1)
    matrices = np.stack([normals, normals[following]], axis=1)  # (count, 2, 2)
    rhs = np.stack([values, values[following]], axis=1)
    return np.linalg.solve(matrices, rhs[..., None])[..., 0]


def monte_carlo_states(system, initial_set, input_set, samples, rng, steps=40, hold=5):
    """Exact zero-order-hold trajectories over [0, 1] s; returns the states at ``TIMES``.

    A third of the samples hold random corners of U for ``hold`` steps, a third hold random
    interior inputs, and a third are one-switch bang-bang per axis (the extremal controls,
    which reach the boundary of the projections).
    """
    step = max(TIMES) / steps
    Phi, Gamma = system.discretize(step)
    record = {round(t / step): t for t in TIMES}
    states = rng.uniform(initial_set.lower, initial_set.upper, size=(samples, system.state_dim))
    kind = rng.integers(0, 3, samples)
    first_sign = rng.random((samples, 3)) < 0.5
    switch_step = rng.integers(0, steps + 1, (samples, 3))
    ends = {}
    for k in range(1, steps + 1):
        if (k - 1) % hold == 0:
            corners = np.where(rng.random((samples, 3)) < 0.5, input_set.lower, input_set.upper)
            interior = rng.uniform(input_set.lower, input_set.upper, size=(samples, 3))
            held = np.where((kind == 0)[:, None], corners, interior)
        upper_now = first_sign ^ (k > switch_step)
        one_switch = np.where(upper_now, input_set.upper, input_set.lower)
        inputs = np.where((kind == 2)[:, None], one_switch, held)
        states = states @ Phi.T + inputs @ Gamma.T
        if k in record:
            ends[record[k]] = states.copy()
    return ends


def draw_reachable_sets(
    path: str | os.PathLike, samples: int = 400, seed: int = 0, quick: bool = False
) -> Path:
    """Draws the figure described in the module docstring and writes it atomically as a PNG.

    Args:
        path: the PNG to write (folders are created).
        samples: the number of Monte-Carlo trajectories (>= 1).
        seed: the random seed of the samples.
        quick: at most 40 samples and coarser outlines (for tests).

    Returns:
        The path written.
    """
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise NerfreachError(f"samples: expected an integer >= 1, got {samples!r}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    samples = min(samples, 40) if quick else samples
    outline_count = 48 if quick else 240
    system = LinearSystem.double_integrator(3)
    initial_set = Box.from_center([0.0, 0.0, 0.0, 1.0, 0.5, 0.0], [0.05] * 3 + [0.05] * 3)
    input_set = Box.symmetric([1.0, 1.0, 1.0])
    ends = monte_carlo_states(system, initial_set, input_set, samples, np.random.default_rng(seed))

    figure, axes = plt.subplots(1, 3, figsize=(15, 5.2))
    try:
        _draw_panels(axes, system, initial_set, input_set, ends, outline_count)
        figure.suptitle(
            "Double integrator reachable sets (|u_i| <= 1 m/s^2): support-function outlines, "
            f"{samples} Monte-Carlo end points, Lemma-1 contact points (x)"
        )
        figure.tight_layout()
        dpi = 80 if quick else 130
        return atomic_save(path, lambda temporary: figure.savefig(temporary, dpi=dpi))
    finally:
        plt.close(figure)


def _draw_panels(axes, system, initial_set, input_set, ends, outline_count) -> None:
    for axis, (i, j, xlabel, ylabel) in zip(axes, PANELS, strict=True):
        for t, colour in zip(TIMES, COLOURS, strict=True):
            polygon = projection_polygon(system, initial_set, input_set, t, (i, j), outline_count)
            closed = np.vstack([polygon, polygon[:1]])
            axis.fill(closed[:, 0], closed[:, 1], color=colour, alpha=0.18)
            axis.plot(closed[:, 0], closed[:, 1], color=colour, lw=1.5, label=f"R({t:g} s)")
            points = ends[t]
            axis.scatter(points[:, i], points[:, j], s=4, color=colour, alpha=0.6)
            angles = np.linspace(0.0, 2.0 * np.pi, 8, endpoint=False)
            directions = np.zeros((8, 6))
            directions[:, i], directions[:, j] = np.cos(angles), np.sin(angles)
            contacts = lemma1_contact(system, initial_set, input_set, t, directions).final_contacts
            axis.scatter(contacts[:, i], contacts[:, j], marker="x", s=30, color="black", lw=1)
        start = initial_set.vertices
        axis.scatter(start[:, i], start[:, j], s=6, color="black", label="X0 corners")
        axis.set_xlabel(xlabel)
        axis.set_ylabel(ylabel)
        axis.set_aspect("equal", adjustable="datalim")
        axis.grid(alpha=0.3)
    axes[0].legend(loc="upper left", fontsize=8)
