#!/usr/bin/env bash
# The distilled students against the floor and the SAC layer on validation seeds: which one
# ships as `reflex` (issue 33: "ship the better one on validation"). Never the bench's seeds.
#
#   experiments/reflex_validation.sh run [PLANNER...]   # default: apf hrl reflex
#
# Each planner is evaluated on SCENES (default: the three hard scenes) from seed SEED
# (default 100000, the validation range), EPISODES each (default 40), fixed backend,
# deterministic, with the models folder MODELS (default models/; a candidate student is
# evaluated by putting it there as reflex.npz and reflex_image.npz). One
# `armreflex eval --json` file per row goes to OUT (default out/reflex_validation; a file
# already there is kept, so a rerun only adds rows), then `armreflex report paired` prints
# each planner against the first one (the floor) and the last one against the second.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=.venv/bin
OUT=${OUT:-out/reflex_validation}
SEED=${SEED:-100000}
EPISODES=${EPISODES:-40}
MODELS=${MODELS:-models}
WORKERS=${WORKERS:-2}
SCENES=${SCENES:-dynamic-fast goal-blocked cluttered}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1

usage() { echo "usage: $0 run [PLANNER...]   (default planners: apf hrl reflex)" >&2; exit 2; }
[ "${1:-}" = run ] || usage
shift
PLANNERS=("$@")
[ ${#PLANNERS[@]} -gt 0 ] || PLANNERS=(apf hrl reflex)
for v in SEED EPISODES WORKERS; do
    [[ ${!v} =~ ^[0-9]+$ ]] || { echo "error: $v=${!v}: expected a non-negative integer" >&2; exit 2; }
done
if [ "$SEED" -lt 1200 ] && [ $((SEED + EPISODES)) -gt 1000 ]; then
    echo "error: SEED=$SEED: the bench's seeds 1000-1199 are not for choosing; use 100000+" >&2
    exit 2
fi
mkdir -p "$OUT"
for scene in $SCENES; do
    for p in "${PLANNERS[@]}"; do
        f=$OUT/${p}_${scene}_${SEED}_${EPISODES}.json
        [ -f "$f" ] || "$BIN/armreflex" eval --planner "$p" --scene "$scene" \
            --episodes "$EPISODES" --seed "$SEED" --workers "$WORKERS" --models "$MODELS" \
            --json "$f" > /dev/null
    done
    first=$OUT/${PLANNERS[0]}_${scene}_${SEED}_${EPISODES}.json
    for p in "${PLANNERS[@]:1}"; do
        echo "$scene: $p (A) against ${PLANNERS[0]} (B): $("$BIN/armreflex" report paired \
            "$OUT/${p}_${scene}_${SEED}_${EPISODES}.json" "$first" | tail -1)"
    done
    if [ ${#PLANNERS[@]} -ge 3 ]; then
        last=${PLANNERS[${#PLANNERS[@]}-1]}
        echo "$scene: $last (A) against ${PLANNERS[1]} (B): $("$BIN/armreflex" report paired \
            "$OUT/${last}_${scene}_${SEED}_${EPISODES}.json" \
            "$OUT/${PLANNERS[1]}_${scene}_${SEED}_${EPISODES}.json" | tail -1)"
    fi
done
