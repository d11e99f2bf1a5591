"""Clearance bounds, region certificates and the trajectory check against dense sampling."""

from __future__ import annotations

import numpy as np
import pytest

from nerfreach.arm.certify import CertificateSettings, certify_polytope
from nerfreach.arm.clearance import ObstacleSet, refine_clearance, sphere_clearance
from nerfreach.arm.kinematics import forward_frames, forward_spheres, panda
from nerfreach.arm.trajectory_check import check_trajectory
from nerfreach.geometry.distance import signed_distances
from nerfreach.geometry.polytope import Polytope

READY = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])


@pytest.fixture(scope="module")
def model():
    return panda()


def hand(model, q):
    X = forward_frames(model, q)[0, 6]
    return X[:3, 3] + 0.17 * X[:3, 2]


def exact_clearance(model, obstacles, q):
    """Exact (coal) sphere clearances where the plane bound is not already positive."""
    spheres = forward_spheres(model, q)
    lower = sphere_clearance(spheres, model.sphere_radius, obstacles)
    return refine_clearance(spheres, model.sphere_radius, obstacles, lower, below=0.0).min(axis=1)


def box_rows(center, half):
    n = len(center)
    F = np.vstack([np.eye(n), -np.eye(n)])
    return F, np.concatenate([center + half, half - center])


def test_plane_bound_never_exceeds_the_exact_distance():
    rng = np.random.default_rng(0)
    obstacle = Polytope.from_points(rng.normal(size=(30, 3)) * 0.2)
    obstacles = ObstacleSet([obstacle])
    points = rng.uniform(-1, 1, (500, 3))
    bound = sphere_clearance(points[None], np.zeros(500), obstacles)[0]
    exact = signed_distances(points, obstacle)
    assert np.all(bound <= exact + 1e-9)
    assert np.mean(np.isclose(bound, exact, atol=1e-9)) > 0.1  # exact in front of a facet


def test_certified_box_is_free_at_dense_samples(model):
    p = hand(model, READY)
    obstacle = Polytope.box(p + [0.12, -0.1, -0.1], p + [0.3, 0.1, 0.1])
    obstacles = ObstacleSet([obstacle])
    half = np.full(7, 0.05)
    certificate = certify_polytope(model, obstacles, *box_rows(READY, half))
    assert certificate.certified and certificate.boxes_certified > 1
    samples = READY + np.random.default_rng(1).uniform(-1, 1, (1000, 7)) * half
    assert exact_clearance(model, obstacles, samples).min() > 0.0


def test_region_reaching_into_an_object_fails_and_reports_the_collision(model):
    q_in = READY + np.array([0.0, 0.3, 0.0, 0.3, 0.0, 0.0, 0.0])
    p = hand(model, q_in)
    obstacle = Polytope.box(p - 0.04, p + 0.04)
    obstacles = ObstacleSet([obstacle])
    assert exact_clearance(model, obstacles, q_in) < 0.0
    assert exact_clearance(model, obstacles, READY) > 0.0
    center, half = q_in - [0.0, 0.02, 0.0, 0.02, 0.0, 0.0, 0.0], np.full(7, 0.03)
    settings = CertificateSettings(min_motion=0.03)
    certificate = certify_polytope(model, obstacles, *box_rows(center, half), settings)
    assert not certificate.certified
    assert len(certificate.failures) and len(certificate.colliding)
    assert np.all(exact_clearance(model, obstacles, certificate.colliding) < 0.0)


def test_trajectory_check_catches_a_collision_between_samples(model):
    q_mid = READY + np.array([0.0, 0.3, 0.0, 0.3, 0.0, 0.0, 0.0])
    p = hand(model, q_mid)
    obstacles = ObstacleSet([Polytope.box(p - 0.03, p + 0.03)])
    q_a, q_b = READY, READY + 2 * (q_mid - READY)
    assert exact_clearance(model, obstacles, np.vstack([q_a, q_b])).min() > 0.0
    speed = np.abs(q_b - q_a)[None]  # one second from q_a to q_b
    coarse = check_trajectory(model, obstacles, np.array([0.0, 1.0]), np.vstack([q_a, q_b]), speed)
    assert coarse.min_sample_clearance > 0.0 and not coarse.collision_free


def test_certified_trajectory_bound_is_below_the_densely_sampled_clearance(model):
    p = hand(model, READY)
    obstacles = ObstacleSet([Polytope.box(p + [0.1, -0.1, -0.1], p + [0.3, 0.1, 0.1])])
    q_b = READY + np.array([0.2, 0.0, -0.2, 0.0, 0.3, 0.0, 0.0])
    times = np.linspace(0.0, 1.0, 21)
    positions = READY + times[:, None] * (q_b - READY)
    speeds = np.tile(np.abs(q_b - READY), (20, 1))
    result = check_trajectory(model, obstacles, times, positions, speeds)
    dense = READY + np.linspace(0, 1, 401)[:, None] * (q_b - READY)
    spheres = forward_spheres(model, dense)
    lower = sphere_clearance(spheres, model.sphere_radius, obstacles)
    exact = refine_clearance(spheres, model.sphere_radius, obstacles, lower, below=0.3)
    assert result.collision_free
    assert result.min_certified_clearance <= exact.min() + 1e-12
    assert result.min_certified_clearance > 0.5 * exact.min()


def test_cuts_drop_the_colliding_part_and_keep_the_seed(model):
    from nerfreach.arm.regions import GrowthSettings, certify_with_cuts

    q_in = READY + np.array([0.4, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    p = hand(model, q_in)
    obstacles = ObstacleSet([Polytope.box(p - 0.02, p + 0.02)])
    seed = READY
    assert exact_clearance(model, obstacles, seed) > 0.0 > exact_clearance(model, obstacles, q_in)
    center = (seed + q_in) / 2
    half = np.abs(q_in - seed) / 2 + 0.02
    settings = GrowthSettings(margin=0.01, certificate=CertificateSettings(min_motion=0.03))
    certified, rounds = certify_with_cuts(model, obstacles, *box_rows(center, half), seed, settings)
    assert certified is not None and rounds[-1].certified and len(rounds) > 1
    F, g = certified
    assert np.all(F @ seed <= g - 0.01) and np.any(F @ q_in > g)
    samples = center + np.random.default_rng(4).uniform(-1, 1, (4000, 7)) * half
    inside = samples[np.all(samples @ F.T <= g, axis=1)]
    assert len(inside) > 100 and exact_clearance(model, obstacles, inside).min() > 0.0
