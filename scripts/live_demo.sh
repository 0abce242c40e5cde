#!/usr/bin/env bash
# The live pipeline end to end on a simulated scan: `dxct live` refines while
# `dxct replay` streams 60 views at 20 frames/s; then the same scan offline.
# Prints the last rounds, the final result, the longest frame-to-round wait
# and the offline result. SIZE, VIEWS and FPS override 128, 60 and 20;
# CONFIG names a config for dxct live (e.g. fewer round iterations).
#   scripts/live_demo.sh [DXCT] [WORKDIR]
set -euo pipefail
DXCT=${1:-build/apps/dxct/dxct}
WORK=${2:-$(mktemp -d)}
PORT=${PORT:-5611}
SIZE=${SIZE:-128}
VIEWS=${VIEWS:-60}
FPS=${FPS:-20}
LIVE_CONFIG=()
if [ -n "${CONFIG:-}" ]; then LIVE_CONFIG=(--config "$CONFIG"); fi
mkdir -p "$WORK"
"$DXCT" phantom --out "$WORK/phantom" --size "$SIZE" --materials 5 --views "$VIEWS" --seed 201 >/dev/null 2>&1
"$DXCT" simulate --like "$WORK/phantom" --phantom "$WORK/phantom/labels.tif" --out "$WORK/scan" \
  --photons 50000 >/dev/null 2>&1
rm -rf "$WORK/live"
"$DXCT" live --listen 127.0.0.1:$PORT --out "$WORK/live" --once --no-progress --timeout 300 \
  --truth "$WORK/phantom/labels.tif" "${LIVE_CONFIG[@]}" > "$WORK/live.log" 2>&1 &
LIVE=$!
sleep 1
"$DXCT" replay "$WORK/scan" --to 127.0.0.1:$PORT --fps "$FPS" > "$WORK/replay.log" 2>&1
END=$(date +%s.%N)
wait $LIVE
DONE=$(date -r "$WORK/live/final/summary.json" +%s.%N)
grep -E "round [0-9]+" "$WORK/live.log" | tail -4 | sed 's/^\[info\] /  /'
python3 - "$WORK" "$END" "$DONE" <<'PY'
import json, sys
work, end, done = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
s = json.load(open(f"{work}/live/final/summary.json"))
print(f"live final: {100*s['accuracy']:.2f}% after round {s['round']}, "
      f"written {max(0.0, done-end):.2f} s after the last frame was acknowledged")
import glob, os
rounds = [json.load(open(f)) for f in sorted(glob.glob(f"{work}/live/rounds/*/summary.json"))]
if s.get("final_kept") and len(rounds) > 1 and rounds[-2]["projections"] == s["projections"]:
    # live.final_offline_run: the final round's warm run, published before the offline run
    w = rounds[-2]
    t = os.path.getmtime(f"{work}/live/rounds/{w['round']:04d}/summary.json")
    print(f"its warm run: {100*w['accuracy']:.2f}% in round {w['round']}, published {max(0.0, t-end):.2f} s "
          f"after the last frame; kept: {s['final_kept']}")
during = [r for r in rounds if not r["final"] and r["projections"] < s["projections"]]
if during:
    print(f"longest frame-to-round wait during the scan: {max(r['latency_s'] for r in during):.2f} s "
          f"over {len(during)} rounds")
# Arrival to publication, from the files: frame k was stored (synced,
# then acknowledged) at its file's mtime; the first round folder whose
# summary.json counts more than k projections published it (frames arrive
# in order here).
import os
frames = sorted(glob.glob(f"{work}/live/scan/projections/*.tif"))
published = [(r["projections"], os.path.getmtime(f"{work}/live/rounds/{r['round']:04d}/summary.json"))
             for r in rounds]
waits = []
for k, f in enumerate(frames):
    first = next((t for n, t in published if n > k), None)
    if first is not None:
        waits.append(first - os.path.getmtime(f))
if waits:
    waits.sort()
    print(f"frame stored -> first round including it published: median {waits[len(waits)//2]:.2f} s, "
          f"max {waits[-1]:.2f} s over {len(waits)} frames")
PY
/usr/bin/time -f "%e" -o "$WORK/offline.time" "$DXCT" reconstruct "$WORK/scan" --out "$WORK/offline" \
  --no-progress > "$WORK/offline.log" 2>&1
python3 - "$WORK" <<'PY'
import json, sys
work = sys.argv[1]
s = json.load(open(f"{work}/offline/summary.json"))
t = open(f"{work}/offline.time").read().strip()
print(f"offline (dxct reconstruct, {s['iterations']} iterations): {100*s['accuracy']:.2f}% in {t} s")
PY
