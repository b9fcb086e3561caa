#!/usr/bin/env bash
# Issue 5's must-show on rendered sequences: renders (once; an existing folder is reused)
# one full swing programme per seed (calibration, two revolutions each way, dig-dump:
# ~3 000 frames with its own sun, mount and texture), runs `ekfslam swing` on each and on
# swing_sample, and prints one markdown table: swing error before / after the first loop
# closure, rms, calibration and final axis / centre errors, clusters, frame rate.
# Rendering takes ~0.1 s CPU per stereo frame (~5 min per sequence on one core).
#
#   scripts/swing_rendered_eval.sh [SEED...]      (default seeds 11 12 13)
# Env: EKFSLAM (CLI binary, default build/ekfslam), EKFSLAM_DATASETS,
#      SEQUENCES (render folder, default out/swing_sequences), OUT (default out/swing_eval).
set -u
root="$(cd "$(dirname "$0")/.." && pwd)"
cli="${EKFSLAM:-$root/build/ekfslam}"
datasets="${EKFSLAM_DATASETS:-$root/../shared/datasets}"
sequences="${SEQUENCES:-out/swing_sequences}"
out="${OUT:-out/swing_eval}"
[ -x "$cli" ] || { echo "swing_rendered_eval: no CLI at $cli (set EKFSLAM=...)" >&2; exit 2; }
seeds=("$@")
[ ${#seeds[@]} -eq 0 ] && seeds=(11 12 13)

runs=("$datasets/swing_sample")
for seed in "${seeds[@]}"; do
  seq="$sequences/seed$seed"
  if [ ! -f "$seq/render.json" ]; then
    echo "swing_rendered_eval: rendering seed $seed into $seq" >&2
    "$cli" render-swing --seed "$seed" --profile full --out "$seq" || exit 1
  fi
  runs+=("$seq")
done

echo "| sequence | frames | max \|error\| before / after 1st loop closure [deg] | rms [deg] | axis calibration / final [deg] | centre calibration / final [m] | clusters | frames/s |"
echo "|---|---|---|---|---|---|---|---|"
status=0
for seq in "${runs[@]}"; do
  name="$(basename "$seq")"
  dir="$out/$name"
  mkdir -p "$dir" && rm -f "$dir/summary.json"  # never read a previous run's
  echo "swing_rendered_eval: $name" >&2
  "$cli" swing --sequence "$seq" --out "$dir" --quiet-warnings >"$dir/stdout.txt" 2>"$dir/stderr.txt" ||
    status=1
  python3 - "$dir" "$name" <<'PY' || status=1
import json, sys, pathlib
d, name = pathlib.Path(sys.argv[1]), sys.argv[2]
try:
    s = json.loads((d / "summary.json").read_text())
except Exception as e:
    print(f"| {name} | failed: {e} | | | | | | |")
    sys.exit(1)
e = s.get("evaluation", {})
f = lambda x: "-" if x is None else f"{x:.2f}"
after = e.get("max_abs_error_after_deg") if e.get("first_loop_closure_frame", -1) >= 0 else None
fa = s.get("final_axis", {})
print(f"| {name} | {s['frames']} | {f(e.get('max_abs_error_before_deg'))} / {f(after)} | "
      f"{f(e.get('rms_error_deg'))} | {f(e.get('calibration_axis_error_deg'))} / "
      f"{f(fa.get('axis_error_deg'))} | {e.get('calibration_centre_error_m', 0):.4f} / "
      f"{fa.get('centre_error_m', 0):.4f} | {s['landmarks']} | {s['frame_rate_hz']:.1f} |")
PY
done
exit $status
