# Cleaning and resampling of each sequence (data_pipeline/hand_motion.py).
fps: 20               # control rate of the output; null keeps the source rate
max_gap: 5            # inner no-hand gaps up to this many source frames are linearly filled
long_gap: split       # longer gaps: split | skip (the sequence)
min_frames: 10        # clips shorter than this (source frames) are dropped
left_hand: mirror     # left-hand sequences: mirror (across the table's y = 0 plane) | skip
points_seed: 0        # seed of trackrl_core.objects.surface_points (100 points per object)
viz_sequences: 3      # clips drawn on /viz/scene
split:
  by: subject         # subject | sequence
  val_fraction: 0.1
  seed: 0
