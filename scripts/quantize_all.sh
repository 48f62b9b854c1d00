#!/usr/bin/env bash
# Quantise every actor of a models folder into its accelerator image (<name>_image.npz + .json).
# The full system's image also gets the closed-loop float-vs-fixed comparison; the
# other training seeds' actors (<folder>/seeds/<name>_seed<K>.npz) get their images beside
# them. An actor the folder does not hold is skipped (a staging folder such as
# models/candidates/300k/ holds only what was retrained).
#
#   scripts/quantize_all.sh [EPISODES] [FOLDER]     # defaults: 50, models
#   CALIB=6 scripts/quantize_all.sh 20              # the full system calibrated on 6 episodes
#
# EPISODES is the full system's closed-loop episodes; it is calibrated on as many (at
# least 6) unless CALIB gives the calibration episodes apart (the image depends on them
# only; the other actors are calibrated on 6).
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-.venv/bin/armreflex}
EPISODES=${1:-50}
DIR=${2:-models}
CALIB=${CALIB:-}
[ -d "$DIR" ] || { echo "error: $DIR: no such models folder" >&2; exit 2; }
if [ -f "$DIR/local_sac.npz" ]; then
    "$BIN" quantize "$DIR/local_sac.npz" --out "$DIR/local_sac_image.npz" --episodes "$EPISODES" \
        ${CALIB:+--calibration-episodes "$CALIB"}
fi
for name in local_sac_nolstm local_sac_fixed sac_only ddpg; do
    [ -f "$DIR/$name.npz" ] || continue
    "$BIN" quantize "$DIR/$name.npz" --out "$DIR/${name}_image.npz" --episodes 0
done
for actor in "$DIR"/seeds/*_seed[0-9]*.npz; do
    case "$actor" in *_image.npz|*'*_seed[0-9]*.npz') continue ;; esac
    "$BIN" quantize "$actor" --out "${actor%.npz}_image.npz" --episodes 0
done
