# reward=dense_reach: the dense preset plus a per-step approach term, 1 - tanh(d / sigma) of the
# rewarded fingertips' mean distance to the target (envs/rewards.py:reach, Isaac Lab dexsuite's form).
# Not a paper preset: the IsaacGymEnvs dense reward pays only new records of the approach, and on
# the CPU learning check the hand then drifts off the object; at weight 20 this term holds it there
# (benchmarks/RESULTS.md, issue 22).
defaults:
  - dense
  - _self_
method: dense_reach
terms:
  reach: {func: "envs.rewards:reach", weight: 20.0, params: {sigma: 0.1}}
