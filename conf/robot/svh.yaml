# xArm7 + Schunk SVH (envs/robots/svh.py). 7 + 9 = 16 actions (coupled), 7 + 20 = 27 uncoupled.
name: svh
module: envs.robots.svh   # the robot's code: make_robot(cfg) and KEYS (envs/robots/registry.py)
coupled: true                    # false: all 20 hand joints servoed independently (paper's DoF count)
base_pos: [-0.45, 0.0, 0.0]      # arm base on the table edge, canonical table frame (metres)
base_quat: [1.0, 0.0, 0.0, 0.0]
home_arm: [0.0, 0.0398, 0.0, 0.6676, 3.1416, 0.943, 0.0]  # palm 0.25 m above the origin, facing down, fingers along +x
home_hand: {Thumb_Opposition: 0.5, j5: 0.5}   # hand joints (rad) at home; the others 0
arm_speed: 0.5                   # rad/s at a = 1: arm target += arm_speed * dt * a (released code 1/6 rad/s;
                                 # 2.0 let exploration noise knock objects off the table: benchmarks/RESULTS.md)
max_lr: 5.0e-4                   # docs/reference.md §1: the released code caps SVH's lr at 5e-4
palm_body: palm
hand_gains: {kp: 40.0, kv: 5.0, torque: 1.0, damping: 0.1, armature: 0.01}
# One-to-one fingertips (docs/reference.md §1).
keypoints:
  - {human: thumb, sites: [thumb_tip]}
  - {human: index, sites: [index_tip]}
  - {human: middle, sites: [middle_tip]}
  - {human: ring, sites: [ring_tip]}
  - {human: little, sites: [pinky_tip]}
