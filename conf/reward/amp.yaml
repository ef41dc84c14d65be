# reward=amp: the paper's "Adversarial Distribution Matching" baseline (runners/amp.py).
#   r = r_task (the task yaml's sparse `task_terms`, as reward=task) + energy     (the env's reward)
#       + style_weight * r_style                                                  (added by the algorithm)
#   r_style = max(0, 1 - (D - 1)^2 / 4): D tells human fingertip windows (stage-1 human_motion.mcap)
#   from the robot's mapped fingertip windows; LSGAN targets +-1, gradient penalty on human samples.
# The env keeps the robot's windows (`observations.fingertip_window`: an observation group, whose older
# steps the critic sees too); runners.amp:AMPPPO (selected by `algorithm`, merged over agent.algorithm
# by runners/stage3.py) adds r_style to the env's reward as rsl-rl adds RND's, and trains D once per
# PPO iteration. Values: docs/reference.md §3 (MLP [1024, 512] ReLU, wd 1e-4, GP 10).
method: amp
scale: 0.1          # every env term x this before PPO: as reward=task (the sparse task terms; amp_dense: as dense)
task_terms: ${task.task_terms}
observations:
  fingertip_window:
    steps: 4           # control steps per sample (0.2 s at 20 Hz); relative to the first frame's centroid
terms:
  energy_arm: {func: "envs.rewards:joint_speed_l1", weight: -0.003, params: {part: arm}}
  energy_hand: {func: "envs.rewards:joint_speed_l1", weight: -0.0003, params: {part: hand}}
algorithm:
  class_name: runners.amp:AMPPPO
  style_weight: ${..scale}   # r_style's weight: 1 x reward.scale (untuned: style in [0, 1] per step, ~ the
                             # sparse near-goal bonus / 200)
  amp_cfg:                   # the discriminator (runners.amp:StyleDiscriminator)
    human_motion: {source: "${source}", preprocess: "${preprocess}", artifacts_dir: "${artifacts_dir}"}
    hidden: [1024, 512]
    lr: 1.0e-4
    weight_decay: 1.0e-4
    gp: 10.0
    feature_scale: 10.0  # m -> dm
    replay_size: 100000  # policy samples kept for D (FIFO)
    batch_size: 4096     # D minibatch (fresh policy samples; as many replayed and human ones join)
    epochs: 1            # passes over the rollout's samples per PPO iteration
    seed: ${seed}
