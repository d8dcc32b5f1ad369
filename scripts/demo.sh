#!/usr/bin/env bash
# The main job on data the project makes itself: sample a knotted torus and report on it.
set -euo pipefail
TESSERA=${1:?usage: demo.sh TESSERA_BIN OUT_DIR}
OUT=${2:?usage: demo.sh TESSERA_BIN OUT_DIR}
mkdir -p "$OUT"
"$TESSERA" sample knotted-torus -n 20000 --seed 1 -o "$OUT/knotted_torus.ply" --truth "$OUT/knotted_torus_truth.ply"
"$TESSERA" stats "$OUT/knotted_torus_truth.ply"
echo
echo "demo outputs in $OUT:"
ls -1 "$OUT" | sed "s|^|  $OUT/|"
