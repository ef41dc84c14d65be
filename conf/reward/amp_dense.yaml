# reward=amp_dense: AMP with the privileged dense reward (the supplement's "AMP with dense reward").
defaults:
  - amp
  - _self_
method: amp_dense
task_terms: ${task.dense_terms}
scale: 0.01          # as reward=dense
