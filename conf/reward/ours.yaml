# reward=ours (the paper's method): r_track + λ·r_task + energy.
#   r_track: envs.rewards:track — −‖Π_h(robot keypoint history ≤ t) − kʳ_{t+1}‖² over rewarded fingertips,
#            Π_h's prediction read from the env's command `pi_h` (envs/commands.py)
#   r_task:  the task yaml's sparse `task_terms` (as reward=task), summed with weight λ = `task_weight` by
#            the env's reward manager (the paper fixes λ across tasks without giving it; the released
#            code sums task + track, i.e. λ = 1)
#   energy:  the same joint-speed penalties as reward=dense/task
# Π_h: `commands.pi_h` says this preset needs it; the stage-3 assembly (runners/stage3.py) finds (or
# builds) the predictor artifact of the source/preprocess/predictor groups, loads it once and hands
# the env the command that decodes it step by step.
method: ours        # the run's method in reports (runners/report.py)
scale: 0.1          # every term x this before PPO: the released code multiplies task + track by 0.1 before PPO
task_weight: 1.0       # λ
task_terms: ${task.task_terms}
commands:
  pi_h:
    artifact: null     # a predictor.mcap path here wins over the cache lookup
    dtype: auto        # Π_h compute dtype: auto (bfloat16 on CUDA: 2.4x faster at 16k worlds, 0.10-0.16 mm from
                       # float32 on the tiny model; float32 on CPU) | float32 | bfloat16
terms:
  track:
    func: "envs.rewards:track"
    weight: 100.0      # CPU learning check (benchmarks/RESULTS.md): at 10 the energy terms outweighed
                       # tracking (fingertips 0.17 -> 0.16 m from the object); at 100 they approach (0.19 -> 0.12 m)
    params:
      command: pi_h    # the command whose prediction r_track compares the fingertips with
      norm: l2sq       # l2sq (paper: squared L2 over rewarded tips) | l1mean (released code: mean |·|)
  energy_arm: {func: "envs.rewards:joint_speed_l1", weight: -0.003, params: {part: arm}}
  energy_hand: {func: "envs.rewards:joint_speed_l1", weight: -0.0003, params: {part: hand}}
