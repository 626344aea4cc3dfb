#!/usr/bin/env bash
# One GPU increment of a resumable training run, on the device machine (run from the repo root there):
#   bash train/device/increment.sh MINUTES PRESET [--init-from DIR] [extra `mjnav train` options...]
# Every increment trains the adaptive world mix (issue 28 §3): INCREMENT_MIX=fixed trains the fixed
# one. For the known preset the adaptive batch is ADAPTIVE_WORLDS below: 248 instances of the
# 16-agent step, 3,968 agent slots, the fixed batch's size (its 3,968 agents in 512 instances would
# be 8,192 slots, half of them padding). A carried state of the other mix is refused by `train`.
# carry [".gpu"]: .gpu/site.tar.xz (train/device/make_site.sh), .gpu/state/ (the compact state the
# last increment returned: state.msgpack, opt.msgpack, run.tar.gz) and .gpu/cache/xla-<card>.tar.xz
# (that card's XLA compile cache). Here, after the call: bash train/device/collect.sh FILES_AT.
#
# The state is written straight into $OUT at every checkpoint (and the compile cache after the first
# update), so a command stopped at its time limit still returns the newest state: at most 4 files of
# 15 MiB. Training needs no GL: MUJOCO_GL is unset.
set -uo pipefail
MIN=${1:?minutes}; PRESET=${2:?preset}; shift 2
OUT=${OUT:?OUT is set by the device tool}
if [ ! -f .gpu/state/run.tar.gz ] && ! printf '%s\n' "$@" | grep -qx -- --init-from; then
  echo "increment: no carried state in .gpu/state/ and no --init-from DIR: nothing to start from"; exit 2
fi
tar xJf .gpu/site.tar.xz -C /tmp || { echo "increment: no .gpu/site.tar.xz: run train/device/make_site.sh here"; exit 3; }
# .gpu/src (git archive of a commit) keeps half-edited files of the working tree out of the run.
SRC=$PWD; [ -d .gpu/src/mjnav ] && SRC=$PWD/.gpu/src
export PYTHONPATH=/tmp/site:$SRC PYTHONUNBUFFERED=1 TF_CPP_MIN_LOG_LEVEL=3 TQDM_MININTERVAL=20 TQDM_NCOLS=100
unset MUJOCO_GL
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
CARD=$(nvidia-smi --query-gpu=name --format=csv,noheader | head -1 | tr 'A-Z' 'a-z' | sed -E 's/[^a-z0-9]+/-/g; s/^-+|-+$//g')
XLA=/tmp/xla-$CARD
if [ ! -d "$XLA" ] && [ -f ".gpu/cache/xla-$CARD.tar.xz" ]; then
  mkdir -p "$XLA" && tar xJf ".gpu/cache/xla-$CARD.tar.xz" -C "$XLA" && echo "increment: compile cache of $CARD: $(find "$XLA" -type f | wc -l) entries"
fi
# $OUT starts empty: the carried state goes there first, so it comes back even if nothing trains.
cp .gpu/state/state.msgpack .gpu/state/opt.msgpack .gpu/state/run.tar.gz "$OUT"/ 2>/dev/null
RUN=/tmp/runs/$PRESET
MIX=${INCREMENT_MIX:-adaptive}
ADAPTIVE_WORLDS="tube:2:16 room:5:16 four_rooms:12:24 hall:16:32 roblab:14:40 swap:16:24 intersection:8:16 intersection:16:32 bottleneck:4:16 bottleneck:8:16 constriction:8:16"
MIXOPT=(--set "world_mix=$MIX")
if [ "$MIX" = adaptive ] && [ "$PRESET" = known ] && ! printf '%s\n' "$@" | grep -qx -- --worlds; then
  MIXOPT+=(--worlds $ADAPTIVE_WORLDS)
fi
echo "increment: world mix $MIX"
# A new run (no carried state) adapts its learning rate to a KL of 0.01 per minibatch step: at the
# paper's fixed 3e-4 the known fine-tune diverged after 36 updates, at 1e-4 it learned nothing, with
# the adaptive rate it learned (docs/results.md). INCREMENT_DESIRED_KL=none keeps the fixed rate; a
# carried state continues with its own setting (a resume cannot change it).
KLOPT=()
if [ ! -f .gpu/state/run.tar.gz ] && ! printf '%s\n' "$@" | grep -q '^desired_kl='; then
  KLOPT=(--set "desired_kl=${INCREMENT_DESIRED_KL:-0.01}")
  echo "increment: ${KLOPT[1]} (a new run; INCREMENT_DESIRED_KL=none keeps the fixed rate)"
fi
# The time limit counts from the end of the first update; `timeout` leaves room for start-up.
timeout --signal=INT ${INCREMENT_TIMEOUT:-$(( ${MIN%.*} * 60 + 240 ))} python3 -m mjnav train --preset "$PRESET" --out "$RUN" \
  --state "$OUT" --compile-cache "$XLA" --checkpoint-every 10 --max-minutes "$MIN" --no-eval "${MIXOPT[@]}" "${KLOPT[@]}" "$@"
echo "increment: train rc $?"
# A run stopped before its first update packed no cache: keep what it compiled (init, reset) anyway.
if ! ls "$OUT"/xla-*.tar.xz >/dev/null 2>&1 && [ -d "$XLA" ]; then
  tar cJf "/tmp/xla-$CARD.tar.xz" -C "$XLA" . && [ "$(stat -c %s "/tmp/xla-$CARD.tar.xz")" -le 15728640 ] \
    && cp "/tmp/xla-$CARD.tar.xz" "$OUT"/ && echo "increment: compile cache packed by the script"
fi
ls -la "$OUT"
