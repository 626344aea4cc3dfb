#!/usr/bin/env bash
# One GPU increment of a resumable training run, on the device machine (run from the repo root there):
#   bash train/device/increment.sh MINUTES PRESET [extra `mjnav train` options...]
# carry [".gpu"] (site.tar.xz from make_site.sh, and the previous increment's pack in .gpu/state/).
# It resumes the run from /tmp/runs/PRESET (warm machine) or from .gpu/state/PRESET.tar.gz (fresh
# machine), trains for MINUTES (stopping with a checkpoint), and packs the run (settings, curve,
# latest and best checkpoint) into $OUT/PRESET.tar.gz, split in 15 MiB parts, for the next increment.
set -uo pipefail
MIN=$1; PRESET=$2; shift 2
tar xJf .gpu/site.tar.xz -C /tmp || { echo "no .gpu/site.tar.xz: run train/device/make_site.sh"; exit 3; }
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 MUJOCO_GL=egl
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
RUN=/tmp/runs/$PRESET
if [ ! -d "$RUN/checkpoints" ] && ls .gpu/state/$PRESET.tar.gz* >/dev/null 2>&1; then
  mkdir -p /tmp/runs && cat .gpu/state/$PRESET.tar.gz* | tar xzf - -C /tmp/runs && echo "unpacked the carried run"
fi
RESUME=; [ -n "$(ls "$RUN/checkpoints" 2>/dev/null)" ] && RESUME=--resume
# The time limit counts from the first update; leave room for start-up and packing.
timeout $((${MIN%.*} * 60 + 180)) python3 -m mjnav train --preset "$PRESET" --out "$RUN" \
  --checkpoint-every 5 --max-minutes "$MIN" $RESUME "$@"
echo "train rc $?"
rm -f /tmp/$PRESET.tar.gz
python3 -m mjnav pack-run "$RUN" -o /tmp/$PRESET.tar.gz && split -b 15M -d /tmp/$PRESET.tar.gz "$OUT/$PRESET.tar.gz.part"
cp "$RUN/progress.jsonl" "$OUT/$PRESET.progress.jsonl" 2>/dev/null
ls -la "$OUT"
# Here, after the call: replace .gpu/state/ with the returned parts, e.g.
#   rm -f .gpu/state/*; cp FILES_AT/PRESET.tar.gz.part* .gpu/state/
