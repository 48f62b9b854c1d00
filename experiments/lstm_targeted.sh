#!/usr/bin/env bash
# The predictor trained on the targeted motions, and a local layer trained behind it: an
# experiment beside the shipped models (the shipped files in models/ are not touched).
#
#   experiments/lstm_targeted.sh lstm    # the LSTM under experiments/configs/lstm_targeted.toml (~18 min)
#   experiments/lstm_targeted.sh train   # local_sac (local.toml, seed 0, to 300k) behind it (~62 min)
#   experiments/lstm_targeted.sh ship    # both into models/experiments/lstm_targeted/ (committed)
#   experiments/lstm_targeted.sh eval    # the bench's seeds from what `ship` wrote (a fresh clone
#                                    # can start here)
#   experiments/lstm_targeted.sh all     # the four in turn; a step whose output exists is kept
#
# Work folders under OUT (default out/lstm_targeted):
#   lstm.pt            the predictor (reach and dwell included, speeds 0.1-1.0 m/s)
#   run/local_sac.*    the local layer's run, trained with ARMREFLEX_MODELS=models_lstm
#   models_lstm/       models/ with the new predictor: the shipped actors behind it
#   models_retrained/  models_lstm with the retrained local_sac (its 300k milestone, quantised)
#   eval/              one JSON per planner, folder and scene (one already there is kept)
# `eval` scores the floor and HRL in models_lstm and HRL in models_retrained on dynamic-fast
# and goal-blocked (SCENES="..." for others), the bench's seeds 1000-1199 (EPISODES=200),
# fixed backend, 2 workers.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=.venv/bin
OUT=${OUT:-out/lstm_targeted}
EXP=models/experiments/lstm_targeted
EPISODES=${EPISODES:-200}
read -r -a SCENES <<< "${SCENES:-dynamic-fast goal-blocked}"
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1

models_with_lstm() {  # models_with_lstm LSTM DIR : a copy of models/ (top level) with LSTM
    mkdir -p "$2"
    cp models/*.npz models/*.json "$2"/  # policies and images: no SB3 .zip is kept
    cp "$1" "$2/lstm.pt"
    cp "$(dirname "$1")/lstm_manifest.json" "$2/lstm_manifest.json"
}

step_lstm() {  # a fresh run: its checkpoint shares out/checkpoints/lstm_seed0.ckpt with lstm.toml's
    [ -f "$OUT/lstm.pt" ] && { echo "kept $OUT/lstm.pt"; return; }
    "$BIN"/python -m armreflex.training.lstm --config experiments/configs/lstm_targeted.toml \
        --seed 0 --out "$OUT/lstm.pt" --report-dir "$OUT/lstm_report"
}

step_train() {
    [ -f "$OUT/lstm.pt" ] || { echo "error: $OUT/lstm.pt: run '$0 lstm' first" >&2; exit 2; }
    models_with_lstm "$OUT/lstm.pt" "$OUT/models_lstm"
    local resume=()
    [ -f "$OUT/run/local_sac.ckpt/model.zip" ] && resume=(--resume)
    ARMREFLEX_MODELS=$PWD/$OUT/models_lstm "$BIN"/python -m armreflex.training.cli local \
        --config training/configs/local.toml --seed 0 --steps 400000 \
        --out "$OUT/run/local_sac.zip" --no-progress "${resume[@]}"
}

step_ship() {
    local ckpt=$OUT/run/local_sac.ckpt
    [ -f "$ckpt/model_300000.zip" ] || { echo "error: $ckpt/model_300000.zip: run '$0 train' first" >&2; exit 2; }
    models_with_lstm "$OUT/lstm.pt" "$OUT/models_lstm"
    mkdir -p "$EXP"
    cp "$OUT/lstm.pt" "$OUT/lstm_manifest.json" "$ckpt/validation.csv" "$EXP"/
    cp "$OUT/run/manifest.json" "$EXP/run_manifest.json"  # the run's config, steps, wall time
    "$BIN"/armreflex train export "$ckpt/model_300000.zip" --config training/configs/local.toml \
        --out "$EXP/local_sac.npz"
    ARMREFLEX_MODELS=$PWD/$OUT/models_lstm "$BIN"/armreflex quantize "$EXP/local_sac.npz" \
        --out "$EXP/local_sac_image.npz" --episodes 20
}

step_eval() {
    [ -f "$EXP/local_sac_image.npz" ] || { echo "error: $EXP: run '$0 ship' first" >&2; exit 2; }
    models_with_lstm "$EXP/lstm.pt" "$OUT/models_lstm"
    models_with_lstm "$EXP/lstm.pt" "$OUT/models_retrained"
    cp "$EXP"/local_sac.npz "$EXP"/local_sac_image.npz "$EXP"/local_sac_image.json \
        "$OUT/models_retrained"/
    mkdir -p "$OUT/eval"
    for scene in "${SCENES[@]}"; do
        for run in "apf models_lstm" "hrl models_lstm" "hrl models_retrained"; do
            set -- $run
            local json=$OUT/eval/$1_$2_$scene.json
            [ -f "$json" ] && { echo "kept $json"; continue; }
            "$BIN"/armreflex eval --planner "$1" --scene "$scene" --episodes "$EPISODES" \
                --seed 1000 --backend fixed --workers 2 --quiet --models "$OUT/$2" \
                --json "$json" | tail -n 2
        done
    done
}

case ${1:-} in
    lstm) step_lstm ;;
    train) step_train ;;
    ship) step_ship ;;
    eval) step_eval ;;
    all) step_lstm; step_train; step_ship; step_eval ;;
    *) echo "usage: $0 lstm|train|ship|eval|all" >&2; exit 2 ;;
esac
