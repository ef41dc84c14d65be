# reward=dapg: the paper's "Retargeting, followed by demonstration-guided RL" baseline (runners/dapg.py).
#   r = r_task (the task yaml's sparse `task_terms`, as reward=task) + energy
#   loss = PPO + λ0·λ1^k · E_demo[-log π(a_demo | s_demo)] at PPO iteration k (DAPG; docs/reference.md §3)
# Demos: the human sequences retargeted to the robot (runners/retarget.py -> retargeted.mcap, found or
# built from the same stage-1 groups; IK settings conf/retarget_ik/default.yaml, as `python -m
# trackrl.retarget`), as (obs, action) pairs in the env's layouts. `algorithm` selects runners.dapg:DAPGPPO
# (merged over agent.algorithm by runners/stage3.py).
defaults:
  - /retarget_ik@algorithm.demos.ik: default
  - _self_
method: dapg
scale: 0.1          # every term x this before PPO: as reward=task (the sparse task terms; dapg_dense: as dense)
task_terms: ${task.task_terms}
terms:
  energy_arm: {func: "envs.rewards:joint_speed_l1", weight: -0.003, params: {part: arm}}
  energy_hand: {func: "envs.rewards:joint_speed_l1", weight: -0.0003, params: {part: hand}}
algorithm:
  class_name: runners.dapg:DAPGPPO
  lambda0: 1.0           # mjrl default (hand_dapg: 1e-2)
  lambda1: 0.95
  bc_batch_size: 4096    # demo pairs per PPO minibatch
  warmstart_epochs: 0    # > 0: behaviour-cloning warm start before RL (epochs over the demos)
  warmstart_lr: 1.0e-3
  max_error_mm: 50.0     # drop retargeted sequences whose mean fingertip error is larger
  demos:
    artifact: null       # a retargeted.mcap path wins over the lookup below
    source: ${source}
    preprocess: ${preprocess}
    artifacts_dir: ${artifacts_dir}
