"""The independent clearance check against closed forms and brute force."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nerfreach.errors import NerfreachError
from nerfreach.geometry import Polytope
from nerfreach.planning.safety.verification import check_clearance, dense_trajectory


def cube(centre, half) -> Polytope:
    centre = np.asarray(centre, dtype=float)
    return Polytope.box(centre - half, centre + half)


def box_distance(lower_a, upper_a, lower_b, upper_b) -> np.ndarray:
    """Closed-form distance between axis-aligned boxes (rows: one pair each)."""
    gap = np.maximum(0.0, np.maximum(lower_a - upper_b, lower_b - upper_a))
    return np.linalg.norm(gap, axis=-1)


def straight(start, velocity, duration, step=0.1):
    times = np.arange(0.0, duration + 1e-12, step)
    positions = np.asarray(start) + times[:, None] * np.asarray(velocity)
    velocities = np.tile(velocity, (len(times), 1)).astype(float)
    inputs = np.zeros((len(times) - 1, 3))
    return times, positions, velocities, inputs


def test_known_gap_is_reported_exactly():
    obstacle = Polytope.box([2.0, -1.0, -1.0], [3.0, 1.0, 1.0])
    body = cube([0, 0, 0], 0.1)
    times, positions, velocities, inputs = straight([0.0, 1.5, 0.0], [1.0, 0.0, 0.0], 5.0)
    report = check_clearance(times, positions, velocities, inputs, body, [obstacle])
    assert report.collisions == 0 and report.collision_intervals == 0
    assert report.min_clearance_m == pytest.approx(0.4, abs=1e-9)  # 1.5 - 0.1 - 1.0
    assert report.per_obstacle_min_m[0] == pytest.approx(0.4, abs=1e-9)
    assert report.closest_obstacle == 0
    assert 1.9 <= report.min_clearance_time_s <= 3.1
    assert report.max_integration_gap_m == pytest.approx(0.0, abs=1e-12)
    assert len(report.dense_times) == (len(times) - 1) * 10 + 1


def test_passing_through_a_box_is_a_collision():
    obstacle = Polytope.box([2.0, -1.0, -1.0], [3.0, 1.0, 1.0])
    body = cube([0, 0, 0], 0.1)
    times, positions, velocities, inputs = straight([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], 5.0)
    report = check_clearance(times, positions, velocities, inputs, body, [obstacle])
    assert report.collisions > 0
    assert report.collision_intervals == 1
    assert report.min_clearance_m == 0.0
    # The body's centre reaches the middle of the box: 0.5 + 0.1 deep in C-space (a face).
    assert report.max_penetration_m == pytest.approx(0.6, abs=0.02)
    # Colliding dense samples: body x-range [x-0.1, x+0.1] meets [2, 3] for x in [1.9, 3.1].
    colliding = (report.dense_positions[:, 0] >= 1.9 - 1e-9) & (
        report.dense_positions[:, 0] <= 3.1 + 1e-9
    )
    assert report.collisions == int(colliding.sum())


def test_inter_sample_apex_is_caught_by_the_exact_integration():
    # Thrown up from z = 0 at 5 m/s under -10 m/s^2: back at z = 0 after 1 s; apex 1.25 m.
    times = np.array([0.0, 1.0])
    positions = np.zeros((2, 3))
    velocities = np.array([[0.0, 0.0, 5.0], [0.0, 0.0, -5.0]])
    inputs = np.array([[0.0, 0.0, -10.0]])
    ceiling = Polytope.box([-1.0, -1.0, 1.0], [1.0, 1.0, 2.0])
    body = cube([0, 0, 0], 0.05)
    report = check_clearance(times, positions, velocities, inputs, body, [ceiling], dense_factor=20)
    assert report.collisions > 0
    dense_times, dense_positions, gap = dense_trajectory(times, positions, velocities, inputs, 20)
    np.testing.assert_allclose(dense_positions[:, 2], 5 * dense_times - 5 * dense_times**2)
    assert gap == pytest.approx(0.0, abs=1e-12)
    # At the samples alone the body is 0.95 m below the ceiling; the certificate between
    # them still finds the contact in the one gap.
    sparse = check_clearance(times, positions, velocities, inputs, body, [ceiling], dense_factor=1)
    assert sparse.sample_clearance_m == pytest.approx([0.95, 0.95])
    assert sparse.collisions == 1 and sparse.min_clearance_m == 0.0
    assert sparse.min_clearance_lower_m == 0.0


def test_boxes_against_the_closed_form_at_every_dense_time():
    generator = np.random.default_rng(7)
    lows = generator.uniform(0.0, 6.0, size=(6, 3))
    obstacles = [Polytope.box(low, low + generator.uniform(0.3, 1.5, 3)) for low in lows]
    body_low, body_high = np.array([-0.2, -0.1, -0.15]), np.array([0.2, 0.1, 0.05])
    body = Polytope.box(body_low, body_high)
    times = np.arange(0.0, 4.0 + 1e-9, 0.1)
    inputs = generator.uniform(-2.0, 2.0, size=(len(times), 3))
    positions = np.zeros((len(times), 3))
    velocities = np.zeros((len(times), 3))
    positions[0] = [0.5, 0.5, 0.5]
    velocities[0] = [1.0, 1.0, 1.0]
    for k in range(len(times) - 1):
        positions[k + 1] = positions[k] + velocities[k] * 0.1 + inputs[k] * 0.005
        velocities[k + 1] = velocities[k] + inputs[k] * 0.1
    report = check_clearance(
        times, positions, velocities, inputs, body, obstacles, dense_factor=5, dense_clearances=True
    )
    expected = np.stack(
        [
            box_distance(
                report.dense_positions + body_low,
                report.dense_positions + body_high,
                obstacle.vertices.min(axis=0),
                obstacle.vertices.max(axis=0),
            )
            for obstacle in obstacles
        ]
    )
    np.testing.assert_allclose(report.dense_clearance_m, expected.min(axis=0), atol=1e-9)
    # Per obstacle: the smallest exact value found, at the dense samples or between them.
    assert np.all(report.per_obstacle_min_m <= expected.min(axis=1) + 1e-9)
    np.testing.assert_allclose(report.sample_clearance_m, expected.min(axis=0)[::5], atol=1e-9)
    np.testing.assert_allclose(report.sample_times, times)
    # Brute force: the closed form at 400 points per period along the exact ZOH motion.
    fine_times, fine_positions, _ = dense_trajectory(times, positions, velocities, inputs, 400)
    fine = np.stack(
        [
            box_distance(
                fine_positions + body_low,
                fine_positions + body_high,
                obstacle.vertices.min(axis=0),
                obstacle.vertices.max(axis=0),
            )
            for obstacle in obstacles
        ]
    ).min(axis=0)
    assert report.uncertified_gaps == 0
    assert report.min_clearance_lower_m <= fine.min() + 1e-12
    assert report.min_clearance_m - report.min_clearance_lower_m <= 1e-4 + 1e-12
    # 400 points per 0.1 s at < 4 m/s: the brute-force minimum is within 1 mm of the truth.
    # The truth lies in [lower, min_clearance_m] and below the brute-force minimum.
    assert report.min_clearance_m <= fine.min() + 1e-4 + 1e-12
    dense_colliding = expected.min(axis=0) <= 1e-9
    assert report.collisions >= int(dense_colliding.sum())


def _plate_pass(plate_y_max: float):
    """A 2 cm cube crossing x = 0.5 .. 0.52 at 10 m/s, sampled every 0.1 s (1 m apart).

    The dense samples (10 per period) sit at x = 0.055 + 0.1 k, so the body is never over
    the plate at a dense time: the nearest dense distances are 2.5 cm and more.
    """
    times = np.arange(0.0, 0.3 + 1e-12, 0.1)
    start, velocity = np.array([0.055, 0.0, 0.0]), np.array([10.0, 0.0, 0.0])
    positions = start + times[:, None] * velocity
    velocities = np.tile(velocity, (len(times), 1))
    inputs = np.zeros((len(times) - 1, 3))
    plate = Polytope.box([0.5, -1.0, -1.0], [0.52, plate_y_max, 1.0])
    return times, positions, velocities, inputs, cube([0, 0, 0], 0.01), [plate]


def test_crossing_between_dense_samples_is_a_collision():
    times, positions, velocities, inputs, body, obstacles = _plate_pass(1.0)
    report = check_clearance(times, positions, velocities, inputs, body, obstacles)
    dense = check_clearance(
        times, positions, velocities, inputs, body, obstacles, dense_clearances=True
    )
    assert dense.dense_clearance_m.min() >= 0.025 - 1e-9  # the samples see no contact
    assert report.collisions == 1 and report.collision_intervals == 1
    assert report.min_clearance_m == 0.0 and report.min_clearance_lower_m == 0.0
    assert report.certificate_evaluations >= 1


def test_near_miss_between_dense_samples_is_certified_clear():
    """1 mm past the plate's edge between dense samples: clear, and the minimum is 1 mm."""
    times, positions, velocities, inputs, body, obstacles = _plate_pass(-0.011)
    report = check_clearance(times, positions, velocities, inputs, body, obstacles)
    assert report.collisions == 0 and report.uncertified_gaps == 0
    assert report.sample_clearance_m.min() > 0.02
    assert report.min_clearance_lower_m <= 0.001 + 1e-12
    assert report.min_clearance_m >= 0.001 - 1e-12
    assert report.min_clearance_m - report.min_clearance_lower_m <= 1e-4 + 1e-12
    assert 0.0445 <= report.min_clearance_time_s <= 0.0465  # x in [0.5 - 0.01, 0.52 + 0.01]


def test_certificate_against_brute_force_dense_sampling():
    """Random accelerating trajectories with boxes placed near them: the certified bracket
    holds the minimum of 2000 closed-form samples per period, and contact agrees with it."""
    generator = np.random.default_rng(11)
    half = 0.05
    body = cube([0, 0, 0], half)
    outcomes = []
    for trial in range(8):
        times = np.arange(0.0, 1.0 + 1e-9, 0.1)
        inputs = generator.uniform(-6.0, 6.0, size=(len(times) - 1, 3))
        positions = np.zeros((len(times), 3))
        velocities = np.zeros((len(times), 3))
        velocities[0] = generator.uniform(-2.0, 2.0, 3) + [2.0, 2.0, 2.0]
        for k in range(len(times) - 1):
            positions[k + 1] = positions[k] + velocities[k] * 0.1 + inputs[k] * 0.005
            velocities[k + 1] = velocities[k] + inputs[k] * 0.1
        _, fine_positions, _ = dense_trajectory(times, positions, velocities, inputs, 2000)
        picks = fine_positions[generator.integers(0, len(fine_positions), 4)]
        centres = picks + generator.uniform(-0.35, 0.35, (4, 3))
        sizes = generator.uniform(0.02, 0.2, (4, 3))
        obstacles = [Polytope.box(c - h, c + h) for c, h in zip(centres, sizes, strict=True)]
        report = check_clearance(
            times, positions, velocities, inputs, body, obstacles, dense_factor=2
        )
        fine = np.min(
            [
                box_distance(
                    fine_positions - half,
                    fine_positions + half,
                    obstacle.vertices.min(axis=0),
                    obstacle.vertices.max(axis=0),
                )
                for obstacle in obstacles
            ],
            axis=0,
        )
        assert report.uncertified_gaps == 0, trial
        assert report.min_clearance_lower_m <= fine.min() + 1e-12, trial
        assert (report.collisions > 0) == (fine.min() <= 1e-9), trial
        if report.collisions == 0:
            assert report.min_clearance_m <= fine.min() + 1e-4 + 1e-12, trial
        outcomes.append(report.collisions > 0)
    assert any(outcomes) and not all(outcomes)  # both kinds of trajectory were tested


def sample_polytope(polytope: Polytope, count: int, generator) -> np.ndarray:
    """Vertices, points on the edges between vertex pairs and random convex combinations."""
    vertices = polytope.vertices
    pairs = generator.integers(0, len(vertices), size=(count, 2))
    weights = generator.uniform(size=(count, 1))
    on_segments = weights * vertices[pairs[:, 0]] + (1 - weights) * vertices[pairs[:, 1]]
    mixes = generator.dirichlet(np.full(len(vertices), 0.2), size=count) @ vertices
    return np.vstack([vertices, on_segments, mixes])


def test_hulls_against_brute_force_point_sampling():
    generator = np.random.default_rng(3)
    body = Polytope.from_points(generator.normal(scale=0.25, size=(12, 3)))
    obstacles = [
        Polytope.from_points(generator.normal(scale=0.6, size=(15, 3)) + centre)
        for centre in ([2.0, 0.5, 0.0], [3.5, -0.5, 0.5])
    ]
    times = np.linspace(0.0, 3.0, 7)
    positions = np.column_stack([1.6 * times, 0.1 * np.sin(times), np.zeros_like(times)])
    velocities = np.column_stack([np.full_like(times, 1.6), 0.1 * np.cos(times), 0 * times])
    inputs = np.zeros((len(times), 3))
    report = check_clearance(
        times, positions, velocities, inputs, body, obstacles, dense_factor=4, dense_clearances=True
    )
    body_points = sample_polytope(body, 3000, generator)
    obstacle_points = [sample_polytope(obstacle, 3000, generator) for obstacle in obstacles]
    from scipy.spatial import cKDTree

    trees = [cKDTree(points) for points in obstacle_points]
    for sample in range(0, len(report.dense_times), 3):
        moved = body_points + report.dense_positions[sample]
        brute = min(tree.query(moved)[0].min() for tree in trees)
        reported = report.dense_clearance_m[sample]
        # Sampled points lie in the sets, so the brute-force minimum can only be larger.
        assert brute >= reported - 1e-9
        assert brute <= reported + 0.08


def test_no_obstacles_and_json_summary():
    times, positions, velocities, inputs = straight([0, 0, 0], [1, 0, 0], 1.0)
    report = check_clearance(times, positions, velocities, inputs, cube([0, 0, 0], 0.1), [])
    assert report.min_clearance_m == np.inf and report.collisions == 0
    summary = report.to_dict()
    assert summary["min_clearance_m"] is None
    json.dumps(summary)


def test_arena_violations_are_counted():
    arena = Polytope.box([-1.0, -1.0, -1.0], [2.0, 1.0, 1.0])
    times, positions, velocities, inputs = straight([0, 0, 0], [1, 0, 0], 2.0)
    report = check_clearance(
        times, positions, velocities, inputs, cube([0, 0, 0], 0.1), [], arena=arena
    )
    # The body leaves the arena once x + 0.1 > 2.
    assert report.arena_violations == int(np.sum(report.dense_positions[:, 0] + 0.1 > 2 + 1e-9))
    assert report.max_arena_violation_m == pytest.approx(0.1, abs=1e-9)


def test_arena_excursion_between_dense_samples_is_found_exactly():
    """Thrown up to an apex of 1.25 m under a ceiling at 1.2 m, sampled only at the ends."""
    arena = Polytope.box([-1.0, -1.0, -1.0], [1.0, 1.0, 1.2])
    times = np.array([0.0, 1.0])
    positions = np.zeros((2, 3))
    velocities = np.array([[0.0, 0.0, 5.0], [0.0, 0.0, -5.0]])
    inputs = np.array([[0.0, 0.0, -10.0]])
    report = check_clearance(
        times,
        positions,
        velocities,
        inputs,
        cube([0, 0, 0], 0.05),
        [],
        dense_factor=1,
        arena=arena,
    )
    assert report.arena_violations == 1
    assert report.max_arena_violation_m == pytest.approx(1.25 + 0.05 - 1.2, abs=1e-12)


def test_bad_arguments_raise_one_line_errors():
    times, positions, velocities, inputs = straight([0, 0, 0], [1, 0, 0], 1.0)
    body, obstacles = cube([0, 0, 0], 0.1), [cube([5, 0, 0], 1.0)]
    with pytest.raises(NerfreachError, match="positions"):
        check_clearance(times, positions[:-1], velocities, inputs, body, obstacles)
    with pytest.raises(NerfreachError, match="inputs"):
        check_clearance(times, positions, velocities, inputs[:-2], body, obstacles)
    with pytest.raises(NerfreachError, match="times"):
        check_clearance(times[::-1], positions, velocities, inputs, body, obstacles)
    with pytest.raises(NerfreachError, match="dense_factor"):
        check_clearance(times, positions, velocities, inputs, body, obstacles, dense_factor=0)
    bad = positions.copy()
    bad[2, 1] = np.nan
    with pytest.raises(NerfreachError, match="positions"):
        check_clearance(times, bad, velocities, inputs, body, obstacles)
