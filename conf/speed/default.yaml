# Stage-3 speed options (runners/train.py applies them; benchmarks/e2e_speed.py measures each one
# against the others on one card, see benchmarks/RESULTS.md). None changes what is learned.
per_step_checks: false   # true: the NaN checks (actions, observations, rewards), the env-step timer, the
                         # episode bookkeeping and Π_h's label check synchronise host and GPU every control
                         # step (the behaviour before issue 13); false: flags stay on the GPU, read once per rollout
pi_h_graph: false        # capture Π_h's incremental decode step in one CUDA graph (CUDA only; eager on CPU)
pi_h_prefetch: false     # start Π_h's prediction on a side CUDA stream before env.step, overlapping the physics
