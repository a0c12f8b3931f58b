#!/bin/bash
# The same episode rendered by the code of two commits, alternating, twice each:
#   bash benchmarks/render_before_after.sh BEFORE_COMMIT [RUN_DIR] [SEED] [OUT]
# (defaults: results/td3/seed0, start state reset(seed=0), benchmarks/results/render_before_after.json).
# The commit "after" is the work tree. Prints each wall time and the video's frames, fps and duration (read
# back with imageio-ffmpeg), and writes them with the CPU model to OUT.
set -euo pipefail
before=${1:?usage: render_before_after.sh BEFORE_COMMIT [RUN_DIR] [SEED] [OUT]}
run=${2:-results/td3/seed0}; seed=${3:-0}
here=$(cd "$(dirname "$0")/.." && pwd); py=$here/.venv/bin/python
out=${4:-$here/benchmarks/results/render_before_after.json}
tmp=$(mktemp -d); trap 'git -C "$here" worktree remove --force "$tmp/before" >/dev/null 2>&1; rm -rf "$tmp"' EXIT
git -C "$here" worktree add --detach "$tmp/before" "$before" >/dev/null 2>&1
"$py" -c "import sys; sys.path.insert(0, '$here/benchmarks'); import record; c = record.cpu()
print(f\"CPU: {c['model']} (family {c['family']}), amx_bf16: {'yes' if c['amx_bf16'] else 'no'}\")"
for round in 1 2; do
  for side in before after; do
    root=$tmp/before; [ "$side" = after ] && root=$here
    load=$(cut -d' ' -f1 /proc/loadavg); echo "load: $(cut -d' ' -f1-3 /proc/loadavg)"
    start=$(date +%s.%N)
    (cd "$root" && PYTHONPATH=$root "$py" -m hw4lib render "$here/$run" --seed "$seed" --out "$tmp/$side.mp4" >/dev/null)
    end=$(date +%s.%N)
    "$py" - "$tmp/$side.mp4" "$side" "$round" "$(echo "$end - $start" | bc)" "$load" >>"$tmp/rows.jsonl" <<'PY'
import json, sys, imageio_ffmpeg
path, side, round_, wall, load = sys.argv[1:]
frames, seconds = imageio_ffmpeg.count_frames_and_secs(path)
print(f"{side} round {round_}: wall {float(wall):.1f} s, {frames} frames, video {seconds:.2f} s", file=sys.stderr)
print(json.dumps({"side": side, "round": int(round_), "wall_s": float(wall), "frames": frames,
                  "video_s": seconds, "load_1min_before": float(load)}))
PY
  done
done
"$py" - "$here" "$out" "$before" "$(git -C "$here" rev-parse --short "$before")" "$run" "$seed" "$tmp/rows.jsonl" <<'PY'
import json, sys
here, out, before, before_commit, run, seed, rows = sys.argv[1:]
sys.path.insert(0, f"{here}/benchmarks")
import record
record.write(out, "render_before_after.sh", {"before": before, "before_commit": before_commit, "run_dir": run,
                                             "seed": int(seed), "rows": [json.loads(l) for l in open(rows)]})
PY
