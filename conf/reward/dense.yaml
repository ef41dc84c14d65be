# The privileged dense reward (IsaacGymEnvs AllegroKuka terms, docs/reference.md §2) adapted per task: the task
# yaml's `dense_terms`, plus the energy penalty on every preset (envs/rewards.py documents the schema).
method: dense        # the run's method in reports (runners/report.py)
scale: 0.01          # every term x this before PPO: IsaacGymEnvs AllegroKuka runs its dense reward with reward_shaper scale_value 0.01
task_terms: ${task.dense_terms}
terms:
  energy_arm: {func: "envs.rewards:joint_speed_l1", weight: -0.003, params: {part: arm}}
  energy_hand: {func: "envs.rewards:joint_speed_l1", weight: -0.0003, params: {part: hand}}
