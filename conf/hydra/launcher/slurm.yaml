# @package hydra.launcher
# Slurm through Hydra's submitit launcher: every job of a sweep becomes one Slurm array task.
#
#   pip install 'trackrl[cluster]'               # hydra-submitit-launcher + submitit (`make install` has them)
#   python -m trackrl.run -m +experiment=paper_baselines scale=gpu hydra/launcher=slurm \
#       hydra.launcher.partition=<yours> hydra.launcher.account=<yours>
#   python -m trackrl.report outputs/multirun/paper_baselines/<stamp>   # works while jobs still run
#
# Without the plugin, `hydra/launcher=slurm` fails to compose ("Could not find
# 'hydra/launcher/submitit_slurm'"): this file only sets values on top of the plugin's own
# `submitit_slurm` config (its SlurmQueueConf). One run = one GPU (scale=gpu: 16k worlds, device=cuda).
#
# Preemption and time limits (trackrl_core/preempt.py, runners/resume.py): on submitit's checkpoint signal
# (SIGUSR2, `signal_delay_s` before the time limit, or on preemption where Slurm's
# PreemptParameters=send_user_signal) a run finishes its iteration, writes a checkpoint and submitit
# requeues the job; on SIGTERM (preemption, scancel) it checkpoints and exits with status 143. A
# requeued job runs in the same folder with the same config and continues (resume: auto); a run that
# had finished is not trained again. A sweep whose jobs ended without a requeue continues with the
# same command plus `hydra.sweep.dir=<its folder>`: finished runs are skipped, stopped ones resume.
defaults:
  - submitit_slurm

submitit_folder: ${hydra.sweep.dir}/.submitit/%j   # submitit's pickles and Slurm logs
name: trackrl-${hydra.job.name}
timeout_min: 120          # per run; scale=gpu runs take ~10 min of PPO on an H100 (+ first-build compile)
nodes: 1
tasks_per_node: 1
gpus_per_node: 1
cpus_per_task: 8
mem_gb: 64
partition: null           # set for your cluster
account: null
qos: null
constraint: null
signal_delay_s: 120       # submitit's checkpoint signal (SIGUSR2) this long before the time limit: > one PPO iteration
max_num_timeout: 2        # requeue a timed-out job at most this often (preemptions do not count)
array_parallelism: 64     # at most this many runs at once
setup:                    # shell lines run before each job, e.g. modules and the venv
  - export OMP_NUM_THREADS=1
additional_parameters: {}
