# Stage-3 speed options (runners/stage3.py applies them; benchmarks/e2e_speed.py measures each one
# against the others on one card, see benchmarks/RESULTS.md). None changes what is learned, except
# share_pointnet (a different critic, marked below). `auto`: on where the device is CUDA, off on the CPU.
per_step_checks: false   # true: the NaN checks (actions, observations, rewards), the env-step timer, the
                         # episode bookkeeping and Π_h's label check synchronise host and GPU every control
                         # step (the behaviour before issue 13); false: flags stay on the GPU, read once per rollout
# Π_h's decode step (envs/commands.py runs it once per control step):
pi_h_decoder: fused      # fused: predictor.FusedDecoder (masks once per step, masked resets, compile/graph-ready);
                         # ring: predictor.IncrementalPredictor (the decoder before issue 31); the same function
pi_h_graph: auto         # capture the decode step in one CUDA graph (auto | true: on CUDA; eager on CPU) | false
pi_h_attention: sdpa     # (fused) sdpa: scaled_dot_product_attention over the cached keys | reduce: a product-sum
                         # written for torch.compile to fuse (benchmarks/predictor_latency.py compares them)
pi_h_compile: null       # (fused) torch.compile mode of its pieces (default | max-autotune-no-cudagraphs), static shapes
pi_h_prefetch: false     # start Π_h's prediction on a side CUDA stream at the start of env.step, overlapping the
                         # physics (in training the critic's observation has already computed it: envs/commands.py)
# The PPO update (runners/speed.py; each keeps the losses, tests/test_update_speed.py):
fused_adam: auto         # the optimiser with fused=True: one kernel per step for all parameters (CUDA; CPU on
                         # recent torch); the same update up to float rounding
compile: auto            # torch.compile mode of actor and critic (auto = default on CUDA | default |
                         # max-autotune-no-cudagraphs | null), static shapes; refused with one line where
                         # torch.compile cannot build kernels, and with the bf16 update (scale=gpu) unless
                         # pool_first (inductor: NaN PointNet gradients; auto then stays off)
pool_first: auto         # PointNet: the last point layer's activation after the max-pool (non-decreasing
                         # activations: the same forward, on O*F values instead of O*P*F; auto: off for others)
share_pointnet: false    # the critic uses the actor's PointNet, one pass per minibatch: a DIFFERENT model (the
                         # value loss trains the actor's encoder), for speed measurements or a learning study
