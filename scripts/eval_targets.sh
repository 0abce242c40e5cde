#!/usr/bin/env bash
# Measures the foundation targets on freshly generated phantoms (seeds given
# on the command line, default 101 102 — not the seeds used for tuning) and
# prints a markdown table: case, seed, categorical and SIRT accuracy, seconds.
#   scripts/eval_targets.sh [DXCT_BINARY] [SEEDS...]
# CASES="fan30fine par20-refine2 ..." runs only the named cases. The
# categorical method runs with the defaults (grid_refinement "auto": the name
# says which grid it kept); -grid rows with --refine 1 (the scan's grid),
# -refine2 rows with --refine 2, -fresh2 with --refine 2 from a fresh start.
set -euo pipefail
DXCT=${1:-build/apps/dxct/dxct}
shift || true
SEEDS=${*:-101 102}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT

# name, seed, phantom flags..., -- simulate flags..., -- reconstruct flags for
# the categorical run (SIRT runs on the scan's grid: --refine 2 costs SIRT
# about 9 points here, seed 7: 67.76% against 76.97%)
run_case() {
  local name=$1 seed=$2; shift 2
  local pflags=() sflags=() rflags=()
  while [ $# -gt 0 ] && [ "$1" != "--" ]; do pflags+=("$1"); shift; done
  [ $# -gt 0 ] && shift
  while [ $# -gt 0 ] && [ "$1" != "--" ]; do sflags+=("$1"); shift; done
  [ $# -gt 0 ] && shift
  rflags=("$@")
  local d="$WORK/$name-$seed"
  if [ -n "${CASES:-}" ] && [[ " $CASES " != *" $name "* ]]; then return; fi
  "$DXCT" phantom --out "$d/ph" --seed "$seed" "${pflags[@]}" >/dev/null
  "$DXCT" simulate --like "$d/ph" --phantom "$d/ph/labels.tif" --out "$d/scan" "${sflags[@]}" >/dev/null
  "$DXCT" reconstruct "$d/scan" --out "$d/cat" --no-progress "${rflags[@]}" >/dev/null 2>&1
  "$DXCT" reconstruct "$d/scan" --out "$d/sirt" --method sirt --no-progress >/dev/null 2>&1
  python3 - "$name" "$seed" "$d" <<'PY'
import json, sys
name, seed, d = sys.argv[1:4]
c = json.load(open(f"{d}/cat/summary.json")); s = json.load(open(f"{d}/sirt/summary.json"))
if c["config"]["grid_refinement"] == "auto" and "refinement_test" in c:  # which grid auto kept
    name += " (2x kept)" if c["refinement_test"]["kept"] else " (scan grid kept)"
print(f"| {name} | {seed} | {100*c['accuracy']:.2f} | {100*s['accuracy']:.2f} | "
      f"{100*(c['accuracy']-s['accuracy']):+.2f} | {c['seconds']:.1f} |")
PY
}

echo '{"refinement": {"start": "fresh"}}' > "$WORK/fresh.json"
echo "| case | seed | categorical % | SIRT % | gain | categorical s |"
echo "|---|---|---|---|---|---|"
for seed in $SEEDS; do
  run_case par20 "$seed" --size 128 --materials 5 --views 20 --angles golden
  run_case par20-grid "$seed" --size 128 --materials 5 --views 20 --angles golden -- -- --refine 1
  run_case par20-refine2 "$seed" --size 128 --materials 5 --views 20 --angles golden -- -- --refine 2
  run_case arc120 "$seed" --size 128 --materials 5 --views 45 --angles arc --arc-deg 120
  run_case arc90 "$seed" --size 128 --materials 5 --views 45 --angles arc --arc-deg 90
  run_case poisson30 "$seed" --size 128 --materials 5 --views 30 --angles golden -- --photons 50000 --seed "$seed"
  run_case fan30fine "$seed" --size 128 --materials 5 --views 30 --angles golden --geometry fan2d --supersample 2
  run_case fan30fine-grid "$seed" --size 128 --materials 5 --views 30 --angles golden --geometry fan2d \
    --supersample 2 -- -- --refine 1
  run_case fan30fine-refine2 "$seed" --size 128 --materials 5 --views 30 --angles golden --geometry fan2d \
    --supersample 2 -- -- --refine 2
  run_case fan30fine-fresh2 "$seed" --size 128 --materials 5 --views 30 --angles golden --geometry fan2d \
    --supersample 2 -- -- --refine 2 --config "$WORK/fresh.json"
  run_case fan30x4 "$seed" --size 128 --materials 5 --views 30 --angles golden --geometry fan2d --supersample 4
  run_case fan30x4-grid "$seed" --size 128 --materials 5 --views 30 --angles golden --geometry fan2d \
    --supersample 4 -- -- --refine 1
  run_case fan30x4-refine2 "$seed" --size 128 --materials 5 --views 30 --angles golden --geometry fan2d \
    --supersample 4 -- -- --refine 2
  run_case cone48 "$seed" --size 48 --materials 6 --dims 3 --views 12 --angles golden --geometry cone3d --feature-scale 2.67
  run_case cone48-grid "$seed" --size 48 --materials 6 --dims 3 --views 12 --angles golden --geometry cone3d \
    --feature-scale 2.67 -- -- --refine 1
done
