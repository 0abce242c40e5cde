#!/usr/bin/env bash
# Ingest through `dxct live` itself, with its defaults: a 64^3 cone scan of
# 200 views whose 1024^2 detector has pixels an eighth of a voxel wide at the
# axis (uint16 counts at 5e4 photons, 2 MB a frame, circular geometry), sent
# by `dxct replay` as fast as possible into `dxct live --once`, ROUNDS times.
# Prints, per round, MB/s from the replay's connect to its last ACK (every
# frame stored and synced first) and the bin factor the live refinement
# took; the server is stopped (SIGTERM) once the scan is in, without waiting
# for the final result. Needs python3 (the template's pixel pitch is edited).
#   scripts/live_ingest.sh [DXCT] [ROUNDS] [WORKDIR]
set -euo pipefail
DXCT=${1:-build/apps/dxct/dxct}
ROUNDS=${2:-3}
WORK=${3:-$(mktemp -d)}
PORT=${PORT:-5641}
mkdir -p "$WORK"
if [ ! -f "$WORK/scan/scan.json" ]; then
  "$DXCT" phantom --out "$WORK/phantom" --size 64 --materials 5 --dims 3 --geometry cone3d --views 200 \
    --detector-cols 1024 --detector-rows 1024 --seed 3 >/dev/null
  # Pixels 8x finer: the detector still covers the volume.
  python3 - "$WORK/phantom/scan.json" <<'PY'
import json, sys
p = sys.argv[1]; s = json.load(open(p))
for v in s["geometry"]["vectors"]:
    for i in range(6, 12): v[i] /= 8
json.dump(s, open(p, "w"))
PY
  "$DXCT" simulate --like "$WORK/phantom" --phantom "$WORK/phantom/labels.tif" --out "$WORK/scan" \
    --photons 50000 --seed 3 >/dev/null
  # The same rays as a circular geometry (the phantom's views are circular;
  # checked view by view), so frames travel with angles as from a rotation stage.
  python3 - "$WORK/scan/scan.json" <<'PY'
import json, math, sys
p = sys.argv[1]; s = json.load(open(p)); g = s["geometry"]
src = math.hypot(*g["vectors"][0][0:2]); det = math.hypot(*g["vectors"][0][3:5])
du = math.hypot(*g["vectors"][0][6:9]); dv = math.hypot(*g["vectors"][0][9:12])
angles = []
for v in g["vectors"]:
    a = math.atan2(v[0], -v[1])
    want = [src * math.sin(a), -src * math.cos(a), 0, -det * math.sin(a), det * math.cos(a), 0,
            du * math.cos(a), du * math.sin(a), 0, 0, 0, dv]
    assert all(abs(x - y) < 1e-6 for x, y in zip(v, want)), (v, want)
    angles.append(a)
s["geometry"] = {"type": "cone3d", "detector": {**g["detector"], "spacing_mm": [dv, du]},
                 "angles_rad": angles, "source_origin_mm": src, "origin_detector_mm": det}
json.dump(s, open(p, "w"), indent=1)
PY
fi
BYTES=$(( $(stat -c %s "$WORK/scan/projections.tif") + $(stat -c %s "$WORK/scan/dark.tif") + \
          $(stat -c %s "$WORK/scan/flat.tif") ))
for r in $(seq 1 "$ROUNDS"); do
  rm -rf "$WORK/live"
  "$DXCT" live --listen 127.0.0.1:$PORT --out "$WORK/live" --once --no-progress > "$WORK/live.log" 2>&1 &
  LIVE=$!
  sleep 1
  SECONDS_SENT=$("$DXCT" replay "$WORK/scan" --to 127.0.0.1:$PORT 2>&1 | sed -n 's/.*resent, \([0-9.]*\) s).*/\1/p')
  kill -TERM $LIVE; wait $LIVE || true
  BIN=$(sed -n 's/.*views binned \([0-9]*\) to 1.*/\1/p' "$WORK/live.log" | head -1)
  STORED=$(ls "$WORK/live/scan/projections" | wc -l)  # one file per stored projection
  awk -v b="$BYTES" -v s="$SECONDS_SENT" -v r="$r" -v n="$STORED" -v bin="${BIN:-1}" 'BEGIN {
    printf "round %d: %.1f MB in %.2f s: %.1f MB/s, %d/200 stored, views binned %d\n", r, b / 1e6, s, b / 1e6 / s, n, bin }'
done
