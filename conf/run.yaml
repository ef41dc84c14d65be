# Stage 3: PPO (rsl-rl) on TrackEnv with the paper's tracking reward -> <run folder>/run.mcap
#   python -m trackrl.run                                  # grasp_lift x allegro, reward=ours, paper Π_h
#   python -m trackrl.run scale=demo                       # embedded CPU demo: tiny Π_h, 8 worlds, few iterations
#   python -m trackrl.run scale=gpu reward=dense           # 16k worlds on CUDA
#   python -m trackrl.run hydra.run.dir=<run folder>       # continue a stopped run (resume: auto), same config
#   python -m trackrl.run -m reward=ours,dense,task seed=0,1,2       # one folder per job
#   python -m trackrl.run scale=demo video=true video_interval=10    # + training videos (mp4, TensorBoard)
# The env's config is conf/env.yaml (task, robot, sim, reward, num_envs, seed, episode_length): composed
# here as it is, with reward=ours and device=auto; TrackEnv reads those keys from this config.
# The source/preprocess/predictor groups are the ones of conf/predictor_train.yaml: the same cache
# keys find (or build) the same stage-1/2 artifacts.
defaults:
  - env                  # conf/env.yaml: the env's groups and keys
  - paths: default       # artifacts_dir (conf/paths/default.yaml)
  - source: synthetic
  - preprocess: default
  - predictor: paper
  - agent: ppo
  - speed: default
  - render: default      # offscreen rendering of the training videos (conf/render/default.yaml)
  - _self_
  - scale: null          # demo | gpu: size presets (override the values below)
  - override reward: ours   # (Hydra: overrides of the included env config come last)

device: auto             # auto (cuda if available, else cpu) | cpu | cuda | cuda:N — env (warp), PPO and Π_h (and stage 2 if it must train)
resume: auto             # auto: continue this config's newest model_<it>.pt in the run folder, skip a finished run
                         # (a requeued Slurm job, a relaunched sweep); true: continue the newest checkpoint whatever
                         # its config; false: start at iteration 0 (runners/resume.py)
profile: false           # true: time env.step and Π_h with CUDA-synchronised timers (Perf/pi_h_share)
eval:
  steps: 100             # deterministic rollout from a reset after training, recorded in run.mcap (0: none)
  worlds: 2              # worlds recorded (qpos, object poses, ...) and drawn on the Foxglove channels
video: false             # true: videos/iter_<it>.mp4 + TensorBoard every video_interval iterations (render.world)
video_interval: 50       # learning iterations between videos (mjlab's --video-interval, in iterations)
video_length: 100        # env steps per video (5 s at 20 Hz)
# stages 1-2, if their artifacts are missing (same meaning as in predictor_train.yaml)
force: false
progress: false

hydra:
  run:   # launch_time = now, but one instant for all torchrun ranks (runners/distributed.py): one folder
    dir: outputs/run/${hydra:runtime.choices.task}-${hydra:runtime.choices.robot}-${hydra:runtime.choices.reward}/${launch_time:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: outputs/multirun/run/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}-${hydra:runtime.choices.reward}-seed${seed}
  job:
    chdir: false
