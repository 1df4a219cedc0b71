#!/bin/bash
# The project's set-build queue on its 2-core machine, in the order the issues need the sets
# (docs/policy-sets.md). Every step is resumable: after an interruption rerun this script and it
# skips what is built and resumes the rest from checkpoints.
#     nohup tools/build_queue.sh > runs/build_queue.log 2>&1 &
set -u
cd "$(dirname "$0")/.." || exit 1
mkdir -p runs
for s in walk_morph walk_fast_ft walk_terrain walk_fast_from_set motions motions_ablation; do
  echo "$(date -u +%FT%TZ) building $s"
  pdlib set build "$s" --workers 2 --no-progress > "runs/${s}_build.log" 2>&1 || { echo "$s failed: see runs/${s}_build.log"; exit 1; }
done
echo "$(date -u +%FT%TZ) queue done"
