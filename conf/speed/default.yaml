# Stage-3 speed options (runners/stage3.py applies them; benchmarks/e2e_speed.py measures each one
# against the others on one card, see benchmarks/RESULTS.md). None changes what is learned, except
# share_pointnet (a different critic, marked below).
per_step_checks: false   # true: the NaN checks (actions, observations, rewards), the env-step timer, the
                         # episode bookkeeping and Π_h's label check synchronise host and GPU every control
                         # step (the behaviour before issue 13); false: flags stay on the GPU, read once per rollout
pi_h_graph: false        # capture Π_h's incremental decode step in one CUDA graph (CUDA only; eager on CPU)
pi_h_prefetch: false     # start Π_h's prediction on a side CUDA stream at the start of env.step, overlapping the
                         # physics (in training the critic's observation has already computed it: envs/commands.py)
# The PPO update (runners/speed.py; all off: each is measured by benchmarks/e2e_speed.py first):
fused_adam: false        # the optimiser with fused=True: one kernel per step for all parameters (CUDA; CPU on
                         # recent torch); the same update up to float rounding
compile: null            # torch.compile mode of actor and critic (default | max-autotune-no-cudagraphs), static
                         # shapes; refused with one line where torch.compile cannot build kernels, and with
                         # the bf16 update (scale=gpu) unless pool_first (inductor: NaN PointNet gradients)
pool_first: false        # PointNet: the last point layer's activation after the max-pool (non-decreasing
                         # activations: the same forward, on O*F values instead of O*P*F)
share_pointnet: false    # the critic uses the actor's PointNet, one pass per minibatch: a DIFFERENT model (the
                         # value loss trains the actor's encoder), for speed measurements or a learning study
