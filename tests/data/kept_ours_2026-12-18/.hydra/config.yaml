artifacts_dir: ${oc.env:TRACKRL_ARTIFACTS,outputs/artifacts}
source:
  name: synthetic
  root: ${oc.env:TRACKRL_DATA,outputs/data}/synthetic
  camera: master
  fps: 30
  generator:
    seed: 0
    num_sequences: 200
    num_subjects: 10
    object_ids: null
    max_distractors: 3
    left_fraction: 0.1
    flipped_tag_fraction: 0.3
    gap_probability: 0.3
    long_gap_probability: 0.05
    noise_mm:
    - 0.0
    - 1.5
    label_cameras: 1
preprocess:
  fps: 20
  max_gap: 5
  long_gap: split
  min_frames: 10
  left_hand: mirror
  points_seed: 0
  viz_sequences: 3
  split:
    by: subject
    val_fraction: 0.1
    seed: 0
predictor:
  model:
    context: 8
    layers: 2
    heads: 2
    hidden: 64
    mlp_ratio: 2
    pointnet:
    - 32
    - 64
    max_objects: 5
    num_points: 100
    vocab: 22
    position: relative
    max_timestep: 256
    output: delta
  train:
    epochs: 60
    checkpoint_every: 5
    select: best_val
    patience: 500
    batch_size: 32
    window: 32
    lr: 0.001
    weight_decay: 0.01
    warmup_steps: 50
    min_lr_ratio: 0.05
    grad_clip: 1.0
    loss: mse
    input_noise: 0.001
    cloud_noise: 0.0
    random_distractors: 0
    object_subsample: null
    rotate_z: 0.3
    translate_xy: 0.05
    bf16: true
    seed: 0
  eval:
    horizons:
    - 5
    - 10
    - 20
    stride: 4
    batch_size: 256
    viz_sequences: 3
    guidance:
      horizons:
      - 10
      - 20
      - 40
      offsets_mm:
      - 20
      - 50
      lags:
      - 0.5
      lift_steps: 10
      lift_mm: 10.0
      reach_mm: 30.0
      rise_mm: 20.0
      window: false
      hold_steps: 100
      seed: 0
task:
  num_points: 100
  cloud_seed: 0
  table_half:
  - 0.5
  - 0.5
  objects:
  - 005_tomato_soup_can
  - 061_foam_brick
  - 009_gelatin_box
  - 010_potted_meat_can
  - 008_pudding_box
  - 007_tuna_fish_can
  collision: hull
  hull_max_vertices: 64
  yaw_range:
  - -3.14159
  - 3.14159
  success_tolerance: 0.1
  lift_height: 0.1
  pregrasp:
    fraction: 0.0
    anneal_success: 0.5
    ema: 0.05
  name: grasp_lift
  module: envs.tasks.grasp_lift
  spawn_low:
  - -0.1
  - -0.12
  spawn_high:
  - 0.1
  - 0.12
  goal_height: 0.45
  hold_seconds: 2.5
  observations:
    policy: {}
    critic: {}
  terminations:
    off_table:
      func: envs.tasks.base:off_table
  randomize:
    arm_noise: 0.05
    arm_noise_range: 0.0
    friction_scale:
    - 0.8
    - 1.2
    mass_scale:
    - 0.8
    - 1.2
  dense_terms:
    fingertip_delta:
      func: envs.rewards:FingertipDelta
      weight: 50.0
    lift:
      func: envs.rewards:lift_height
      weight: 20.0
      params:
        offset: 0.05
        max_height: 0.5
    lift_bonus:
      func: envs.rewards:LiftBonus
      weight: 300.0
      params:
        threshold: 0.15
    keypoint_delta:
      func: envs.rewards:GoalDelta
      weight: 200.0
    success_bonus:
      func: envs.rewards:near_goal
      weight: 20.0
  task_terms:
    goal_progress:
      func: envs.rewards:GoalProgress
      weight: 2000.0
    near_goal:
      func: envs.rewards:near_goal
      weight: 200.0
robot:
  name: allegro
  base_pos:
  - -0.45
  - 0.0
  - 0.0
  base_quat:
  - 1.0
  - 0.0
  - 0.0
  - 0.0
  home_arm:
  - 0.0
  - -0.1187
  - 0.0
  - 0.4843
  - 3.1416
  - 0.9678
  - 0.0
  home_hand:
    th_j0: 0.9
    th_j1: 0.1
    ff_j1: 0.1
    mf_j1: 0.1
    rf_j1: 0.1
  arm_speed: 0.5
  max_lr: 0.005
  palm_body: palm
  hand_gains:
    kp: 40.0
    kv: 5.0
    torque: 1.0
    damping: 0.1
    armature: 0.01
  keypoints:
  - human: thumb
    sites:
    - th_tip
  - human: index
    sites:
    - ff_tip
  - human: middle
    sites:
    - mf_tip
  - human: ring
    sites:
    - mf_tip
    - rf_tip
    rewarded: false
  - human: little
    sites:
    - rf_tip
sim:
  dt: 0.008333333333333333
  decimation: 6
  integrator: implicitfast
  cone: pyramidal
  solver: newton
  iterations: 20
  ls_iterations: 20
  gravity:
  - 0.0
  - 0.0
  - -9.81
  solref:
  - 0.01
  - 1.0
  solimp:
  - 0.95
  - 0.99
  - 0.001
  - 0.5
  - 2.0
  contact:
    hand:
      friction:
      - 1.0
      - 0.005
      - 0.0001
      condim: 4
      priority: 1
    arm:
      friction:
      - 0.8
      - 0.005
      - 0.0001
      condim: 3
      priority: 0
    object:
      friction:
      - 1.0
      - 0.005
      - 0.0001
      condim: 4
      priority: 2
    world:
      friction:
      - 0.8
      - 0.005
      - 0.0001
      condim: 3
      priority: 0
  coupling_solref:
  - 0.005
  - 1.0
  coupling_solimp:
  - 0.99
  - 0.999
  - 0.0001
  - 0.5
  - 2.0
  limit_solref:
  - 0.01
  - 1.0
  limit_solimp:
  - 0.95
  - 0.99
  - 0.001
  - 0.5
  - 2.0
  nconmax: 64
  njmax: 512
  capture: true
reward:
  method: ours
  scale: 0.1
  task_weight: 1.0
  task_terms: ${task.task_terms}
  terms:
    track:
      func: runners.tracking:TrackingReward
      weight: 100.0
      params:
        artifact: null
        norm: l2sq
        scale: 1.0
        dtype: auto
    energy_arm:
      func: envs.rewards:joint_speed_l1
      weight: -0.003
      params:
        part: arm
    energy_hand:
      func: envs.rewards:joint_speed_l1
      weight: -0.0003
      params:
        part: hand
agent:
  num_steps_per_env: 10
  max_iterations: 70
  max_minutes: null
  save_interval: 1000000
  check_for_nan: true
  init_at_random_ep_len: true
  minibatch_size: 640
  logger: tensorboard
  obs_groups:
    actor:
    - policy
    - cloud
    critic:
    - policy
    - cloud
    - critic
  actor:
    class_name: runners.models:PointNetMLPModel
    hidden_dims:
    - 128
    - 128
    - 128
    - 128
    activation: elu
    obs_normalization: true
    cloud_groups:
    - cloud
    num_points: 100
    pointnet_dims:
    - 64
    - 64
    - 64
    zero_mean_bias: false
    distribution_cfg:
      class_name: GaussianDistribution
      init_std: 1.0
      std_type: log
  critic:
    class_name: runners.models:PointNetMLPModel
    hidden_dims:
    - 128
    - 128
    - 128
    - 128
    activation: elu
    obs_normalization: true
    cloud_groups:
    - cloud
    num_points: 100
    pointnet_dims:
    - 64
    - 64
    - 64
    value_normalization: true
  algorithm:
    class_name: runners.ppo:CappedLrPPO
    learning_rate: 0.0001
    schedule: adaptive
    desired_kl: 0.02
    max_learning_rate: ${robot.max_lr}
    min_learning_rate: 1.0e-06
    num_learning_epochs: 5
    clip_param: 0.2
    use_clipped_value_loss: true
    gamma: 0.99
    lam: 0.95
    value_loss_coef: 4.0
    entropy_coef: 0.0
    max_grad_norm: 1.0
    optimizer: adam
    normalize_advantage_per_mini_batch: false
    bounds_loss_coef: 0.0
speed:
  per_step_checks: false
  pi_h_graph: false
  pi_h_prefetch: false
  fused_adam: false
  compile: null
  pool_first: false
  share_pointnet: false
render:
  width: 640
  height: 480
  world: 0
  headlight:
    ambient: 0.4
    diffuse: 0.7
  camera:
    azimuth: 160.0
    elevation: -30.0
    min_distance: 0.5
    distance_per_m: 1.0
    smoothing: 0.2
  markers:
    fingertip_radius: 0.009
    prediction_radius: 0.007
    rewarded_only: true
  tensorboard_width: 320
device: cpu
seed: 1
num_envs: 128
episode_length: 200
resume: auto
profile: false
eval:
  steps: 0
  worlds: 2
video: false
video_interval: 50
video_length: 100
force: false
progress: false
