#!/usr/bin/env bash
# The levers of docs/benchmarks.md ("Cost of an update") measured on the card, in one device call:
#   bash train/device/matrix.sh [BUDGET_S] [WORLDS]
# carry [".gpu/site.tar.xz", ".gpu/src", ".gpu/cache"] (train/device/make_site.sh, a git archive of HEAD's
# mjnav, and the card's compile cache if one came back before).
#
# Each variant is its own `mjnav bench-train` process with its own time limit (a variant that fails,
# runs out of memory or of time prints its error and the next one runs), in the order below (most
# informative first), until BUDGET_S (default 540) is spent. After each variant its result line is
# appended to $OUT/matrix.jsonl at once, and everything printed goes to $OUT/matrix.log, so a call
# stopped or taken back midway still returns what it measured. WORLDS defaults to the known preset's
# agent batch in one world (swap:16:248, 3968 agents): the learning half is the known preset's exactly,
# the rollout is one world's.
set -uo pipefail
BUDGET=${1:-540}; WORLDS=${2:-swap:16:248}
# Overridable to try the script on a CPU machine: PRESET=smoke PY=.venv/bin/python SITE=/dev/null.
PRESET=${PRESET:-known}; PY=${PY:-python3}; SITE=${SITE:-.gpu/site.tar.xz}
OUT=${OUT:?OUT is set by the device tool}
START=$(date +%s)
if [ "$SITE" != /dev/null ]; then
  tar xJf "$SITE" -C /tmp || { echo "matrix: no $SITE: run train/device/make_site.sh here"; exit 3; }
fi
SRC=$PWD; [ -d .gpu/src/mjnav ] && SRC=$PWD/.gpu/src
export PYTHONPATH=/tmp/site:$SRC PYTHONUNBUFFERED=1 TF_CPP_MIN_LOG_LEVEL=3 TQDM_MININTERVAL=20 TQDM_NCOLS=100
unset MUJOCO_GL
CARD=$(nvidia-smi --query-gpu=name --format=csv,noheader | head -1 | tr 'A-Z' 'a-z' | sed -E 's/[^a-z0-9]+/-/g; s/^-+|-+$//g')
XLA=/tmp/xla-$CARD
if [ -f ".gpu/cache/xla-$CARD.tar.xz" ]; then mkdir -p "$XLA" && tar xJf ".gpu/cache/xla-$CARD.tar.xz" -C "$XLA"; fi
export MJNAV_COMPILE_CACHE=$XLA
LOG=$OUT/matrix.log
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee -a "$LOG"

# name | per-variant limit (s) | bench-train options
VARIANTS=(
  "paper-f32|110|--split"
  "bf16|90|--compute-dtype bfloat16"
  "pool4|90|--set lidar_pool=4"
  "bf16-pool4|90|--compute-dtype bfloat16 --set lidar_pool=4 --split"
  "bf16-pool8|90|--compute-dtype bfloat16 --set lidar_pool=8"
  "epochs2|90|--set num_updates_per_batch=2"
  "mb15872|90|--set minibatch_size=15872"
  "bf16-pool4-mb15872|90|--compute-dtype bfloat16 --set lidar_pool=4 --set minibatch_size=15872"
)
for v in "${VARIANTS[@]}"; do
  IFS='|' read -r NAME LIMIT OPTS <<< "$v"
  LEFT=$(( BUDGET - ($(date +%s) - START) ))
  if [ "$LEFT" -lt 45 ]; then echo "matrix: ${LEFT} s left of ${BUDGET}: stopping before $NAME" | tee -a "$LOG"; break; fi
  [ "$LIMIT" -gt "$LEFT" ] && LIMIT=$LEFT
  echo "=== $NAME (limit ${LIMIT} s): bench-train --worlds $WORLDS --updates 5 $OPTS" | tee -a "$LOG"
  # shellcheck disable=SC2086  # OPTS is a list of options
  timeout --signal=INT --kill-after=15 "$LIMIT" "$PY" -m mjnav bench-train --preset "$PRESET" --worlds "$WORLDS" \
    --updates 5 $OPTS > "/tmp/matrix-$NAME.out" 2>&1
  RC=$?
  grep -v '^{' "/tmp/matrix-$NAME.out" | tee -a "$LOG" | tail -n 8
  LINE=$(grep '^{' "/tmp/matrix-$NAME.out" | tail -1)
  if [ -n "$LINE" ]; then
    "$PY" -c 'import json, sys; r = json.loads(sys.argv[1]); r["variant"] = sys.argv[2]; print(json.dumps(r))' \
      "$LINE" "$NAME" >> "$OUT/matrix.jsonl"
    echo "matrix: $NAME done (rc $RC)" | tee -a "$LOG"
  else
    echo "{\"variant\": \"$NAME\", \"failed\": true, \"rc\": $RC}" >> "$OUT/matrix.jsonl"
    echo "matrix: $NAME gave no result (rc $RC; 124 = its time limit)" | tee -a "$LOG"
  fi
done
# The compile cache of whatever compiled, for the next call on this card.
if [ -d "$XLA" ]; then
  tar cJf "/tmp/xla-$CARD.tar.xz" -C "$XLA" . && [ "$(stat -c %s "/tmp/xla-$CARD.tar.xz")" -le 15728640 ] \
    && cp "/tmp/xla-$CARD.tar.xz" "$OUT"/ && echo "matrix: compile cache packed" | tee -a "$LOG"
fi
"$PY" - "$OUT/matrix.jsonl" <<'EOF' | tee -a "$LOG"
import json, sys
print(f"{'variant':18s} {'agent-steps/s':>14s} {'s/update':>9s} {'compile s':>9s}")
for line in open(sys.argv[1]):
    r = json.loads(line)
    if r.get("failed"):
        print(f"{r['variant']:18s} {'failed rc ' + str(r['rc']):>14s}")
    else:
        print(f"{r['variant']:18s} {r['agent_steps_per_s']:14,.0f} {r['time_s']:9.3f} {r['compile_s']:9.1f}")
EOF
