# Grasp and Lift (envs/tasks/grasp_lift.py). Frame: table top z = 0, robot base at x = -0.45.
defaults:
  - _objects   # conf/task/_objects.yaml: the keys it shares with other tasks
  - _self_

name: grasp_lift
module: envs.tasks.grasp_lift   # the task's code: make_task(cfg) and KEYS (envs/tasks/registry.py)
spawn_low: [-0.10, -0.12]
spawn_high: [0.10, 0.12]
goal_height: 0.45        # m, COM height of the goal (released code)
hold_seconds: 2.5        # released code 50 steps = 2.5 s (paper: 5 s)
observations:     # the task's own terms, appended to the env's groups (envs/observations.py)
  policy: {}
  critic: {}
terminations:     # failures that end an episode, each logged as Episode/fail_<name>
  off_table: {func: "envs.tasks.base:off_table"}
randomize:
  arm_noise: 0.05        # rad, uniform on the arm's initial joints
  arm_noise_range: 0.0    # + this fraction of each arm joint's range (IsaacGymEnvs AllegroKuka: 0.1)
  friction_scale: [0.8, 1.2]
  mass_scale: [0.8, 1.2]
# AllegroKuka dense terms (docs/reference.md §2); weights as in IsaacGymEnvs.
dense_terms:
  fingertip_delta: {func: "envs.rewards:FingertipDelta", weight: 50.0}
  lift: {func: "envs.rewards:lift_height", weight: 20.0, params: {offset: 0.05, max_height: 0.5}}
  lift_bonus: {func: "envs.rewards:LiftBonus", weight: 300.0, params: {threshold: 0.15}}
  keypoint_delta: {func: "envs.rewards:GoalDelta", weight: 200.0}
  success_bonus: {func: "envs.rewards:near_goal", weight: 20.0}   # 1000 / success steps (50)
# The paper's sparse reward (+ the released code's near-goal bonus).
task_terms:
  goal_progress: {func: "envs.rewards:GoalProgress", weight: 2000.0}
  near_goal: {func: "envs.rewards:near_goal", weight: 200.0}
