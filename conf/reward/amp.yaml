# reward=amp: the paper's "Adversarial Distribution Matching" baseline (runners/amp.py).
#   r = r_task (the task yaml's sparse `task_terms`, as reward=task) + w_style * r_style + energy
#   r_style = max(0, 1 - (D - 1)^2 / 4): D tells human fingertip windows (stage-1 human_motion.mcap)
#   from the robot's mapped fingertip windows; LSGAN targets +-1, gradient penalty on human samples.
# D is trained once per PPO iteration by runners.amp:AMPPPO (selected by `algorithm`, merged over
# agent.algorithm by runners/train.py). Values: docs/reference.md §3 (MLP [1024, 512] ReLU, wd 1e-4, GP 10).
method: amp
scale: 0.1          # every term x this before PPO: as reward=task (the sparse task terms; amp_dense: as dense)
task_terms: ${task.task_terms}
terms:
  amp:
    func: "runners.amp:AdversarialReward"
    weight: 1.0          # untuned: style in [0, 1] per step, ~ the sparse near-goal bonus / 200
    params:
      human_motion: {source: "${source}", preprocess: "${preprocess}", artifacts_dir: "${artifacts_dir}"}
      window: 4          # control steps per sample (0.2 s at 20 Hz); relative to the first frame's centroid
      hidden: [1024, 512]
      lr: 1.0e-4
      weight_decay: 1.0e-4
      gp: 10.0
      feature_scale: 10.0  # m -> dm
      replay_size: 100000  # policy samples kept for D (FIFO)
      batch_size: 4096     # D minibatch (fresh policy samples; as many replayed and human ones join)
      epochs: 1            # passes over the rollout's samples per PPO iteration
      seed: ${seed}
  energy_arm: {func: "envs.rewards:joint_speed_l1", weight: -0.003, params: {part: arm}}
  energy_hand: {func: "envs.rewards:joint_speed_l1", weight: -0.0003, params: {part: hand}}
algorithm:
  class_name: runners.amp:AMPPPO
