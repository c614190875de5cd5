#!/bin/bash
# taplab workers as a Slurm job array (docs/DEPLOY.md): each array element is one worker that
# runs queued tasks from the shared PostgreSQL store, one at a time, on the CPUs Slurm gives it,
# and exits when the queue has nothing left for it (--exit-when-idle).
#
#   sbatch --array=0-15 docker/slurm-workers.sbatch            # 16 workers
#   sbatch --array=0-15%4 docker/slurm-workers.sbatch          # at most 4 at once
#
# Before submitting:
#   - TAPLAB_STORE in the environment (sbatch passes it on) or in ~/.config/taplab/store, e.g.
#       postgresql://taplab@db.lab.example:5432/taplab?sslmode=verify-full
#     Put the password in ~/.pgpass (mode 0600; libpq reads it), never in the URL: a command
#     line is visible to every user of the node (ps, /proc).
#   - which taplab: TAPLAB_BUNDLE=/shared/taplab for a bundle made on a Debian 12 machine with
#     `bash scripts/bundle.sh /shared/taplab` (its bin/taplab with its lib/ on LD_LIBRARY_PATH:
#     for nodes that are not Debian 12; they need glibc 2.36 or newer), else taplab on PATH.
#
#SBATCH --job-name=taplab-worker
#SBATCH --array=0-7
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=4
#SBATCH --mem-per-cpu=1G
#SBATCH --time=12:00:00
#SBATCH --output=taplab-worker-%A_%a.out
# SIGTERM to the worker 10 minutes before the time limit: it finishes the tap it is in,
# checkpoints it and hands the task back, and another worker resumes it. (B: sends it to the
# batch step, which is the worker itself: see the exec below.)
#SBATCH --signal=B:TERM@600
set -euo pipefail

if [ -z "${TAPLAB_STORE:-}" ] && [ -r "$HOME/.config/taplab/store" ]; then
  TAPLAB_STORE="$(head -n 1 "$HOME/.config/taplab/store")"
fi
: "${TAPLAB_STORE:?set TAPLAB_STORE (postgresql://...) or write it in ~/.config/taplab/store}"
case "$TAPLAB_STORE" in
  postgresql://* | postgres://*) ;;
  *) echo "slurm-workers: TAPLAB_STORE must be a postgresql:// URL (a SQLite file cannot be shared by hosts)" >&2; exit 2 ;;
esac

bin=taplab
if [ -n "${TAPLAB_BUNDLE:-}" ]; then
  bin="$TAPLAB_BUNDLE/bin/taplab"
  export LD_LIBRARY_PATH="$TAPLAB_BUNDLE/lib"
fi

echo "taplab worker: array job ${SLURM_ARRAY_JOB_ID:-?} element ${SLURM_ARRAY_TASK_ID:-?} on $(hostname), ${SLURM_CPUS_PER_TASK:-1} CPU(s)"
exec "$bin" worker --store "$TAPLAB_STORE" --workers 1 --threads "${SLURM_CPUS_PER_TASK:-1}" --exit-when-idle
