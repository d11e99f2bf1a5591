"""The arm's kinematics against Drake's plant, and the motion bounds against brute force."""

from __future__ import annotations

import numpy as np
import pytest

from nerfreach.arm.kinematics import (
    box_motion,
    forward_frames,
    forward_spheres,
    lipschitz_table,
    panda,
)


@pytest.fixture(scope="module")
def model():
    return panda()


def test_forward_kinematics_matches_the_drake_plant(model):
    from nerfreach.arm.plant import build_arm_diagram

    diagram, _ = build_arm_diagram(model, [])
    plant = diagram.plant()
    context = plant.GetMyContextFromRoot(diagram.CreateDefaultContext())
    rng = np.random.default_rng(1)
    for q in rng.uniform(model.lower, model.upper, (5, model.num_joints)):
        plant.SetPositions(context, q)
        frames = forward_frames(model, q)[0]
        for i in range(model.num_joints):
            X = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName(f"link{i + 1}"))
            np.testing.assert_allclose(X.GetAsMatrix4(), frames[i], atol=1e-8)


def test_flange_of_the_zero_configuration_is_franka_s(model):
    """At q = 0 the flange is at (0.088, 0, 0.333 + 0.316 + 0.384 − 0.107) (Franka's table)."""
    frames = forward_frames(model, np.zeros(7))[0]
    flange = frames[6] @ np.array([0.0, 0.0, 0.107, 1.0])
    np.testing.assert_allclose(flange[:3], [0.088, 0.0, 0.333 + 0.316 + 0.384 - 0.107], atol=1e-12)


def test_lipschitz_table_bounds_the_jacobian(model):
    """|∂p_s/∂q_i| <= r[s, i] at random configurations (central differences)."""
    table = lipschitz_table(model)
    rng = np.random.default_rng(2)
    eps = 1e-6
    for q in rng.uniform(model.lower, model.upper, (20, 7)):
        for i in range(7):
            step = np.zeros(7)
            step[i] = eps
            speed = (forward_spheres(model, q + step) - forward_spheres(model, q - step))[0]
            speed = np.linalg.norm(speed, axis=1) / (2 * eps)
            assert np.all(speed <= table[:, i] + 1e-6)
    assert np.all(table[model.sphere_link - 1 < 6, 6] == 0.0)  # joint 7 moves only link 7


def test_box_motion_bounds_every_sampled_displacement(model):
    """Sphere centres at sampled configurations of a box move at most the bound from the
    centre, and the bound is not vacuous (within a small factor of the largest sample)."""
    rng = np.random.default_rng(3)
    table = lipschitz_table(model)
    ratios = []
    for _ in range(10):
        center = rng.uniform(model.lower + 0.3, model.upper - 0.3)
        half = rng.uniform(0.01, 0.3, 7)
        bound, _ = box_motion(model, center[None], half[None], table)
        samples = center + rng.uniform(-1, 1, (2000, 7)) * half
        corners = center + np.sign(rng.uniform(-1, 1, (200, 7))) * half
        moved = forward_spheres(model, np.vstack([samples, corners])) - forward_spheres(
            model, center
        )
        displacement = np.linalg.norm(moved, axis=2).max(axis=0)
        assert np.all(displacement <= bound[0] + 1e-12)
        moving = bound[0] > 1e-9
        ratios.append((displacement[moving] / bound[0][moving]).max())
    assert max(ratios) > 0.4  # tight enough to matter
