#!/usr/bin/env bash
# What detector binning costs (preprocessing.bin, docs/live.md): a phantom
# scanned with pixels FACTOR times finer than a voxel (at the rotation axis),
# reconstructed unbinned and with "bin": "auto" (which bins FACTOR x FACTOR
# back to voxel-wide pixels), once with the binned pixel's centre ray and once
# with "subrays": "bin" (each binned pixel modelled by its own FACTOR x FACTOR
# rays, merged into one row). Prints accuracy and seconds of the three.
#   [DIMS=3 SIZE=48 VIEWS=12 FACTOR=4 SEED=1] scripts/bin_tradeoff.sh [DXCT]
set -euo pipefail
DXCT=${1:-build/apps/dxct/dxct}
DIMS=${DIMS:-3}
SIZE=${SIZE:-48}
VIEWS=${VIEWS:-12}
FACTOR=${FACTOR:-4}
SEED=${SEED:-1}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT

if [ "$DIMS" = 3 ]; then
  "$DXCT" phantom --out "$WORK/ph" --seed "$SEED" --size "$SIZE" --materials 6 --dims 3 --views "$VIEWS" \
    --angles golden --geometry cone3d --feature-scale 2.67 >/dev/null
else
  "$DXCT" phantom --out "$WORK/ph" --seed "$SEED" --size "$SIZE" --materials 5 --views "$VIEWS" \
    --angles golden --geometry fan2d >/dev/null
fi
# The same detector area in FACTOR times more, FACTOR times narrower pixels.
python3 - "$WORK/ph/scan.json" "$FACTOR" <<'PY'
import json, sys
path, f = sys.argv[1], int(sys.argv[2])
scan = json.load(open(path))
g = scan["geometry"]
g["detector"]["cols"] *= f
if "rows" in g["detector"]:
    g["detector"]["rows"] *= f
n = len(g["vectors"][0])
pitch = range(4, 6) if n == 6 else range(6, 12)  # u (and v in 3D)
for v in g["vectors"]:
    for i in pitch:
        v[i] /= f
json.dump(scan, open(path, "w"))
PY
"$DXCT" simulate --like "$WORK/ph" --phantom "$WORK/ph/labels.tif" --out "$WORK/scan" >/dev/null
echo '{"preprocessing": {"bin": "auto", "subrays": 1}}' > "$WORK/auto.json"
echo '{"preprocessing": {"bin": "auto", "subrays": "bin"}}' > "$WORK/auto-subrays.json"
"$DXCT" reconstruct "$WORK/scan" --out "$WORK/full" --no-progress >/dev/null 2>&1
"$DXCT" reconstruct "$WORK/scan" --out "$WORK/auto" --no-progress --config "$WORK/auto.json" >/dev/null 2>&1
"$DXCT" reconstruct "$WORK/scan" --out "$WORK/auto-subrays" --no-progress --config "$WORK/auto-subrays.json" \
  >/dev/null 2>&1
python3 - "$WORK" "$DIMS" "$SIZE" "$VIEWS" "$FACTOR" "$SEED" <<'PY'
import json, sys
work, dims, size, views, factor, seed = sys.argv[1:7]
print(f"{dims}D {size}, {views} views, pixels 1/{factor} voxel, seed {seed}")
print("| detector | bin | sub-rays | accuracy % | seconds |\n|---|---|---|---|---|")
for name in ("full", "auto", "auto-subrays"):
    s = json.load(open(f"{work}/{name}/summary.json"))
    print(f"| {name} | {s['detector_bin']} | {s['subrays']} | {100 * s['accuracy']:.2f} | {s['seconds']:.1f} |")
PY
