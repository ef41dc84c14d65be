# Push Brick (tests/tasks/push_brick.py): a test-only task on Hydra's search path (tests/test_task_module.py).
defaults:
  - _objects   # conf/task/_objects.yaml: the keys it shares with other tasks
  - _self_

name: push_brick
module: tests.tasks.push_brick
objects: [061_foam_brick]
spawn_low: [-0.10, -0.12]
spawn_high: [0.10, 0.12]
goal_offset_low: [0.05, -0.10]    # m, the goal relative to the brick's spawn
goal_offset_high: [0.15, 0.10]
success_tolerance: 0.03
lift_height: 0.05
hold_seconds: 0.25
observations:
  policy:
    goal: {func: "tests.tasks.push_brick:goal_position", unit: "m, table frame"}
  critic: {}
terminations:
  off_table: {func: "envs.tasks.base:off_table"}
  lifted: {func: "tests.tasks.push_brick:lifted_off"}
randomize:
  arm_noise: 0.05
dense_terms:
  approach: {func: "envs.rewards:FingertipDelta", weight: 50.0}
  closeness: {func: "tests.tasks.push_brick:goal_closeness", weight: 10.0}
task_terms:
  at_goal: {func: "envs.rewards:near_goal", weight: 200.0}
