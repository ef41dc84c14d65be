# Lift and Throw (envs/tasks/lift_throw.py): drop the object into the bin. Frame: table top z = 0, robot base at x = -0.45.
defaults:
  - _objects   # conf/task/_objects.yaml: the keys it shares with other tasks
  - _self_

name: lift_throw
module: envs.tasks.lift_throw   # the task's code: make_task(cfg) and KEYS (envs/tasks/registry.py)
spawn_low: [-0.08, -0.20]
spawn_high: [0.08, -0.04]
hold_seconds: 0.25       # resting inside the bin for 5 control steps
bin_inner_half: [0.08, 0.08]
bin_height: 0.10
bin_low: [-0.02, 0.24]    # bin centre range (x, y) on the table
bin_high: [0.08, 0.32]
goal_above: 0.10         # reward goal: bin + (bin_height + goal_above) z
rest_speed: 0.1
observations:     # the task's own terms, appended to the env's groups (envs/observations.py)
  policy:
    bin_pos: {func: "envs.tasks.lift_throw:bin_position", unit: "m, table frame: the bin's centre"}
  critic: {}
terminations:     # failures that end an episode, each logged as Episode/fail_<name>
  off_table: {func: "envs.tasks.lift_throw:off_table_outside_bin"}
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
  success_bonus: {func: "envs.rewards:near_goal", weight: 200.0}   # 1000 / success steps (5)
# The paper's sparse reward (+ the released code's near-goal bonus).
task_terms:
  goal_progress: {func: "envs.rewards:GoalProgress", weight: 2000.0}
  near_goal: {func: "envs.rewards:near_goal", weight: 200.0}
