"""Stage 3, learning: PPO (rsl-rl 5.5.1), the baselines and the stage-3 assembly that hands Π_h to the env.

Public API::

    from runners.train import train, RunResult       # train(cfg, run_dir) -> RunResult (python -m trackrl.run)
    runners.stage3: build_stage3, build_env           # the assembly: Π_h handed to TrackEnv, env, runner
    runners.models:PointNetMLPModel                   # rsl-rl model: PointNet(cloud) + MLP (conf/agent/ppo.yaml)
    runners.ppo:CappedLrPPO                           # rsl-rl PPO with the per-robot max learning rate
    runners.runner: TrackrlRunner, InstrumentedEnv    # OnPolicyRunner + curves/resume; env timing wrapper
    runners.resume: plan                              # resume=auto|true|false: continue, skip a finished run, or start
    runners.run_artifact                              # run.mcap schema (stage "run", version 1)
    runners.export: export_actor_onnx, run_onnx       # the actor as ONNX
"""
