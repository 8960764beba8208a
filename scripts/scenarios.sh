#!/usr/bin/env bash
# The disturbance scenarios of docs/results/scenario-*: one campaign each (learned, baseline and
# oracle, seeds 1-10, A and B, recovery on), then its report. Usage: scripts/scenarios.sh [NAME...]
#
# Timing, chosen at the training positions only (oracle, T1 and T3, seed 102): the shortest search
# lasted 0.5 s and the shortest plug/insert/screw 0.88 s, so a start drawn in 0.1-0.4 s after the BO
# begins falls inside it. Push magnitudes and lengths are the issue's (10-30 N for 0.1-0.3 s), in a
# horizontal direction drawn over the whole circle.
set -euo pipefail
out=${BLENDCTL_SCENARIOS_OUT:-logs/scenarios}
search='[find_socket, find_hole, find_screw]'
insert='[plug, insert, screw]'
shift_() { echo "[{kind: fixture_shift, during: $1, after_s: [0.1, 0.4], distance_m: [$2, $2]}]"; }
push_() { echo "[{kind: push, during: $1, after_s: [0.1, 0.4], force_n: [10, 30], duration_s: [0.1, 0.3]}]"; }
declare -A scenario=(
  [shift-search-1mm]="$(shift_ "$search" 0.001)"
  [shift-search-2mm]="$(shift_ "$search" 0.002)"
  [shift-insert-1mm]="$(shift_ "$insert" 0.001)"
  [shift-insert-2mm]="$(shift_ "$insert" 0.002)"
  [push-search]="$(push_ "$search")"
  [push-insert]="$(push_ "$insert")"
)
names=("$@")
[ ${#names[@]} -gt 0 ] || names=(shift-search-1mm shift-search-2mm shift-insert-1mm shift-insert-2mm push-search push-insert)
for name in "${names[@]}"; do
  [ -n "${scenario[$name]:-}" ] || { echo "unknown scenario: $name (known: ${!scenario[*]})" >&2; exit 2; }
  blendctl campaign --methods learned,baseline,oracle --workers 2 --set simulation.recovery=true \
    --set "simulation.disturbances=${scenario[$name]}" --out "$out/$name"
  blendctl report "$out/$name" --out "docs/results/scenario-$name"
done
