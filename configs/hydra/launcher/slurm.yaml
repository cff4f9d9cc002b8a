# SLURM through Hydra's submitit launcher (pip install -e ".[cluster]"): every job of a sweep becomes a SLURM
# job; run folders and resume work as locally. Adjust partition and resources to your cluster:
#   bishtorch evaluate experiment=paper_table2 hydra/launcher=slurm hydra.launcher.partition=gpu device=cuda
defaults:
  - submitit_slurm
timeout_min: 240
cpus_per_task: 8
gpus_per_node: 0
mem_gb: 32
nodes: 1
tasks_per_node: 1
partition: null
