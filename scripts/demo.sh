#!/usr/bin/env bash
# The main job on data the project makes itself: sample a knotted torus (a tube around a
# trefoil), reconstruct it with LDT, check its topology against the truth, render it.
set -euo pipefail
TESSERA=${1:?usage: demo.sh TESSERA_BIN OUT_DIR}
OUT=${2:?usage: demo.sh TESSERA_BIN OUT_DIR}
mkdir -p "$OUT"
"$TESSERA" sample knotted-torus -n 20000 --seed 1 -o "$OUT/knotted_torus.ply" --truth "$OUT/knotted_torus_truth.ply"
"$TESSERA" reconstruct "$OUT/knotted_torus.ply" -o "$OUT/knotted_torus_ldt.ply"
echo
"$TESSERA" stats "$OUT/knotted_torus_ldt.ply" --points "$OUT/knotted_torus.ply" --ref "$OUT/knotted_torus_truth.ply"
echo
"$TESSERA" render "$OUT/knotted_torus_ldt.ply" -o "$OUT/knotted_torus_ldt.png" --views 4 --quiet
"$TESSERA" view "$OUT/knotted_torus_ldt.ply" -o "$OUT/knotted_torus_ldt.html" --quiet
echo
echo "demo outputs in $OUT:"
for f in knotted_torus.ply knotted_torus_truth.ply knotted_torus_ldt.ply knotted_torus_ldt.png knotted_torus_ldt.html; do
  echo "  $OUT/$f"
done
