# A small Π_h for CPU tests and the demo (same code paths as `paper`).
defaults:
  - paper
  - _self_
model:
  context: 8
  layers: 2
  heads: 2
  hidden: 64
  mlp_ratio: 2
  pointnet: [32, 64]
train:
  epochs: 20             # x 5 the clips with the lead-ins (paper.yaml train.lead_in): 2440 steps
  checkpoint_every: 5
  batch_size: 32
  window: 32             # >= receptive field 2*(8-1)+1 = 15
  lr: 1.0e-3
  warmup_steps: 50
eval:
  stride: 4
  guidance: {hold_steps: 100}
