#!/usr/bin/env bash
# Does a cheaper update learn as well per agent-step? Trains the paper's network and each lever of
# docs/benchmarks.md ("Cost of an update") at the same budget and seeds, then prints each run's
# windowed success per world against its agent-steps (docs/results.md, "Learning kept"):
#   bash train/compare_levers.sh [OUT_DIR] [TIMESTEPS]
# Each lever is a list of `mjnav train` options; a run already finished (params.msgpack) is skipped
# and one stopped midway resumes, so the script can be run again after an interruption.
set -uo pipefail
OUT=${1:-runs/levers}; STEPS=${2:-80000}
MJNAV=${MJNAV:-.venv/bin/mjnav}
SEEDS=${SEEDS:-"0 1"}; BEAMS=${BEAMS:-1081}; ONLY=${ONLY:-}  # ONLY="paper pool4": those levers
LEVERS=(
  "paper|"
  "pool4|--set lidar_pool=4"
  "epochs2|--set num_updates_per_batch=2"
)
mkdir -p "$OUT"
for seed in $SEEDS; do
  for lever in "${LEVERS[@]}"; do
    IFS='|' read -r NAME OPTS <<< "$lever"
    [ -n "$ONLY" ] && [[ " $ONLY " != *" $NAME "* ]] && continue
    RUN=$OUT/$NAME-s$seed
    [ -f "$RUN/params.msgpack" ] && continue
    RESUME=(); [ -f "$RUN/config.json" ] && RESUME=(--resume)
    echo "=== $NAME seed $seed ($(date -u +%H:%M:%S))"
    # shellcheck disable=SC2086  # OPTS is a list of options
    "$MJNAV" train --preset compare --worlds tube:2:32 room:5:16 --set num_beams="$BEAMS" \
      --set unroll_length=16 --set minibatch_size=576 $OPTS --timesteps "$STEPS" --seed "$seed" \
      --out "$RUN" --no-eval --checkpoint-every 10 --compile-cache "$OUT/xla" "${RESUME[@]}" \
      || echo "=== $NAME seed $seed failed (rc $?)"
  done
done
# The table of docs/results.md ("Learning kept"): success at every 20 k agent-steps, mean over seeds.
"${MJNAV%mjnav}python" "$(dirname "$0")/levers_table.py" "$OUT" --every 20000 --plot "$OUT/levers.png"
