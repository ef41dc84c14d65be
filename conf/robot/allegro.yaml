# xArm7 + Allegro hand (envs/robots/allegro.py). 7 + 16 = 23 actions.
name: allegro
module: envs.robots.allegro   # the robot's code: make_robot(cfg) and KEYS (envs/robots/registry.py)
base_pos: [-0.45, 0.0, 0.0]      # arm base on the table edge, canonical table frame (metres)
base_quat: [1.0, 0.0, 0.0, 0.0]
home_arm: [0.0, -0.1187, 0.0, 0.4843, 3.1416, 0.9678, 0.0]  # palm centre 0.25 m above the origin, facing down, fingers along +x
home_hand: {th_j0: 0.9, th_j1: 0.1, ff_j1: 0.1, mf_j1: 0.1, rf_j1: 0.1}   # hand joints (rad) at home; the others 0
arm_speed: 0.5                   # rad/s at a = 1: arm target += arm_speed * dt * a (released code 1/6 rad/s;
                                 # 2.0 let exploration noise knock objects off the table: benchmarks/RESULTS.md)
max_lr: 5.0e-3                   # PPO adaptive-KL lr clamp (docs/reference.md §1: 5e-3 general)
palm_body: palm
hand_gains: {kp: 40.0, kv: 5.0, torque: 1.0, damping: 0.1, armature: 0.01}
# Released-code map (docs/reference.md §1): Allegro ring fills the human LITTLE slot; the human ring slot is
# the mean of Allegro middle and ring, fed to the predictor but not rewarded.
keypoints:
  - {human: thumb, sites: [th_tip]}
  - {human: index, sites: [ff_tip]}
  - {human: middle, sites: [mf_tip]}
  - {human: ring, sites: [mf_tip, rf_tip], rewarded: false}
  - {human: little, sites: [rf_tip]}
