#!/bin/bash
# The project's set-build queue on its 2-core machine, in the order the issues need the sets
# (docs/policy-sets.md). Every step is resumable: after an interruption rerun this script and it
# skips what is built and resumes the rest from checkpoints.
#     nohup tools/build_queue.sh > runs/build_queue.log 2>&1 &
set -u
cd "$(dirname "$0")/.." || exit 1
mkdir -p runs
# The walks (walk, walk_slow, walk_fast) of the motion set first, so that notebook 05's motion model
# can be probed on five seeds of its neighbouring clusters before the rest is built; the set is the
# same whatever the order.
WALKS="jump-A-s1"
for i in 2 3 4; do WALKS="$WALKS walk-A-s$i walk_slow-A-s$i walk_fast-A-s$i"; done
for s in walk_morph walk_fast_ft walk_terrain walk_fast_from_set motions motions_ablation; do
  echo "$(date -u +%FT%TZ) building $s"
  if [ "$s" = motions ]; then
    # shellcheck disable=SC2086
    pdlib set build motions --workers 2 --no-progress --only $WALKS > runs/motions_walks_build.log 2>&1 ||
      { echo "motions (walks) failed: see runs/motions_walks_build.log"; exit 1; }
  fi
  pdlib set build "$s" --workers 2 --no-progress > "runs/${s}_build.log" 2>&1 || { echo "$s failed: see runs/${s}_build.log"; exit 1; }
done
echo "$(date -u +%FT%TZ) queue done"
