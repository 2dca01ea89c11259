"""Drive your own simulation loop with the allocator as a library.

Four unicycles in the Robotarium's arena and four go-to-goal tasks. Every step
the allocator reads the poses (3 x N, as rps's `get_poses()`), the safety
filter certifies its inputs (2 x N, as an rps barrier certificate), and this
file integrates the unicycles itself. Swap the integration for
`r.set_velocities(range(N), inputs); r.step()` to drive rps instead.

    python examples/library_loop.py
"""

import numpy as np

from mrta.allocator import AdaptiveAllocator, TeamConfig
from mrta.sim import Unicycle, pose_filter, safety_filter

DT = 0.033  # s, the control period (the Robotarium's)
STEPS = 3636  # 120 s, as the paper's experiments

config = TeamConfig.go_to_goal(
    [[1.2, 0.6], [1.2, -0.6], [-1.2, 0.6], [-1.2, -0.6]], task_ids=["ne", "se", "nw", "sw"], dt=DT
)
robot = Unicycle()  # the same model for every robot; a list gives one per robot
allocator = AdaptiveAllocator(config)
certificate = pose_filter(safety_filter(), robot)  # inputs (2, N), poses (3, N) -> inputs

poses = np.array(
    [
        [-0.45, -0.15, 0.15, 0.45],  # x, m
        [0.0, 0.0, 0.0, 0.0],  # y, m
        [0.0, 1.5, -1.5, 3.1],
    ]
)  # theta, rad
for _k in range(STEPS):
    inputs = allocator.step_poses(poses, robot, safety=certificate)  # rows v (m/s), omega (rad/s)
    v, omega = inputs
    poses = poses + DT * np.array([v * np.cos(poses[2]), v * np.sin(poses[2]), omega])
    poses[2] = np.arctan2(np.sin(poses[2]), np.cos(poses[2]))

decision = allocator.last_decision  # the last step's allocation: a task index per robot
print("robot  task  distance to goal (m)")
for i, (rid, m) in enumerate(zip(decision.ids, decision.top)):
    task = config.tasks[m]
    distance = np.linalg.norm(robot.output(poses[:, i]) - task.goal)  # the output point is what the task steers
    print(f"{rid:>5}  {task.id:>4}  {distance:.3f}")
