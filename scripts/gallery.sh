#!/usr/bin/env bash
# Regenerates docs/gallery/ from shapes the project samples itself (make demo first).
set -euo pipefail
T=${1:-build/bin/tessera}
G=docs/gallery
W=$(mktemp -d)
trap 'rm -rf "$W"' EXIT
"$T" sample knotted-torus -n 20000 --seed 1 -o "$W/knot.ply" --quiet
"$T" reconstruct "$W/knot.ply" -o "$W/knot_ldt.ply" --quiet
"$T" render "$W/knot_ldt.ply" -o "$G/knotted_torus_ldt.png" --views 4 --quiet
"$T" sample three-rings -n 6000 --seed 1 -o "$W/rings.ply" --quiet
"$T" reconstruct "$W/rings.ply" -o "$W/rings_kernel.ply" --method kernel --save-weights "$W/rings_w.ply" --quiet
"$T" render "$W/rings_kernel.ply" -o "$G/three_rings_kernel.png" --size 960x720 --quiet
"$T" render "$W/rings_w.ply" -o "$G/three_rings_alpha.png" --color attribute:alpha --size 960x720 --quiet
"$T" sample hemisphere -n 3000 --seed 1 -o "$W/hemi.ply" --quiet
"$T" reconstruct "$W/hemi.ply" -o "$W/hemi_ldt.ply" --quiet
"$T" render "$W/hemi_ldt.ply" -o "$G/hemisphere_ldt.png" --size 960x720 --view 30,-50 --wireframe --quiet
# A real input when the shared data is there (read in place, never copied): 10 overlapping scans.
D=${TESSERA_DATA_DIR:-../shared/data}
if [ -f "$D/bunny_scans_aligned.points.ply" ]; then
  "$T" reconstruct "$D/bunny_scans_aligned.points.ply" -o "$W/bsa.ply" --smooth 2 --smooth-positions --quiet
  "$T" render "$W/bsa.ply" -o "$G/bunny_scans_aligned_smooth.png" --size 960x720 --views 4 --quiet
fi
echo "gallery written to $G"
