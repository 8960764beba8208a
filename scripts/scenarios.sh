#!/usr/bin/env bash
# The disturbance scenarios of docs/results/scenario-*: one campaign each (learned, baseline and
# oracle, seeds 1-10, A and B, recovery on), then its report. Usage: scripts/scenarios.sh [NAME...]
#
# The scenarios' overrides (and how their timings and magnitudes were chosen) are in
# blendctl/experiments/scenarios.py; `python -m blendctl.experiments.scenarios NAME` prints them.
set -euo pipefail
out=${BLENDCTL_SCENARIOS_OUT:-logs/scenarios}
names=("$@")
[ ${#names[@]} -gt 0 ] || names=(recovery-on shift-search-1mm shift-search-2mm shift-insert-1mm shift-insert-2mm push-search push-insert reflex-push-large contact-and-screw)
for name in "${names[@]}"; do
  overrides=$(python -m blendctl.experiments.scenarios "$name")  # exit 2 names the known ones
  sets=()
  while IFS= read -r line; do sets+=(--set "$line"); done <<<"$overrides"
  blendctl campaign --methods learned,baseline,oracle --workers 2 "${sets[@]}" --out "$out/$name"
  blendctl report "$out/$name" --out "docs/results/scenario-$name"
done
