#!/bin/bash
# The same episode rendered by the code of two commits, alternating, twice each:
#   bash benchmarks/render_before_after.sh BEFORE_COMMIT [RUN_DIR] [SEED]
# (defaults: results/td3/seed0, start state reset(seed=0)). The commit "after" is the work tree.
# Prints each wall time and the video's frames, fps and duration (read back with imageio-ffmpeg).
set -euo pipefail
before=${1:?usage: render_before_after.sh BEFORE_COMMIT [RUN_DIR] [SEED]}
run=${2:-results/td3/seed0}; seed=${3:-0}
here=$(cd "$(dirname "$0")/.." && pwd); py=$here/.venv/bin/python
tmp=$(mktemp -d); trap 'git -C "$here" worktree remove --force "$tmp/before" >/dev/null 2>&1; rm -rf "$tmp"' EXIT
git -C "$here" worktree add --detach "$tmp/before" "$before" >/dev/null 2>&1
grep -m1 "model name" /proc/cpuinfo; grep -q amx_bf16 /proc/cpuinfo && echo "amx_bf16: yes" || echo "amx_bf16: no"
for round in 1 2; do
  for side in before after; do
    root=$tmp/before; [ "$side" = after ] && root=$here
    echo "load: $(cut -d' ' -f1-3 /proc/loadavg)"
    start=$(date +%s.%N)
    (cd "$root" && PYTHONPATH=$root "$py" -m hw4lib render "$here/$run" --seed "$seed" --out "$tmp/$side.mp4" >/dev/null)
    end=$(date +%s.%N)
    "$py" - "$tmp/$side.mp4" "$side" "$round" "$(echo "$end - $start" | bc)" <<'PY'
import sys, imageio_ffmpeg
path, side, round_, wall = sys.argv[1:]
frames, seconds = imageio_ffmpeg.count_frames_and_secs(path)
print(f"{side} round {round_}: wall {float(wall):.1f} s, {frames} frames, video {seconds:.2f} s")
PY
  done
done
