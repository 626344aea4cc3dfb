#!/usr/bin/env bash
# Here, after an increment: move what it returned (FILES_AT, the reply's files_at) into .gpu/ for the
# next call: the state into .gpu/state/ (the previous one kept as .gpu/state.prev/), the compile
# cache into .gpu/cache/. A returned state whose files do not match their digests is not taken.
#   bash train/device/collect.sh FILES_AT
set -euo pipefail
SRC=${1:?FILES_AT folder of the reply}
cd "$(dirname "$0")/../.."
PY=${PY:-.venv/bin/python}
if [ -f "$SRC/run.tar.gz" ]; then
  $PY -c "import sys, json; from mjnav.learn.increment import read_compact_meta as r; m = r(sys.argv[1]); print('state of update', m['update'], 'at', f\"{m['agent_steps']:,}\", 'agent-steps, card', m['card'])" "$SRC"
  rm -rf .gpu/state.prev; [ -d .gpu/state ] && mv .gpu/state .gpu/state.prev
  mkdir -p .gpu/state && cp "$SRC"/state.msgpack "$SRC"/opt.msgpack "$SRC"/run.tar.gz .gpu/state/
fi
mkdir -p .gpu/cache
for f in "$SRC"/xla-*.tar.xz; do [ -f "$f" ] && cp "$f" .gpu/cache/ && echo "compile cache $(basename "$f")"; done
ls -la .gpu/state .gpu/cache
