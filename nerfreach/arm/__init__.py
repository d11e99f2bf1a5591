"""nerfreach.arm: a 7-DOF arm among NeRF objects, the tube guarantee in joint space (DESIGN §6d).

* ``kinematics``: the arm (Panda kinematics, collision spheres), batched forward kinematics and
  the Lipschitz bounds of sphere motion over joint boxes;
* ``clearance``: sound sphere-obstacle clearance bounds; ``certify``: box covers of regions;
* ``regions``: IrisZo regions along a route, certified or cut; ``tube``: the joint-space error
  tube; ``mpc``: the joint-space corridor MPC; ``trajectory_check``: the certified check of an
  executed trajectory; ``scene``: arm scenes from YAML; ``plant``: the Drake plant and collision
  checker; ``run``: one closed-loop run of a scene.
"""
