#!/usr/bin/env bash
# Regenerates the numbers and pictures quoted in README.md (a thin call of the CLI).
set -euo pipefail
ncbf-gym reproduce --overwrite --out results/reproduce
ncbf-gym feasibility --overwrite --out results/feasibility
mkdir -p docs/img
cp results/reproduce/fig4_states.png docs/img/reproduce_states.png
cp results/feasibility/feasibility_map.png docs/img/feasibility_map.png

# highway-env variant: one filtered episode (full throttle behind a stop-and-go lead)
ncbf-gym record --env ncbf_gym/ACCHighway-NCBF-v0 --policy full_throttle --seed 0 \
    --set lead=stop_and_go --set rear_vehicles_count=2 --out docs/img/highway_ncbf.gif
