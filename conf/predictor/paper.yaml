# Π_h as in the paper: causal transformer, 6 layers, 8 heads, hidden 512, context L = 16, MSE,
# Gaussian noise on input keypoints only. Released-code choices in comments (docs/reference.md §1).
model:
  context: 16            # code: 8
  layers: 6
  heads: 8
  hidden: 512
  mlp_ratio: 4
  pointnet: [64, 128, 256]   # per-point MLP widths before max-pool (code: 512, 512, 512)
  max_objects: 5
  num_points: 100
  vocab: 22              # goal labels 0..21 (trackrl_core.objects.NUM_LABELS)
  position: relative     # learned per-head bias on step distance | timestep (code: learned step embedding)
  max_timestep: 256
  output: delta          # next = input + Δ | absolute (code)
train:
  epochs: 2000           # code: 2000 (an epoch = every training position scored once)
  checkpoint_every: 50   # epochs between checkpoints / validation losses (epochs are short)
  select: best_val       # best_val: return the weights of the best validation check | last
  patience: 500          # stop after this many epochs without a better validation loss (null: never)
  batch_size: 64         # code: 64
  window: 128            # steps per training window (>= receptive field layers*(L-1)+1 = 91)
  lr: 1.0e-4             # code: AdamW 1e-4, wd 0.01
  weight_decay: 0.01
  warmup_steps: 500
  min_lr_ratio: 0.05     # cosine decays to lr * this
  grad_clip: 1.0
  loss: mse              # mse | l1 (code)
  input_noise: 0.001     # σ (metres) on input keypoints; the paper gives no value (code: 0.05). A
                         # linear predictor trained on 3 mm noise loses to constant velocity on clean
                         # inputs, on 1 mm it keeps its lead (benchmarks/predictor_linear_baseline.py)
  cloud_noise: 0.0       # σ (metres) on cloud points (code: 0.01)
  random_distractors: 0  # up to this many static random objects per window
  object_subsample: null # keep the goal object + U{0..N} of the scene's others per window (code: 2); null: all
  rotate_z: 0.3          # rad, uniform ± about z through the objects' centroid
  translate_xy: 0.05     # metres, uniform ± in the table plane
  bf16: true             # autocast on CUDA
  seed: 0
  lead_in:               # predictor/lead_in.py: paths back to each clip from far, still, retreating, misshapen starts
    copies: 4            # lead-ins per training clip (0: the clips alone)
    distance_m: [0.1, 0.6]   # start: fingertip centroid this far from the goal object's centre
    pause_steps: [0, 40]     # still this long first (and after a retreat)
    retreat_fraction: 0.3    # of the lead-ins that first move further away
    retreat_m: [0.05, 0.2]
    speed_mps: [0.15, 0.5]   # mean speed of each move
    shape_noise_m: [0.0, 0.08]   # per-fingertip noise on the start's hand shape, σ uniform in this range
    lift_mm: 10.0        # joins the clip before its goal object rises this much
    seed: 0
eval:
  horizons: [5, 10, 20]  # closed-loop drift horizons (steps)
  stride: 2              # rollout start every this many steps of each validation sequence
  batch_size: 256        # windows per evaluation forward
  viz_sequences: 3       # validation sequences drawn on /predictor/rollouts
  guidance:              # predictor/guidance.py: robot-like histories, closed loop to the grasp
    horizons: [10, 20, 40]   # closed-loop steps before the human's grasp frame
    offsets_mm: [20, 50]     # constant fingertip offsets of the history
    lags: [0.5]              # the hand at this fraction of the human's speed
    lift_steps: 10           # steps after the grasp frame for "rises with the object"
    lift_mm: 10.0            # goal object this much above its first height: the grasp frame
    reach_mm: 30.0           # fingertips within this of the object's surface: "reached"
    rise_mm: 20.0            # object rises at least this after the grasp: scored for "rise"
    window: false            # also score the released code's sliding window of L steps (recomputed)
    hold_steps: 300          # static hold after each clip: Π_h's drift past its training horizon
    seed: 0
  guidance_far:          # predictor/guidance_far.py: closed loop from far, still / retreating / robot-shaped starts
    distances_m: [0.15, 0.3, 0.5]
    rollouts: 64         # per (history kind, distance)
    steps: 60            # closed-loop steps (3 s at 20 Hz)
    reach_mm: 30.0       # closest fingertip this close to the goal's surface: reached
    away_speed: 0.05     # m/s of the "away" histories
    # the Allegro's fingertip map (conf/robot/allegro.yaml) in its home pose, offsets from the
    # centroid, thumb..little (tests/test_guidance_far.py checks them against the env)
    robot_shape: [[-0.1842, -0.0961, -0.1001], [0.046, -0.0249, 0.025], [0.046, 0.0186, 0.025],
                  [0.046, 0.0403, 0.025], [0.046, 0.0621, 0.025]]
    ablations: true      # also still starts without the object clouds / with label 0
    seed: 0
