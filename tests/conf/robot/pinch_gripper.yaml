# Pinch gripper (tests/robots/pinch_gripper.py): a test-only robot on Hydra's search path
# (tests/test_robot_module.py). 7 + 4 = 11 actions.
name: pinch_gripper
module: tests.robots.pinch_gripper
base_pos: [-0.45, 0.0, 0.0]
base_quat: [1.0, 0.0, 0.0, 0.0]
home_arm: [0.0, -0.1187, 0.0, 0.4843, 3.1416, 0.9678, 0.0]   # palm facing down over the origin
home_hand: {left_j1: 0.1, right_j1: 0.1}
jaw_width: 0.08          # m between the fingers' bases
arm_speed: 0.5
max_lr: 5.0e-3
palm_body: palm
hand_gains: {kp: 40.0, kv: 5.0, torque: 1.0, damping: 0.1, armature: 0.01}
# Two fingers for five human slots: the right finger opposes like the thumb, the left one takes the
# four fingers' slots; only index is rewarded with the thumb, the other three feed the predictor.
keypoints:
  - {human: thumb, sites: [right_tip]}
  - {human: index, sites: [left_tip]}
  - {human: middle, sites: [left_tip], rewarded: false}
  - {human: ring, sites: [left_tip], rewarded: false}
  - {human: little, sites: [left_tip], rewarded: false}
