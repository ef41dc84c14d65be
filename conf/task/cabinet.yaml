# Cabinet (envs/tasks/cabinet.py): pull the drawer open by its handle.
defaults:
  - _base   # conf/task/_base.yaml: the keys it shares with other tasks
  - _self_

name: cabinet
module: envs.tasks.cabinet   # the task's code: make_task(cfg) and KEYS (envs/tasks/registry.py)
cabinet: {pos: [0.40, 0.0], yaw: 0.0, width: 0.40, height: 0.30, depth: 0.45, drawer_height: 0.12, travel: 0.40}
success_opening: 0.32   # m (released code)
hold_seconds: 0.5       # 10 control steps
observations:     # the task's own terms, appended to the env's groups (envs/observations.py)
  policy: {}
  critic:
    drawer: {func: "envs.tasks.cabinet:drawer_state", unit: "m, m/s: opening and its velocity"}
terminations: {}  # none: the drawer cannot fail (time-out only)
randomize:
  arm_noise: 0.05
  arm_noise_range: 0.0    # + this fraction of each arm joint's range (IsaacGymEnvs AllegroKuka: 0.1)
dense_terms:
  approach: {func: "envs.rewards:FingertipDelta", weight: 50.0}
  grasp_handle: {func: "envs.tasks.cabinet:handle_grasp", weight: 1.0, params: {radius: 0.05}}
  opening: {func: "envs.tasks.cabinet:OpeningProgress", weight: 500.0}
  success_bonus: {func: "envs.rewards:near_goal", weight: 100.0}   # 1000 / success steps (10)
task_terms:
  drawer: {func: "envs.tasks.cabinet:drawer_open", weight: 10.0, params: {limit: 0.32, bonus: 1.0}}
