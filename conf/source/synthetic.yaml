# Embedded default: a dataset generated in the raw DexYCB layout under <root>/<generator key>/,
# then read by the same reader as real data (data_pipeline/synthetic.py documents the layout).
name: synthetic
root: ${oc.env:TRACKRL_DATA,outputs/data}/synthetic
camera: master        # whose labels_%06d.npz to read: master | index into meta.yml serials | serial
fps: 30               # source frame rate (DexYCB records ~30 fps)
generator:
  seed: 0
  num_sequences: 200
  num_subjects: 10
  object_ids: null            # null: the 20 DexYCB objects in use (all ids 1-21 but 19)
  max_distractors: 3          # 0-3 other objects besides the target
  left_fraction: 0.1          # left-hand sequences (mirrored right-hand episodes)
  flipped_tag_fraction: 0.3   # calibrations whose AprilTag z points into the table
  gap_probability: 0.3        # a 1-3 frame hand gap inside the sequence
  long_gap_probability: 0.05  # an 8-12 frame gap (longer than preprocess.max_gap)
  noise_mm: [0.0, 1.5]        # per-sequence joint noise std range
  label_cameras: 1            # cameras that get labels_*.npz (master first)
