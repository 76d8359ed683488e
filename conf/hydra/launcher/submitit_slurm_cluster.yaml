# @package hydra.launcher
# A Slurm cluster (documented, not testable here): pip install "torchrl_ere[launchers]", then
#   python -m torchrl_ere.train -m hydra/launcher=submitit_slurm_cluster \
#       hydra.launcher.partition=<yours> revision.k=1,3,5 seed=0,1,2,3,4
# Sized for one experiment=paper run per job: its workers=null follows the job's 9 CPUs (its CPU
# affinity, not the node's cores): 4 env workers x 32 games (128 in all) on 2 physics threads, plus the training process.
# Pre-emption and time limits: Slurm signals the job (SIGUSR2, signal_delay_s before the limit; at a
# pre-emption where the cluster sets preempt_send_user_signal); the run checkpoints at the end of the
# iteration under way and submitit requeues the job, which resumes from that checkpoint by itself, up to
# max_num_timeout times for time limits (pre-emptions: always).
defaults:
  - submitit_slurm

timeout_min: 2880
nodes: 1
tasks_per_node: 1
cpus_per_task: 9
gpus_per_node: 0
mem_gb: 16
partition: null
array_parallelism: 64
max_num_timeout: 3
setup:
  - export MUJOCO_GL=egl
