# Keys of the tasks with objects on the table (envs/tasks/base.py ObjectTask): grasp_lift, its clutter
# variant, lift_throw. A task yaml lists it first in its defaults; its own keys (`_self_`) win.
defaults:
  - _base
  - _self_

objects: [005_tomato_soup_can, 061_foam_brick, 009_gelatin_box, 010_potted_meat_can, 008_pudding_box, 007_tuna_fish_can]
collision: hull          # hull (convex hull of the YCB mesh) | box (its oriented bounding box)
hull_max_vertices: 64
yaw_range: [-3.14159, 3.14159]  # rad, object yaw at spawn
success_tolerance: 0.10  # m, COM-to-goal distance counted as "at the goal"
lift_height: 0.10        # m above the resting COM height: "lifted"
pregrasp:                # reset curriculum (envs/pregrasp.py): off in the paper's presets
  fraction: 0.0          # of episodes starting hand-open around the object (conf/grasp_check/<robot>.yaml)
  anneal_success: 0.5    # falls linearly to 0 as the success rate of home starts rises to this (null: fixed)
  ema: 0.05              # weight of each step's ended episodes in that success average
