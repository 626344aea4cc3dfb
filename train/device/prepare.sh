#!/usr/bin/env bash
# Here, before a device call: build everything an increment carries, in one step, from the repository
# root of a fresh session (where .gpu/ is empty) or of a warm one:
#   bash train/device/prepare.sh [INIT]     INIT: a run folder to start from (default below)
# - .gpu/site.tar.xz: the packages the device lacks (train/device/make_site.sh), built once;
# - .gpu/src: the committed snapshot of mjnav/ at HEAD, rebuilt every time, so the call runs what is
#   committed (a half-edited working tree never travels);
# - .gpu/init/NAME: INIT copied in (by default the shipped policy's training run, with its critic,
#   ../shared/policies/known-1081-12M), for `increment.sh ... --init-from .gpu/init/NAME`.
# .gpu/state and .gpu/cache are what collect.sh keeps from earlier calls of this session.
# It prints the device call to make.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)
# INIT is read where the caller stands; the default lies beside the repository.
INIT=$(realpath -m "${1:-$ROOT/../shared/policies/known-1081-12M}")
cd "$ROOT"
if [ ! -f "$INIT/params.msgpack" ] || [ ! -f "$INIT/network.json" ]; then
  echo "prepare: $INIT: not a run folder with params.msgpack and network.json" >&2
  exit 2
fi
[ -f .gpu/site.tar.xz ] || bash train/device/make_site.sh
rm -rf .gpu/src && mkdir -p .gpu/src && git archive HEAD mjnav | tar -x -C .gpu/src
NAME=$(basename "$INIT")
# Only INIT in .gpu/init: a call carries 64 MiB at most, and each policy is 13 MB. Copied aside
# first, as INIT may itself be a folder of .gpu/init.
TMP=$(mktemp -d) && cp -r "$INIT" "$TMP/$NAME"
rm -rf .gpu/init && mkdir -p .gpu/init .gpu/cache && mv "$TMP/$NAME" ".gpu/init/$NAME" && rmdir "$TMP"
PATHS=(.gpu/site.tar.xz .gpu/src .gpu/cache)
if [ -f .gpu/state/run.tar.gz ]; then
  # A carried state continues its run and the call ignores --init-from: the init is left behind,
  # as the two together (13 MB of weights each, plus the tracked tree) overran the 64 MiB.
  PATHS+=(.gpu/state)
  CALL="increment.sh 4 known"
  echo "prepare: .gpu/state is carried: the call continues that run (.gpu/init stays here)"
else
  PATHS+=(.gpu/init)
  CALL="increment.sh 4 known --init-from .gpu/init/$NAME"
fi
CARRY=$(printf '"%s", ' "${PATHS[@]}") && CARRY=${CARRY%, }
# The call carries the tracked files of the working tree as well as the named paths.
TREE=$(git ls-files -z | du --files0-from=- -cb 2>/dev/null | tail -1 | cut -f1)
MIB=$(( ($(du -cb "${PATHS[@]}" | tail -1 | cut -f1) + ${TREE:-0}) / 1048576 ))
echo "prepare: .gpu/src at $(git rev-parse --short HEAD), .gpu/init/$NAME; $MIB MiB to carry with the tracked files"
if [ "$MIB" -gt 64 ]; then
  echo "prepare: over the 64 MiB a call carries: remove compile caches of other cards from .gpu/cache" >&2
  exit 2
fi
echo "device call: run(command=\"INCREMENT_TIMEOUT=560 bash train/device/$CALL\","
echo "                 carry=[$CARRY], timeout_s=600)"
echo "after it:    bash train/device/collect.sh FILES_AT"
