# Scripted grasps of the grasp check (envs/grasp_check.py) for xhand, per grasp_lift object:
# object yaw at spawn (rad), palm offset (m) from the top centre of the object's bounding box,
# open and closed hand poses (joint -> rad; actuated joints only). Found by the search in
# envs/grasp_check.py (`python benchmarks/grasp_check.py --search N --robots xhand --objects <object>`:
# random search + Gaussian refinement on classic MuJoCo, scored on the worst of both mass/friction
# corners and the palm 5 mm off in x or y), rounded to 1 mrad / 1 mm, clipped to the joint ranges;
# checked on mujoco-warp by `python benchmarks/grasp_check.py` (benchmarks/RESULTS.md).
grasps:
  005_tomato_soup_can:
    yaw: 3.485
    palm_offset: [-0.076, 0.016, 0.001]
    open: {thumb_bend_joint: 0.46, thumb_rota_joint1: -0.313, thumb_rota_joint2: 1.278}
    close: {thumb_bend_joint: 1.315, thumb_rota_joint1: 0.291, thumb_rota_joint2: 1.388, index_joint1: 1.108, index_joint2: 1.565, mid_joint1: 0.896, mid_joint2: 0.499, ring_joint1: 1.815, ring_joint2: 1.919, pinky_joint1: 1.919, pinky_joint2: 0.882}
  061_foam_brick:
    yaw: 0.113
    palm_offset: [-0.063, 0.021, 0.0]
    open: {thumb_bend_joint: 0.737, thumb_rota_joint1: 0.001, thumb_rota_joint2: 0.219}
    close: {thumb_bend_joint: 1.832, thumb_rota_joint1: -0.123, thumb_rota_joint2: 0.316, index_joint1: 1.189, index_joint2: 1.174, mid_joint1: 1.373, mid_joint2: 1.919, ring_joint1: 1.519, ring_joint2: 1.372, pinky_joint1: 1.364, pinky_joint2: 1.919}
  009_gelatin_box:
    yaw: 1.476
    palm_offset: [-0.117, 0.047, -0.013]
    open: {thumb_bend_joint: 1.277, thumb_rota_joint1: -0.165, thumb_rota_joint2: 0.0}
    close: {thumb_bend_joint: 1.4, thumb_rota_joint1: 1.178, thumb_rota_joint2: 1.065, index_joint1: 1.264, index_joint2: 1.447, mid_joint1: 0.45, mid_joint2: 1.026, ring_joint1: 1.752, ring_joint2: 0.75, pinky_joint1: 0.998, pinky_joint2: 1.174}
  010_potted_meat_can:
    yaw: 1.902
    palm_offset: [-0.079, 0.014, -0.002]
    open: {thumb_bend_joint: 1.089, thumb_rota_joint1: -0.518, thumb_rota_joint2: 0.0}
    close: {thumb_bend_joint: 1.399, thumb_rota_joint1: 0.503, thumb_rota_joint2: 0.268, index_joint1: 1.5, index_joint2: 1.173, mid_joint1: 1.471, mid_joint2: 1.007, ring_joint1: 1.657, ring_joint2: 0.892, pinky_joint1: 0.968, pinky_joint2: 0.961}
  008_pudding_box:
    yaw: 0.829
    palm_offset: [-0.087, 0.031, 0.001]
    open: {thumb_bend_joint: 1.172, thumb_rota_joint1: -0.626, thumb_rota_joint2: 0.049}
    close: {thumb_bend_joint: 1.832, thumb_rota_joint1: 0.704, thumb_rota_joint2: 1.471, index_joint1: 1.013, index_joint2: 1.919, mid_joint1: 0.0, mid_joint2: 1.759, ring_joint1: 0.79, ring_joint2: 1.919, pinky_joint1: 1.003, pinky_joint2: 1.919}
  007_tuna_fish_can:
    yaw: 3.243
    palm_offset: [-0.095, 0.037, 0.007]
    open: {thumb_bend_joint: 1.025, thumb_rota_joint1: -0.375, thumb_rota_joint2: 0.863}
    close: {thumb_bend_joint: 1.113, thumb_rota_joint1: 1.745, thumb_rota_joint2: 0.644, index_joint1: 0.984, index_joint2: 1.483, mid_joint1: 0.75, mid_joint2: 1.462, ring_joint1: 1.045, ring_joint2: 1.529, pinky_joint1: 1.108, pinky_joint2: 0.731}
