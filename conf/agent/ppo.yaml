# rsl-rl 5.5.1 OnPolicyRunner + PPO (runners/runner.py turns this into the runner's dict).
# Values: the released code's PPO (hgaurav2k/trackr cfg/train/*PPO*.yaml, algo/ppo/ppo.py). Paper policy: MLP 4 x 128 on [proprio, PointNet(cloud)];
# the code's [512, 256, 128] is `agent.actor.hidden_dims=[512,256,128]`.
num_steps_per_env: 10            # horizon
max_iterations: 1000             # total learning iterations of the run (resume counts from the checkpoint)
max_minutes: null                # or stop (cleanly: checkpoint, eval, run.mcap) after this many minutes of learning
save_interval: 50                # checkpoint model_<it>.pt every this many iterations (and at the end)
check_for_nan: true              # rsl-rl raises on NaN observations/rewards from the env
init_at_random_ep_len: true      # spread episode phases at the start (rsl-rl learn(init_at_random_ep_len))
minibatch_size: 4096             # -> algorithm.num_mini_batches = num_envs * horizon // minibatch_size (>= 1)
logger: tensorboard
obs_groups:
  actor: [policy, cloud]
  critic: [policy, cloud, critic] # asymmetric critic: + privileged state
actor:
  class_name: runners.models:PointNetMLPModel
  hidden_dims: [128, 128, 128, 128]
  activation: elu
  obs_normalization: true
  cloud_groups: [cloud]
  num_points: 100
  pointnet_dims: [64, 64, 64]
  zero_mean_bias: false          # true: the action means' bias starts at 0 (released code; rsl-rl draws it)
  distribution_cfg:
    class_name: GaussianDistribution
    init_std: 1.0                # initial log-std 0
    std_type: log
critic:
  class_name: runners.models:PointNetMLPModel
  hidden_dims: [128, 128, 128, 128]
  activation: elu
  obs_normalization: true
  cloud_groups: [cloud]
  num_points: 100
  pointnet_dims: [64, 64, 64]
  value_normalization: true      # learn returns / running std (released code: rl_games normalize_value)
algorithm:
  class_name: runners.ppo:CappedLrPPO
  learning_rate: 1.0e-4          # initial; adapted on KL
  schedule: adaptive
  desired_kl: 0.02               # /1.5 when KL > 0.04, x1.5 when KL < 0.01 (rsl-rl's rule)
  max_learning_rate: ${robot.max_lr}   # per robot (paper: lower for more DoF); code 5e-3, SVH 5e-4
  min_learning_rate: 1.0e-6      # code's floor; rsl-rl's own floor 1e-5 applies first
  num_learning_epochs: 5
  clip_param: 0.2
  use_clipped_value_loss: true
  gamma: 0.99
  lam: 0.95
  value_loss_coef: 4.0
  entropy_coef: 0.0
  max_grad_norm: 1.0
  optimizer: adam
  normalize_advantage_per_mini_batch: false   # advantages normalised over the whole batch
  bounds_loss_coef: 0.0          # released code: 1e-4 (keeps action means inside [-1.1, 1.1])
