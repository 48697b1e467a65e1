#!/bin/bash
# One submission of a slosh job, written by the gateway's Slurm launcher (gateway/slurm.py)
# with Python's string.Template ($name placeholders) and sent with `sbatch --parsable`.
# Edit a copy and point SLOSH_GATEWAY_SLURM_TEMPLATE at it for a site's needs (modules,
# constraints, a QOS); keep the `exec` so Slurm's signals reach the run directly.
#
# Signals: B:USR1 at $grace s before the time limit makes the run checkpoint and exit
# `paused`; the gateway then resubmits it from that checkpoint (a new Slurm job). A pause
# from the API is `scancel --batch --signal=USR1`, a cancel `scancel --batch --signal=INT`
# (then `scancel` if it does not end).
#SBATCH --job-name=$name
#SBATCH --ntasks=$ranks
#SBATCH --cpus-per-task=$threads
#SBATCH --chdir=$out
#SBATCH --output=$out/job.log
#SBATCH --open-mode=append
#SBATCH --signal=B:USR1@$grace
$sbatch_lines
set -euo pipefail
export NUMBA_NUM_THREADS=$threads OMP_NUM_THREADS=1 RERUN_ANALYTICS=0
echo "slurm job $${SLURM_JOB_ID} on $${SLURM_JOB_NODELIST}: $command"
# the ranks: mpiexec (MPICH's hydra, from the job's Python environment) inside the allocation;
# hydra starts them through Slurm on the allocated nodes
exec $command
