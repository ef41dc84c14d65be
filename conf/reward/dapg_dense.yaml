# reward=dapg_dense: DAPG with the privileged dense reward (the supplement's "DAPG with dense reward").
defaults:
  - dapg
  - _self_
method: dapg_dense
task_terms: ${task.dense_terms}
scale: 0.01          # as reward=dense
