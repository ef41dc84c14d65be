# The paper's sparse task reward: the task yaml's `task_terms` (grasp/clutter/throw: lifted *
# ReLU(d_{t-1} - d_t) x2000 + near-goal bonus; cabinet: x (1 + c [x >= limit])), plus energy.
method: task        # the run's method in reports (runners/report.py)
scale: 0.1          # every term x this before PPO: the released code multiplies its rewards by 0.1 before PPO
task_terms: ${task.task_terms}
terms:
  energy_arm: {func: "envs.rewards:joint_speed_l1", weight: -0.003, params: {part: arm}}
  energy_hand: {func: "envs.rewards:joint_speed_l1", weight: -0.0003, params: {part: hand}}
