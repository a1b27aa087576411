#!/usr/bin/env bash
# Renders the same GPU work on two lavapipe builds side by side, interleaved, and prints one
# markdown table: the README's first command and the CPU-speed issue's three views at 1024x768.
# Wall and user time come from plain renders (the fastest of REPETITIONS, interleaved between
# the drivers); primary / shadow Mrays/s (`primary_rays / phases.trace_ms`,
# `shadow_rays / phases.shade_ms`) from one extra `--stats` render each, which times the trace
# and shade kernels apart.
#
#   benches/mesa-drivers.sh OLD_ICD.json [NEW_ICD.json] [REPETITIONS]
#
# An empty NEW_ICD (the default) is the installed driver. docs/gpu.md says how to unpack
# Debian's Mesa 22.3 beside Mesa 25 to get OLD_ICD. Needs a release build
# (target/release/gridtrace) and, for the model rows, ../shared/models.
set -euo pipefail
cd "$(dirname "$0")/.."
old="$1"
new="${2:-}"
reps="${3:-3}"
bin=target/release/gridtrace
models=../shared/models
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT

# name | scene | render options
views=(
  "cornell (README)|scenes/cornell-box.gltf|"
  "Sponza|$models/Sponza/Sponza.geom.gltf|--width 1024 --height 768 --eye 14,6.5,-0.8 --target -15,9,-0.8 --fov 60"
  "bunny|$models/StanfordBunny/stanford-bunny.gltf|--width 1024 --height 768 --eye -0.01684,0.16020,0.34881 --target -0.01684,0.11015,-0.00154 --fov 30"
  "2CylinderEngine|$models/2CylinderEngine/2CylinderEngine.gltf|--width 1024 --height 768 --eye 0,122.745,1164.471 --target 0,-44.465,-6.0 --fov 30"
)

with_icd() { # icd command... : runs the command on that Vulkan driver (empty: the installed one)
  local icd="$1"
  shift
  if [ -n "$icd" ]; then VK_ICD_FILENAMES="$icd" "$@"; else "$@"; fi
}

timed() { # label icd scene options... -> "wall user"
  local label="$1" icd="$2" scene="$3"
  shift 3
  with_icd "$icd" /usr/bin/time -f "%e %U" -o "$out/time" "$bin" render "$scene" -o "$out/img-$label.png" --gpu \
    --quiet "$@" >/dev/null 2>&1
  cat "$out/time"
}

rates() { # icd scene options... -> "primary shadow driver..."
  local icd="$1" scene="$2"
  shift 2
  with_icd "$icd" "$bin" render "$scene" -o "$out/stats.png" --gpu --stats --quiet "$@" >"$out/stats.json" 2>/dev/null
  python3 -c '
import json, sys
s = json.load(open(sys.argv[1]))
p = s["phases"]
rate = lambda rays, ms: rays / (ms * 1e3) if ms else 0.0
print("%.2f" % rate(s["primary"]["rays"], p["trace_ms"] or 0), "%.2f" % rate(s["shadow"]["rays"], p["shade_ms"] or 0), s["driver"])
' "$out/stats.json"
}

echo "| view | driver | wall s (min of $reps) | user / wall | primary / shadow Mrays/s |"
echo "| --- | --- | ---: | ---: | ---: |"
for view in "${views[@]}"; do
  IFS='|' read -r name scene opts <<<"$view"
  [ -f "$scene" ] || { echo "note: $scene not found: skipped" >&2; continue; }
  declare -A best_wall=() best_ratio=()
  for r in $(seq "$reps"); do
    for label in old new; do
      icd="$old"
      if [ "$label" = new ]; then icd="$new"; fi
      # shellcheck disable=SC2086
      read -r wall user <<<"$(timed "$label" "$icd" "$scene" $opts)"
      if [ -z "${best_wall[$label]:-}" ] || python3 -c "import sys; sys.exit(not ($wall < ${best_wall[$label]}))"; then
        best_wall[$label]=$wall
        best_ratio[$label]=$(python3 -c "print('%.2f' % ($user / max($wall, 1e-3)))")
      fi
    done
    if [ "$r" = 1 ]; then
      if cmp -s "$out/img-old.png" "$out/img-new.png"; then
        echo "note: $name: the two drivers' images are byte-identical" >&2
      else
        echo "note: $name: the two drivers' images differ" >&2
      fi
    fi
  done
  for label in old new; do
    icd="$old"
    if [ "$label" = new ]; then icd="$new"; fi
    # shellcheck disable=SC2086
    read -r p s drv <<<"$(rates "$icd" "$scene" $opts)"
    echo "| $name | $drv | ${best_wall[$label]} | ${best_ratio[$label]} | $p / $s |"
  done
  unset best_wall best_ratio
done
