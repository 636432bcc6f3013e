# SLURM sweeps through Hydra's submitit launcher (pip install -e .[slurm]):
#   python train.py -m hydra/launcher=slurm experiment=tau_wrist,tau_front,tau_dual
defaults:
  - submitit_slurm

timeout_min: 1440
nodes: 1
tasks_per_node: 1
gpus_per_node: 1
cpus_per_task: 16
mem_gb: 120
partition: null
array_parallelism: 8
setup: []
