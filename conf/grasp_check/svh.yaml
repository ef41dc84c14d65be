# Scripted grasps of the grasp check (envs/grasp_check.py) for svh, per grasp_lift object:
# object yaw at spawn (rad), palm offset (m) from the top centre of the object's bounding box,
# open and closed hand poses (joint -> rad; actuated joints only). Found by the search in
# envs/grasp_check.py (`python benchmarks/grasp_check.py --search N --robots svh --objects <object>`:
# random search + Gaussian refinement on classic MuJoCo, scored on the worst of both mass/friction
# corners and the palm 5 mm off in x or y), rounded to 1 mrad / 1 mm, clipped to the joint ranges;
# checked on mujoco-warp by `python benchmarks/grasp_check.py` (benchmarks/RESULTS.md).
grasps:
  005_tomato_soup_can:
    yaw: -0.632
    palm_offset: [-0.086, 0.031, 0.029]
    open: {Thumb_Opposition: 0.147, Thumb_Flexion: 0.048}
    close: {Thumb_Opposition: 0.531, Thumb_Flexion: 0.729, Index_Finger_Proximal: 0.79, Index_Finger_Distal: 0.2, Middle_Finger_Proximal: 0.167, Middle_Finger_Distal: 0.566, Ring_Finger: 0.982, Pinky: 0.982, Finger_Spread: 0.0}
  061_foam_brick:
    yaw: 0.904
    palm_offset: [-0.089, 0.016, 0.037]
    open: {Thumb_Opposition: 0.605, Thumb_Flexion: 0.086}
    close: {Thumb_Opposition: 0.605, Thumb_Flexion: 0.758, Index_Finger_Proximal: 0.742, Index_Finger_Distal: 0.792, Middle_Finger_Proximal: 0.716, Middle_Finger_Distal: 1.33, Ring_Finger: 0.645, Pinky: 0.693, Finger_Spread: 0.027}
  009_gelatin_box:
    yaw: 1.366
    palm_offset: [-0.105, -0.019, 0.013]
    open: {Thumb_Opposition: 0.789, Thumb_Flexion: 0.521}
    close: {Thumb_Opposition: 0.382, Thumb_Flexion: 0.807, Index_Finger_Proximal: 0.673, Index_Finger_Distal: 0.284, Middle_Finger_Proximal: 0.483, Middle_Finger_Distal: 1.212, Ring_Finger: 0.423, Pinky: 0.778, Finger_Spread: 0.128}
  010_potted_meat_can:
    yaw: 1.29
    palm_offset: [-0.097, 0.025, -0.0]
    open: {Thumb_Opposition: 0.304, Thumb_Flexion: 0.268}
    close: {Thumb_Opposition: 0.771, Thumb_Flexion: 0.495, Index_Finger_Proximal: 0.448, Index_Finger_Distal: 1.124, Middle_Finger_Proximal: 0.733, Middle_Finger_Distal: 0.0, Ring_Finger: 0.982, Pinky: 0.967, Finger_Spread: 0.0}
  008_pudding_box:
    yaw: 1.85
    palm_offset: [-0.104, 0.026, 0.024]
    open: {Thumb_Opposition: 0.298, Thumb_Flexion: 0.131}
    close: {Thumb_Opposition: 0.746, Thumb_Flexion: 0.97, Index_Finger_Proximal: 0.0, Index_Finger_Distal: 1.334, Middle_Finger_Proximal: 0.365, Middle_Finger_Distal: 1.06, Ring_Finger: 0.84, Pinky: 0.982, Finger_Spread: 0.583}
  007_tuna_fish_can:
    yaw: 3.097
    palm_offset: [-0.123, 0.028, 0.003]
    open: {Thumb_Opposition: 0.765, Thumb_Flexion: 0.0}
    close: {Thumb_Opposition: 0.753, Thumb_Flexion: 0.499, Index_Finger_Proximal: 0.645, Index_Finger_Distal: 0.979, Middle_Finger_Proximal: 0.436, Middle_Finger_Distal: 0.188, Ring_Finger: 0.982, Pinky: 0.38, Finger_Spread: 0.115}
