#!/usr/bin/env bash
# Quantise every shipped actor into its accelerator image (models/<name>_image.npz + .json).
# The full system's image also gets the closed-loop float-vs-fixed comparison; the
# other training seeds' actors (models/seeds/<name>_seed<K>.npz) get their images beside them.
#
#   scripts/quantize_all.sh [EPISODES]
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-.venv/bin/armreflex}
EPISODES=${1:-50}
"$BIN" quantize models/local_sac.npz --out models/local_sac_image.npz --episodes "$EPISODES"
for name in local_sac_nolstm local_sac_fixed sac_only ddpg; do
    "$BIN" quantize "models/$name.npz" --out "models/${name}_image.npz" --episodes 0
done
for actor in models/seeds/*_seed[0-9]*.npz; do
    case "$actor" in *_image.npz|'models/seeds/*_seed[0-9]*.npz') continue ;; esac
    "$BIN" quantize "$actor" --out "${actor%.npz}_image.npz" --episodes 0
done
