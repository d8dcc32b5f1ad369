#!/usr/bin/env bash
# Runs every benchmark program built in BIN_DIR (bench_*), one after another, so each
# prints its side-by-side numbers and ratios against the peers on the same input.
set -uo pipefail
BIN=${1:?usage: bench.sh BIN_DIR}
status=0
found=0
for b in "$BIN"/bench_*; do
  [ -x "$b" ] || continue
  found=1
  echo "=== $(basename "$b") ==="
  "$b" || status=1
  echo
done
[ "$found" = 1 ] || { echo "bench.sh: no bench_* programs in $BIN" >&2; exit 1; }
exit $status
