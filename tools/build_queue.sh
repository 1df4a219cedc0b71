#!/bin/bash
# The project's set-build queue on its 2-core machine, in the order the issues need the sets
# (docs/policy-sets.md). Every step is resumable: after an interruption rerun this script and it
# skips what is built and resumes the rest from the checkpoints in runs/ where they survive (a fresh
# checkout has none: a job started again starts over; the policies of finished jobs are committed).
#     nohup tools/build_queue.sh > runs/build_queue.log 2>&1 &
set -u
cd "$(dirname "$0")/.." || exit 1
mkdir -p runs
# The walks (walk, walk_slow, walk_fast) of the motion set first, so that notebook 05's motion model
# can be probed on five seeds of its neighbouring clusters before the rest is built; the set is the
# same whatever the order.
# The motion set's figures are made once, by the run of this queue that finishes the set; they are
# committed, and their caches (runs/) are not, so a queue started on a fresh checkout after that skips them.
done_before=$(pdlib set status motions --json | python -c "import json, sys; print(all(r['state'] == 'done' for r in json.load(sys.stdin)))")
WALKS="jump-A-s1"
for i in 2 3 4; do WALKS="$WALKS walk-A-s$i walk_slow-A-s$i walk_fast-A-s$i"; done
for s in walk_morph walk_fast_ft walk_terrain walk_fast_from_set motions; do
  echo "$(date -u +%FT%TZ) building $s"
  if [ "$s" = motions ]; then
    # shellcheck disable=SC2086
    pdlib set build motions --workers 2 --no-progress --only $WALKS > runs/motions_walks_build.log 2>&1 ||
      { echo "motions (walks) failed: see runs/motions_walks_build.log"; exit 1; }
  fi
  pdlib set build "$s" --workers 2 --no-progress > "runs/${s}_build.log" 2>&1 || { echo "$s failed: see runs/${s}_build.log"; exit 1; }
done
# The motion set built: its figures (3, 5, 13-16, 22-23; from their caches after the first run)
# while one builder of the ablation takes the other core; then a second builder on the freed core
# (two builders of one set share its jobs and its manifest). Arm (a), from scratch, first: issue
# 18's gain target needs it alone (arm (b) is reported beside it); then the rest of the set.
# The motion set's builder started before the gait was recorded: add it (its own seeded rollouts again).
python tools/set_gait.py motions --no-progress || { echo "tools/set_gait.py motions failed"; exit 1; }
ARM_A=""
for i in 0 1 2; do for m in walk walk_fast punch kick; do ARM_A="$ARM_A scratch-$m-A-s$i"; done; done
ablation() {  # ablation LOG [--only JOB...]: one builder on one core
  local log=$1; shift
  pdlib set build motions_ablation --workers 1 --threads 1 --no-progress "$@" >> "$log" 2>&1
}
echo "$(date -u +%FT%TZ) building motions_ablation arm (a) (1 of 2 builders) and the motion set's figures"
# shellcheck disable=SC2086
{ ablation runs/motions_ablation_build.log --only $ARM_A && ablation runs/motions_ablation_build.log; } &
abl=$!
if [ "$done_before" = True ]; then
  echo "$(date -u +%FT%TZ) the motion set was built before this queue started: its figures are committed, not remade"
else
  TQDM_MININTERVAL=60 OMP_NUM_THREADS=1 pdlib reproduce --only fig03 fig05 fig13_16 fig22_23 > runs/reproduce_motions.log 2>&1 ||
    echo "reproduce fig03 fig05 fig13_16 fig22_23 failed: see runs/reproduce_motions.log"
  echo "$(date -u +%FT%TZ) figures done"
fi
echo "$(date -u +%FT%TZ) building motions_ablation (2 of 2 builders)"
# shellcheck disable=SC2086
{ ablation runs/motions_ablation_build2.log --only $ARM_A && ablation runs/motions_ablation_build2.log; } ||
  echo "motions_ablation (builder 2) failed: see runs/motions_ablation_build2.log"
wait "$abl" || { echo "motions_ablation failed: see runs/motions_ablation_build.log"; exit 1; }
# notebook 01's fourth arm: a CNP pull that acts within one job (docs/training-notes.md, session 18)
echo "$(date -u +%FT%TZ) building motions_pull"
pdlib set build motions_pull --workers 2 --no-progress > runs/motions_pull_build.log 2>&1 ||
  { echo "motions_pull failed: see runs/motions_pull_build.log"; exit 1; }
echo "$(date -u +%FT%TZ) queue done"
