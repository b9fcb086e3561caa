#!/usr/bin/env bash
# Ablation of the shovel paper's section IV-B: Locally Maximal against Percent Threshold (1 %)
# corners, with against without geometric verification of the cluster pose (eq. 6), on
# swing_sample and on any sequence folders given as arguments. Prints one markdown table:
# swing error (before / after the first loop closure), rms, clusters, and how far a cluster
# stays tracked (median / max over clusters of |swing at a measurement - swing at creation|).
# A run that fails (e.g. the calibration refuses) shows its error in the table.
#
#   scripts/swing_ablation.sh [SEQUENCE_DIR...]
# Env: EKFSLAM (CLI binary, default build/ekfslam), EKFSLAM_DATASETS, OUT (default out/swing_ablation).
set -u
root="$(cd "$(dirname "$0")/.." && pwd)"
cli="${EKFSLAM:-$root/build/ekfslam}"
datasets="${EKFSLAM_DATASETS:-$root/../shared/datasets}"
out="${OUT:-out/swing_ablation}"
[ -x "$cli" ] || { echo "swing_ablation: no CLI at $cli (set EKFSLAM=...)" >&2; exit 2; }
sequences=("$datasets/swing_sample" "$@")

echo "| sequence | corners | geometric verification | max \|error\| before / after 1st loop closure [deg] | rms [deg] | clusters | cluster tracked span median / max [deg] |"
echo "|---|---|---|---|---|---|---|"
for seq in "${sequences[@]}"; do
  name="$(basename "$seq")"
  for corners in locally-maximal percent-threshold; do
    for verification in on off; do
      dir="$out/$name/$corners-$verification"
      mkdir -p "$dir" && rm -f "$dir/summary.json"  # never read a previous run's
      flags=(--corners "$corners")
      [ "$verification" = off ] && flags+=(--no-geometric-verification)
      "$cli" swing --sequence "$seq" --out "$dir" --quiet-warnings "${flags[@]}" \
        >"$dir/stdout.txt" 2>"$dir/stderr.txt"
      rc=$?
      row="$(python3 - "$dir" "$rc" <<'PY'
import json, sys, pathlib
d, rc = pathlib.Path(sys.argv[1]), int(sys.argv[2])
def fmt(x):
    return "-" if x is None or x != x else f"{x:.2f}"
try:
    s = json.loads((d / "summary.json").read_text())
except Exception:
    s = None
err = ""
if rc != 0:
    lines = [l for l in (d / "stderr.txt").read_text(errors="replace").splitlines()
             if "rror" in l or "failed" in l]
    err = (lines[-1] if lines else f"exit {rc}").strip().replace("|", "/")[:160]
if s is None:
    print(f"FAILED: {err} | - | - | -")
    sys.exit()
e = s.get("evaluation") or s.get("errors") or {}
def g(*keys):
    for k in keys:
        if k in e: return e[k]
    return None
before = g("max_abs_error_before_deg")
after = g("max_abs_error_after_deg")
closure = g("first_loop_closure_frame")
if closure is None or closure < 0: after = None
span = s.get("cluster_tracked_span_deg", {})
first = f"{fmt(before)} / {fmt(after)}"
if err: first = f"FAILED: {err}; {first}"
print(f"{first} | {fmt(g('rms_error_deg'))} | {s.get('landmarks', '-')} | "
      f"{fmt(span.get('median'))} / {fmt(span.get('max'))}")
PY
)"
      echo "| $name | $corners | $verification | $row |"
    done
  done
done
