#!/usr/bin/env bash
# The FIPS gel phantom, frame 0 (docs/gel_phantom.md): calibrates the
# materials from the dense FBP reference, imports the 18-, 36- and 72-view
# sinograms on the reference's grid, reconstructs each with the categorical
# method (defaults, and configs/gel_phantom.json: stronger TV), SIRT and FBP
# (both thresholded at the mu midpoints), prints
# the agreement with the reference thresholded at the same midpoints, and
# writes the figure FIGURE (reference | its segmentation | categorical with
# configs/gel_phantom.json from 18 | 36 | 72 views).
#   scripts/gel_phantom.sh [DXCT] [DATA] [WORKDIR]
set -euo pipefail
DXCT=${1:-build/apps/dxct/dxct}
DATA=${2:-../shared/data/real/fips_gel_phantom_cil}
WORK=${3:-$(mktemp -d)}
FIGURE=${FIGURE:-$WORK/gel_phantom_frame0.png}
MATERIALS=${MATERIALS:-configs/materials/gel_phantom.json}
REF="$DATA/FBP_pre_scan.nxs"
mkdir -p "$WORK"
"$DXCT" calibrate-image "$REF" --names air plastic gel --radius-mm 16 --out "$WORK/calibrated.json" \
  2>&1 | sed 's/^/calibrate: /'
printf '\n| views | method | accuracy | mean IoU | seconds |\n|---|---|---|---|---|\n'
field() { sed -n "s/.*\"$2\": \([-0-9.e]*\).*/\1/p" "$1" | head -1; }
for N in 18 36 72; do
  "$DXCT" import nexus "$DATA/data_$N.nxs" --out "$WORK/scan_$N" --frame 0 --reference "$REF" \
    --materials "$MATERIALS" >/dev/null 2>&1
  for METHOD in categorical gel-config sirt fbp; do
    ARGS=(--method $METHOD)
    if [ $METHOD = gel-config ]; then ARGS=(--method categorical --config configs/gel_phantom.json); fi
    "$DXCT" reconstruct "$WORK/scan_$N" --out "$WORK/${METHOD}_$N" "${ARGS[@]}" --no-progress \
      >"$WORK/${METHOD}_$N.log" 2>&1
    S="$WORK/${METHOD}_$N/summary.json"
    printf '| %s | %s | %.2f%% | %.3f | %.1f |\n' "$N" "$METHOD" \
      "$(awk -v a="$(field "$S" accuracy)" 'BEGIN{print 100*a}')" "$(field "$S" mean_iou)" "$(field "$S" seconds)"
  done
done
mkdir -p "$(dirname "$FIGURE")"
"$DXCT" montage "$WORK/scan_72/reference.tif" "$WORK/scan_72/truth.tif" "$WORK/gel-config_18/labels.tif" \
  "$WORK/gel-config_36/labels.tif" "$WORK/gel-config_72/labels.tif" --out "$FIGURE" \
  --titles "FBP, 720 views" "FBP segmented" "dxct, 18 views" "dxct, 36 views" "dxct, 72 views" >/dev/null
echo "figure: $FIGURE"
