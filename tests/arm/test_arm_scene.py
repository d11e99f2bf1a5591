"""Arm scenes: the packaged files load, and bad input is one line naming the field."""

from __future__ import annotations

import numpy as np
import pytest

from nerfreach.arm.clearance import ObstacleSet
from nerfreach.arm.kinematics import panda
from nerfreach.arm.run import check_start
from nerfreach.arm.scene import (
    PACKAGED_ARM_SCENES,
    load_arm_scene,
    scene_obstacles,
    validate_configurations,
)
from nerfreach.errors import NerfreachError


@pytest.mark.parametrize("name", PACKAGED_ARM_SCENES)
def test_packaged_scenes_load_with_a_free_start(name):
    scene = load_arm_scene(name)
    model = panda()
    config = validate_configurations(scene, model)
    check_start(model, ObstacleSet(scene_obstacles(scene)), scene, config["start"])


def write(tmp_path, text):
    path = tmp_path / "scene.yaml"
    path.write_text(text)
    return path


def test_unknown_key_names_the_field(tmp_path):
    path = write(tmp_path, "name: x\ndynamics: {max_jerk: 1}\n")
    with pytest.raises(NerfreachError, match=r"dynamics.max_jerk: unknown key"):
        load_arm_scene(path)


def test_goal_outside_the_limits_names_the_joint(tmp_path):
    path = write(
        tmp_path, "start: [0, -0.8, 0, -2.4, 0, 1.6, 0.8]\ngoals: [[0, 0, 0, 0.5, 0, 1, 0]]\n"
    )
    with pytest.raises(
        NerfreachError, match=r"goals\[0\]: joint4 = 0.5 is outside the joint limits"
    ):
        validate_configurations(load_arm_scene(path), panda())


def test_start_in_collision_is_refused(tmp_path):
    path = write(
        tmp_path,
        "start: [0, -0.785, 0, -2.356, 0, 1.571, 0.785]\n"
        "goals: [[0, -0.785, 0, -2.356, 0, 1.571, 0.785]]\n"
        "obstacles: [{kind: box, size: [0.3, 0.3, 0.3], position: [0.3, 0.0, 0.45]}]\n",
    )
    scene = load_arm_scene(path)
    model = panda()
    q = np.array(scene.start)
    with pytest.raises(NerfreachError, match=r"start: the configuration is in collision"):
        check_start(model, ObstacleSet(scene_obstacles(scene)), scene, q)
