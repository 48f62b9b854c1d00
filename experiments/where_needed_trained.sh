#!/usr/bin/env bash
# Local layers trained behind the where-needed global layer (the goal alone where the
# start-goal segment is free, the shortened PPO waypoints otherwise), evaluated behind it:
# the experiment that led to deploying that layer and the goal handover. It works beside the
# shipped models (models/ is not touched); its full runs (seeds 0, 1, 2), no-LSTM and
# fixed-weight runs are what models/ now ships (`armreflex train ship` of each run's 300k
# milestone, `armreflex train promote`; docs/training.md). Its `eval` rows
# have the controller's goal handover off unless experiments/waypoints_where_needed.py is
# given --goal-handover (as the committed *_handover0.05_* rows).
#
#   experiments/where_needed_trained.sh train [full|nolstm|fixed]  # local_sac under local_where_needed.toml,
#                          # or its no-LSTM (fixed-weight) ablation under
#                          # local_nolstm_where_needed.toml (local_fixed_where_needed.toml) (seed 0,
#                          # to 300k; ~46 min alone here)
#   experiments/where_needed_trained.sh ship [full|nolstm|fixed]   # its 300k milestone, quantised, into
#                                                        # models/experiments/where_needed/ (committed),
#                                                        # its 100k and 200k ones into milestone_N/
#   experiments/where_needed_trained.sh eval [full|nolstm|fixed]   # the bench's seeds from what `ship` wrote
#                                                        # (a fresh clone can start here)
#   experiments/where_needed_trained.sh milestones [full|nolstm|fixed]  # its 100k and 200k milestones, as eval
#   experiments/where_needed_trained.sh all [full|nolstm|fixed]    # train, ship, eval in turn (train keeps a
#                                                        # finished run, eval the rows written)
# (default: full). SEED=K (default 0) trains and evaluates seed K instead: runs under
# ${OUT}_seedK (${OUT}_nolstm_seedK), files in models/experiments/where_needed/seedK/, rows in eval/retrained_seedK/.
#
# Work folders under OUT (default out/where_needed):
#   run/                the full layer's run, local_sac.* (checkpoint, milestones, validation.csv);
#                       the no-LSTM layer's is ${OUT}_nolstm/run/local_sac_nolstm.*
#   models_<name>/      models/ with the variant's retrained layer (models_<name>_milestone_N/: its
#                       milestone N)
#   eval/               one `armreflex eval --json` file per row (one already there is kept):
#                       the floor's, and under retrained/ the retrained layers'
# `eval` scores the floor and the variant's planner (hrl, hrl-nolstm) with its retrained
# layer, both behind the where-needed layer (experiments/waypoints_where_needed.py), on SCENES
# (default: seven), the bench's seeds 1000-1199 (EPISODES=200), fixed backend, 2 workers.
# The deployed layer's rows are the bench's cells.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=.venv/bin
OUT=${OUT:-out/where_needed}
EXP=models/experiments/where_needed
EPISODES=${EPISODES:-200}
SCENES=${SCENES:-dynamic-fast goal-blocked cluttered warehouse static dynamic narrow}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
VARIANT=${2:-full}
SEED=${SEED:-0}
[[ $SEED =~ ^[0-9]+$ ]] || { echo "error: SEED=$SEED: expected a non-negative integer" >&2; exit 2; }
SUFFIX=""; [ "$SEED" = 0 ] || SUFFIX=_seed$SEED
[ -z "$SUFFIX" ] || EXP=$EXP/seed$SEED
case $VARIANT in
    full) NAME=local_sac CONFIG=training/configs/local_where_needed.toml PLANNER=hrl
          RUN=$OUT$SUFFIX/run ;;
    nolstm) NAME=local_sac_nolstm CONFIG=training/configs/local_nolstm_where_needed.toml
            PLANNER=hrl-nolstm RUN=${OUT}_nolstm$SUFFIX/run ;;
    fixed) NAME=local_sac_fixed CONFIG=training/configs/local_fixed_where_needed.toml
           PLANNER=hrl-fixed RUN=${OUT}_fixed$SUFFIX/run ;;
    *) echo "error: variant $VARIANT: expected full, nolstm or fixed" >&2; exit 2 ;;
esac

step_train() {
    [ -f "$RUN/$NAME.ckpt/model_300000.zip" ] && { echo "kept $RUN"; return; }
    local resume=()
    [ -f "$RUN/$NAME.ckpt/model.zip" ] && resume=(--resume)
    "$BIN"/python -m armreflex.training.cli local --config "$CONFIG" --seed "$SEED" --steps 400000 \
        --out "$RUN/$NAME.zip" --no-progress "${resume[@]}"
}

step_ship() {
    local ckpt=$RUN/$NAME.ckpt
    [ -f "$ckpt/model_300000.zip" ] || { echo "error: $ckpt/model_300000.zip: run '$0 train $VARIANT' first" >&2; exit 2; }
    mkdir -p "$EXP"
    cp "$ckpt/validation.csv" "$EXP/${NAME}_validation.csv"
    cp "$RUN/manifest.json" "$EXP/${NAME}_run_manifest.json"  # the run's config, steps, wall time
    local n dst
    for n in 300000 100000 200000; do  # the 300k stop is the layer; the others its milestones
        dst=$EXP; [ "$n" = 300000 ] || dst=$EXP/milestone_$n
        mkdir -p "$dst"
        "$BIN"/armreflex train export "$ckpt/model_$n.zip" --config "$CONFIG" \
            --out "$dst/$NAME.npz"
        "$BIN"/armreflex quantize "$dst/$NAME.npz" --out "$dst/${NAME}_image.npz" --episodes 20
    done
}

models_with() {  # models_with SRC DST : a copy of models/ (top level) with SRC's NAME layer
    mkdir -p "$2"
    cp models/*.npz models/*.json models/lstm.pt "$2"/  # no SB3 .zip is kept
    cp "$1/$NAME.npz" "$1/${NAME}_image.npz" "$1/${NAME}_image.json" "$2"/
}

eval_behind() {  # eval_behind MODELS EVAL_DIR JSON : the variant's planner behind the layer
    # shellcheck disable=SC2086  # SCENES is a list
    "$BIN"/python experiments/waypoints_where_needed.py --planners "$PLANNER" --variants where-needed \
        --scenes $SCENES --episodes "$EPISODES" --seed 1000 --workers 2 \
        --models "$1" --eval-dir "$2" --json "$3"
}

step_eval() {
    [ -f "$EXP/${NAME}_image.npz" ] || { echo "error: $EXP/${NAME}_image.npz: run '$0 ship $VARIANT' first" >&2; exit 2; }
    models_with "$EXP" "$OUT/models_$NAME$SUFFIX"
    # shellcheck disable=SC2086  # SCENES is a list
    "$BIN"/python experiments/waypoints_where_needed.py --planners apf --variants where-needed \
        --scenes $SCENES --episodes "$EPISODES" --seed 1000 --workers 2 --eval-dir "$OUT/eval" \
        --json "$OUT/floor.json"
    eval_behind "$OUT/models_$NAME$SUFFIX" "$OUT/eval/retrained$SUFFIX" \
        "$OUT/retrained_$NAME$SUFFIX.json"
}

step_milestones() {  # the 100k and 200k milestones, as `eval` (SCENES as there)
    local n
    for n in 100000 200000; do
        [ -f "$EXP/milestone_$n/${NAME}_image.npz" ] || { echo "error: $EXP/milestone_$n: run '$0 ship $VARIANT' first" >&2; exit 2; }
        models_with "$EXP/milestone_$n" "$OUT/models_$NAME${SUFFIX}_milestone_$n"
        eval_behind "$OUT/models_$NAME${SUFFIX}_milestone_$n" "$OUT/eval/milestone_$n$SUFFIX" \
            "$OUT/milestone_${n}_$NAME$SUFFIX.json"
    done
}

case ${1:-} in
    train) step_train ;;
    ship) step_ship ;;
    eval) step_eval ;;
    milestones) step_milestones ;;
    all) step_train; step_ship; step_eval ;;
    *) echo "usage: $0 train|ship|eval|milestones|all [full|nolstm|fixed]" >&2; exit 2 ;;
esac
