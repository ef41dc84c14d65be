# Scripted grasps of the grasp check (envs/grasp_check.py) for allegro, per grasp_lift object:
# object yaw at spawn (rad), palm offset (m) from the top centre of the object's bounding box,
# open and closed hand poses (joint -> rad; actuated joints only). Found by the search in
# envs/grasp_check.py (`python benchmarks/grasp_check.py --search N --robots allegro --objects <object>`:
# random search + Gaussian refinement on classic MuJoCo, scored on the worst of both mass/friction
# corners and the palm 5 mm off in x or y), rounded to 1 mrad / 1 mm, clipped to the joint ranges;
# checked on mujoco-warp by `python benchmarks/grasp_check.py` (benchmarks/RESULTS.md).
grasps:
  005_tomato_soup_can:
    yaw: 3.58
    palm_offset: [-0.078, 0.013, 0.025]
    open: {th_j0: 1.136, th_j1: -0.091, th_j2: 1.325, th_j3: 0.22}
    close: {th_j0: 1.396, th_j1: 0.394, th_j2: 1.433, th_j3: 1.562, ff_j1: 1.61, ff_j2: 1.521, ff_j3: 0.894, mf_j1: 0.739, mf_j2: 1.709, mf_j3: 0.682, rf_j1: 1.61, rf_j2: 1.471, rf_j3: -0.021}
  061_foam_brick:
    yaw: 0.201
    palm_offset: [-0.065, 0.021, 0.056]
    open: {th_j0: 0.602, th_j1: 0.151, th_j2: -0.091, th_j3: 0.981}
    close: {th_j0: 1.159, th_j1: 0.475, th_j2: 1.471, th_j3: 1.523, ff_j1: 0.678, ff_j2: 1.41, ff_j3: 0.212, mf_j1: 0.905, mf_j2: 1.709, mf_j3: 0.751, rf_j1: 0.628, rf_j2: 1.496, rf_j3: 0.819}
  009_gelatin_box:
    yaw: 2.346
    palm_offset: [-0.065, 0.071, -0.007]
    open: {th_j0: 0.406, th_j1: -0.105, th_j2: 0.22, th_j3: -0.039}
    close: {th_j0: 1.295, th_j1: 0.607, th_j2: 0.932, th_j3: 1.205, ff_j1: 1.074, ff_j2: 1.709, ff_j3: 0.045, mf_j1: 0.601, mf_j2: 1.709, mf_j3: 0.795, rf_j1: 1.475, rf_j2: 1.709, rf_j3: 0.0}
  010_potted_meat_can:
    yaw: 2.391
    palm_offset: [-0.085, 0.04, 0.047]
    open: {th_j0: 0.984, th_j1: 0.025, th_j2: 0.52, th_j3: 0.173}
    close: {th_j0: 1.396, th_j1: 0.466, th_j2: 0.68, th_j3: 1.719, ff_j1: 1.61, ff_j2: 1.151, ff_j3: 0.736, mf_j1: 1.61, mf_j2: 1.215, mf_j3: 0.042, rf_j1: 0.797, rf_j2: 0.982, rf_j3: 0.547}
  008_pudding_box:
    yaw: 2.23
    palm_offset: [-0.061, 0.029, -0.014]
    open: {th_j0: 0.268, th_j1: 0.303, th_j2: 0.49, th_j3: 0.538}
    close: {th_j0: 1.396, th_j1: 0.563, th_j2: 1.591, th_j3: -0.108, ff_j1: 0.962, ff_j2: 1.593, ff_j3: 1.244, mf_j1: 0.236, mf_j2: 1.212, mf_j3: 1.038, rf_j1: 0.912, rf_j2: 1.137, rf_j3: 1.618}
  007_tuna_fish_can:
    yaw: -0.28
    palm_offset: [-0.047, 0.021, 0.082]
    open: {th_j0: 0.968, th_j1: 0.473, th_j2: 0.358, th_j3: 0.249}
    close: {th_j0: 1.396, th_j1: 0.343, th_j2: 0.874, th_j3: 0.335, ff_j1: 0.787, ff_j2: 1.257, ff_j3: 1.242, mf_j1: 1.066, mf_j2: 0.636, mf_j3: 1.146, rf_j1: 1.61, rf_j2: 1.288, rf_j3: 1.195}
