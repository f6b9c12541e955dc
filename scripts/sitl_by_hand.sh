#!/usr/bin/env bash
# The SITL fleet started process by process, as one would across machines: physics, one onboard
# per UAV, the ground station. Set the *_HOST variables to put them on different hosts (each
# process then needs --host set to an address of its own machine; see `slungload <cmd> --help`).
# Usage: scripts/sitl_by_hand.sh [MISSION] [OUT_DIR]
source "$(dirname "${BASH_SOURCE[0]}")/_venv.sh"
mission="${1:-paper-obstacles}"
out="${2:-runs/by-hand-$(date +%Y%m%d-%H%M%S)}"
physics_host="${PHYSICS_HOST:-127.0.0.1}"
gcs_host="${GCS_HOST:-127.0.0.1}"
n=$(slungload missions >/dev/null && python -c "from slungload.mission import load_mission as l; print(l('$mission').world.n_uavs)")
pids=()
trap 'kill "${pids[@]}" 2>/dev/null; wait' EXIT INT TERM
slungload physics --mission "$mission" --gcs "$gcs_host:14650" & pids+=($!)
for i in $(seq 1 "$n"); do
    slungload onboard --id "$i" --mission "$mission" --physics "$physics_host:14600" \
        --gcs "$gcs_host:14650" & pids+=($!)
done
slungload gcs --mission "$mission" --out "$out" --forward 127.0.0.1:14550 --json
