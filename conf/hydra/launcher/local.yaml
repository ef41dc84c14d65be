# @package hydra.launcher
# submitit's local executor through Hydra's submitit launcher: each job of a sweep is a process on
# this machine, run by submitit's job machinery as on Slurm (pickled job, checkpoint signal and
# requeue, logs in <sweep>/.submitit/<job>/). All jobs start at once: for trying the cluster path
# and for sweeps that fit this machine side by side (the basic launcher runs one job after another).
#
#   pip install 'trackrl[cluster]'
#   python -m trackrl.run -m +experiment=paper_baselines_smoke hydra/launcher=local
#   python -m trackrl.report outputs/multirun/paper_baselines_smoke/<stamp>    # works while jobs still run
#
# A job sent submitit's checkpoint signal (SIGUSR2; `kill -USR2 <pid>` tries it) writes a checkpoint
# after its current iteration and is requeued: it resumes in its folder (resume: auto, conf/run.yaml).
defaults:
  - submitit_local

submitit_folder: ${hydra.sweep.dir}/.submitit/%j   # submitit's pickles and each job's stdout/stderr
name: trackrl-${hydra.job.name}
timeout_min: 120          # per job; submitit's checkpoint signal comes 30 s before, then the job is requeued
gpus_per_node: 0          # GPUs each job sees: CUDA_VISIBLE_DEVICES=0..N-1, the same ones for every job (0: none)
tasks_per_node: 1
