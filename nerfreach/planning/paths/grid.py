"""The route search's grid over the free C-space: node slacks, the coarse heuristic, A* and
the connections of start and goal (DESIGN §6b; the method is described in
``nerfreach.planning.paths.route``)."""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from nerfreach.geometry import Polytope
from nerfreach.planning.paths.obstacle_set import ObstacleSet, segment_hits

__all__ = [
    "Grid",
    "astar",
    "build_grid",
    "coarse_distance",
    "connections",
    "free_arena_box",
]


@dataclass
class Grid:
    origin: np.ndarray  # (3,) coordinates of node (0, 0, 0)
    spacing: float
    shape: tuple[int, int, int]
    slack: np.ndarray  # (nx, ny, nz) float, capped; -inf outside the free arena
    room: np.ndarray  # (nx, ny, nz) min(slack, distance inside Ω ⊖ S): for the edge costs

    def coordinates(self, flat: np.ndarray | int) -> np.ndarray:
        index = np.stack(np.unravel_index(flat, self.shape), axis=-1)
        return self.origin + index * self.spacing

    def near_nodes(self, point: np.ndarray, radius: int) -> np.ndarray:
        """Flat indices of the nodes within ``radius`` cells (per axis) of ``point``."""
        base = np.floor((point - self.origin) / self.spacing).astype(int)
        ranges = [
            np.arange(max(0, base[d] - radius + 1), min(self.shape[d], base[d] + radius + 1))
            for d in range(3)
        ]
        if any(len(r) == 0 for r in ranges):
            return np.zeros(0, dtype=int)
        mesh = np.meshgrid(*ranges, indexing="ij")
        return np.ravel_multi_index([m.ravel() for m in mesh], self.shape)


def free_arena_box(free_arena: Polytope, inset: float) -> tuple[np.ndarray, np.ndarray]:
    vertices = np.asarray(free_arena.vertices, dtype=float)
    return vertices.min(axis=0) + inset, vertices.max(axis=0) - inset


def build_grid(
    free_arena: Polytope, obstacles: ObstacleSet, spacing: float, clearance: float, cap: float
) -> Grid | None:
    """The node slack field; None when the inset free arena holds no node."""
    lower, upper = free_arena_box(free_arena, clearance)
    extent = upper - lower
    if np.any(extent < 0):
        return None
    counts = np.floor(extent / spacing + 1e-9).astype(int) + 1
    origin = lower + (extent - (counts - 1) * spacing) / 2.0
    shape = (int(counts[0]), int(counts[1]), int(counts[2]))
    axes = [origin[d] + spacing * np.arange(shape[d]) for d in range(3)]
    cap = max(cap, clearance + 2.0 * spacing)
    slack = np.full(shape, cap, dtype=np.float64)
    # Nodes outside Ω ⊖ S shrunk by the clearance (a general polytope) are never used.
    A_arena, b_arena = np.asarray(free_arena.A), np.asarray(free_arena.b) - clearance
    inside = np.ones(shape, dtype=bool)
    depth = np.full(shape, np.inf)  # min_j (b_j − a_j·p): distance inside Ω ⊖ S
    for a, b in zip(A_arena, b_arena, strict=True):
        value = (
            a[0] * axes[0][:, None, None]
            + a[1] * axes[1][None, :, None]
            + a[2] * axes[2][None, None, :]
        )
        inside &= value <= b + 1e-12
        np.minimum(depth, b + clearance - value, out=depth)
    for index in obstacles.near_box(origin - cap, origin + (counts - 1) * spacing + cap):
        low = np.ceil((obstacles.lower[index] - cap - origin) / spacing).astype(int)
        high = np.floor((obstacles.upper[index] + cap - origin) / spacing).astype(int)
        low = np.maximum(low, 0)
        high = np.minimum(high, counts - 1)
        if np.any(high < low):
            continue
        x = axes[0][low[0] : high[0] + 1]
        y = axes[1][low[1] : high[1] + 1]
        z = axes[2][low[2] : high[2] + 1]
        A, b = obstacles.rows(int(index))
        value = max_slack(A, b, x, y, z)
        block = slack[low[0] : high[0] + 1, low[1] : high[1] + 1, low[2] : high[2] + 1]
        np.minimum(block, value, out=block)
    slack[~inside] = -np.inf
    room = np.minimum(slack, depth)
    return Grid(origin=origin, spacing=spacing, shape=shape, slack=slack, room=room)


def max_slack(A: np.ndarray, b: np.ndarray, x, y, z) -> np.ndarray:
    """``max_j (a_j·p − b_j)`` over the nodes ``p`` of the grid ``x × y × z``."""
    if len(A) * len(x) * len(y) * len(z) <= 200_000:
        return (
            A[:, 0, None, None, None] * x[None, :, None, None]
            + A[:, 1, None, None, None] * y[None, None, :, None]
            + A[:, 2, None, None, None] * z[None, None, None, :]
            - b[:, None, None, None]
        ).max(axis=0)
    value = np.full((len(x), len(y), len(z)), -np.inf)
    work = np.empty_like(value)
    for a, offset in zip(A, b, strict=True):
        np.add((a[0] * x - offset)[:, None, None], (a[1] * y)[None, :, None], out=work)
        work += (a[2] * z)[None, None, :]
        np.maximum(value, work, out=value)
    return value


_OFFSETS = np.array(
    [
        (i, j, k)
        for i in (-1, 0, 1)
        for j in (-1, 0, 1)
        for k in (-1, 0, 1)
        if (i, j, k) != (0, 0, 0)
    ]
)


def coarse_distance(grid: Grid, clearance: float, targets: dict[int, float], block: int):
    """Geodesic distance to the targets on a coarse grid of ``block``³-node cells (metres).

    A coarse cell is passable when any of its nodes has slack > r, and passable cells that
    touch (26-neighbours) are joined: an optimistic graph, so every node reachable from the
    start lies in a cell joined to a target cell, and the distance guides A* around walls.
    Cells not joined to a target get +inf.
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    shape = np.asarray(grid.shape)
    coarse_shape = tuple(int(v) for v in -(-shape // block))
    padded = np.zeros(tuple(int(v) * block for v in coarse_shape), dtype=bool)
    padded[: shape[0], : shape[1], : shape[2]] = grid.slack > clearance
    cx, cy, cz = coarse_shape
    passable: np.ndarray = np.asarray(
        padded.reshape(cx, block, cy, block, cz, block).any(axis=(1, 3, 5))
    )
    index = np.arange(passable.size).reshape(coarse_shape)
    rows, cols, weights = [], [], []
    for offset in _OFFSETS:
        if tuple(offset) <= (0, 0, 0):
            continue
        first = tuple(
            slice(max(0, -d), n - max(0, d)) for d, n in zip(offset, coarse_shape, strict=True)
        )
        second = tuple(
            slice(max(0, d), n - max(0, -d)) for d, n in zip(offset, coarse_shape, strict=True)
        )
        both = passable[first] & passable[second]
        rows.append(index[first][both])
        cols.append(index[second][both])
        weights.append(np.full(int(both.sum()), block * grid.spacing * np.linalg.norm(offset)))
    graph = csr_matrix(
        (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
        shape=(passable.size, passable.size),
    )
    target_cells = {
        int(
            np.ravel_multi_index(
                tuple(np.array(np.unravel_index(node, grid.shape)) // block), coarse_shape
            )
        )
        for node in targets
    }
    distance = dijkstra(graph, directed=False, indices=sorted(target_cells), min_only=True)
    return distance.reshape(coarse_shape)


def astar(
    grid: Grid,
    clearance: float,
    sources: dict[int, float],
    targets: dict[int, float],
    goal_point: np.ndarray,
    weight: float,
    preferred: float,
    clearance_weight: float,
    block: int = 4,
) -> list[int] | None:
    """Weighted A* over the padded grid; returns the flat node path (unpadded indices).

    The heuristic is ``weight · max(coarse geodesic distance, Euclidean distance)`` to the
    goal (see :func:`coarse_distance`); nodes whose coarse cell is not joined to the goal
    are never expanded (they cannot reach it). An edge whose mean end room m (the slack,
    or the depth inside Ω ⊖ S when smaller) is below the preferred clearance c costs
    ``length · (1 + clearance_weight · (1 − m / c))``.
    """
    nx, ny, nz = grid.shape
    h = grid.spacing
    coarse = coarse_distance(grid, clearance, targets, block)
    axes = [np.arange(n) for n in grid.shape]
    coarse_field = coarse[
        (axes[0] // block)[:, None, None],
        (axes[1] // block)[None, :, None],
        (axes[2] // block)[None, None, :],
    ]
    offsets = [(axes[d] * h + grid.origin[d] - goal_point[d]) ** 2 for d in range(3)]
    euclid = np.sqrt(
        offsets[0][:, None, None] + offsets[1][None, :, None] + offsets[2][None, None, :]
    )
    heuristic_field = np.full((nx + 2, ny + 2, nz + 2), np.inf)
    heuristic_field[1:-1, 1:-1, 1:-1] = weight * np.maximum(coarse_field, euclid)
    padded_slack = np.full((nx + 2, ny + 2, nz + 2), -np.inf)
    padded_slack[1:-1, 1:-1, 1:-1] = np.where(np.isfinite(coarse_field), grid.slack, -np.inf)
    padded_room = np.full((nx + 2, ny + 2, nz + 2), -np.inf)
    padded_room[1:-1, 1:-1, 1:-1] = grid.room
    py, pz = ny + 2, nz + 2
    # Memoryviews of the flat arrays: indexing them gives Python floats, as fast as a list
    # and without converting every node (A* touches few of them).
    slack = np.ascontiguousarray(padded_slack).ravel().data
    room = np.ascontiguousarray(padded_room).ravel().data
    heuristic = np.ascontiguousarray(heuristic_field).ravel().data
    steps = [int(i * py * pz + j * pz + k) for i, j, k in _OFFSETS]
    lengths = [h * float(np.linalg.norm(offset)) for offset in _OFFSETS]
    thresholds = [2.0 * clearance + length for length in lengths]
    neighbours = list(zip(steps, lengths, thresholds, strict=True))
    two_preferred = 2.0 * max(preferred, 1e-12)

    def pad(flat: int) -> int:
        i, rest = divmod(flat, ny * nz)
        j, k = divmod(rest, nz)
        return (i + 1) * py * pz + (j + 1) * pz + (k + 1)

    def unpad(flat: int) -> int:
        i, rest = divmod(flat, py * pz)
        j, k = divmod(rest, pz)
        return (i - 1) * ny * nz + (j - 1) * nz + (k - 1)

    goal_cost = {pad(node): cost for node, cost in targets.items()}
    best: dict[int, float] = {}
    parent: dict[int, int] = {}
    heap: list[tuple[float, float, int]] = []
    for node, cost in sources.items():
        flat = pad(node)
        if cost < best.get(flat, math.inf) and heuristic[flat] < math.inf:
            best[flat] = cost
            parent[flat] = -1
            heapq.heappush(heap, (cost + heuristic[flat], cost, flat))
    closed: set[int] = set()
    finish = -1
    while heap:
        _, cost, node = heapq.heappop(heap)
        if node in closed:
            continue
        closed.add(node)
        if node in goal_cost:
            finish = node
            break
        s_node = slack[node]
        for step, length, threshold in neighbours:
            other = node + step
            if s_node + slack[other] <= threshold or other in closed:
                continue
            total = room[node] + room[other]
            if total < two_preferred:
                new_cost = cost + length * (1.0 + clearance_weight * (1.0 - total / two_preferred))
            else:
                new_cost = cost + length
            if new_cost < best.get(other, math.inf):
                best[other] = new_cost
                parent[other] = node
                heapq.heappush(heap, (new_cost + heuristic[other], new_cost, other))
    if finish < 0:
        return None
    path = []
    node = finish
    while node != -1:
        path.append(unpad(node))
        node = parent[node]
    return path[::-1]


def connections(
    grid: Grid,
    point: np.ndarray,
    clearance: float,
    radius: int,
    exact: ObstacleSet,
) -> dict[int, float]:
    """Nodes near ``point`` with slack > r joined to it by a segment that misses every C_i."""
    nodes = grid.near_nodes(point, radius)
    if len(nodes) == 0:
        return {}
    slack = grid.slack.ravel()[nodes]
    nodes = nodes[slack > clearance]
    coordinates = grid.coordinates(nodes)
    distances = np.linalg.norm(coordinates - point, axis=1)
    order = np.argsort(distances)
    found: dict[int, float] = {}
    for index in order:
        if not segment_hits(exact, point, coordinates[index]):
            found[int(nodes[index])] = float(distances[index])
    return found
