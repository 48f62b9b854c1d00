#!/usr/bin/env bash
# Background training driver for every shipped model (CPU only), resumable.
#
#   nohup scripts/train_all.sh > out/train_logs/driver.out 2>&1 &
#   kill -TERM <pid of a training>        # stops it with its checkpoint kept
#
# Two queues run side by side (this machine has 2 cores), each training logging
# to out/train_logs/<name>.log and checkpointing to models/<name>.ckpt/. Rerun
# the script to resume: a command passes --resume when its checkpoint exists
# (`train --resume` with nothing to resume exits 2), and a model whose
# checkpoint has reached its budget is exported without more steps.
#
# Budgets are learning (RL) steps, as `--steps` counts them, after each SAC/DDPG
# run's warm start ([warmstart] prefill_steps). Every local-layer model gets the
# same budget (STEPS) and the same settings (the ablation configs are local.toml
# plus their one change, `base = "local.toml"`): the full SAC layer and SAC-only
# for each seed in SEEDS (seed 0 -> models/<name>.zip, the shipped one; seed K ->
# models/seeds/<name>_seed<K>.zip), the no-LSTM and fixed-weight ablations and
# DDPG for seed 0. The LSTM predictor (models/lstm.pt, `armreflex train lstm`)
# and the PPO global layer (GLOBAL=1) are trained first when asked.
#
# Each SAC/DDPG run has two stages. Stage 1 (its config, STEPS = 400k learning steps) learns
# behind the earlier prior, the APF goal fade at 0.1 m (the config's [env] apf_goal_fade_m);
# stage 2 (training/configs/finetune/<config>, to FT_STEPS = 450k) resumes the same run behind
# the deployed prior (sw.apf.APFGains, goal fade 0.3 m). FT_STEPS=0 stops after stage 1. The
# shipped SAC local-layer models and DDPG are each run's SHIP_AT milestone (450k, stage 2's
# end): `armreflex train ship` installs its model_<SHIP_AT>.zip as models/<name>.zip with its
# manifest entry (SHIP_AT=400000 FT_STEPS=0 reproduces the set before stage 2, SHIP_AT=0
# keeps each run's last model).
#
# `scripts/train_all.sh distill` runs the DAgger distillation of the reflex planner's student
# (`armreflex train distill`, both cores: DISTILL_WORKERS labelling processes): the shipped
# student from the mpc teacher, seed 0, and its 100 Hz model (models/reflex_100hz.npz, the one
# `--planner reflex --decision-hz 100` takes); DISTILL=all then the student of the oracle teacher,
# the no-LSTM and goal-only ablations and seeds 1 and 2 (models/seeds/reflex_seed<K>.npz),
# each at the same budget. Rerun it to resume: each run goes on after its last round.
set -u
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
LOGS=out/train_logs
mkdir -p "$LOGS" models/seeds
STEPS=${STEPS:-400000}
SEEDS=${SEEDS:-"0 1 2"}
GLOBAL=${GLOBAL:-0}
GLOBAL_STEPS=${GLOBAL_STEPS:-300000}
FT_STEPS=${FT_STEPS:-450000}
SHIP_AT=${SHIP_AT:-450000}
CONFIGS=training/configs
DISTILL=${DISTILL:-shipped}
DISTILL_WORKERS=${DISTILL_WORKERS:-2}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1

run() {  # run OUT TARGET ARGS... : one training of OUT (.zip, or a distilled .npz), logged
    local out=$1; shift
    local name checkpoint
    case $out in  # what exists once the run has a checkpoint to resume from
        *.npz) name=$(basename "$out" .npz) checkpoint=${out%.npz}.distill/state.json ;;
        *) name=$(basename "$out" .zip) checkpoint=${out%.zip}.ckpt/model.zip ;;
    esac
    local resume=()
    [ -f "$checkpoint" ] && resume=(--resume)
    echo "$(date -u +%FT%TZ) start $name: armreflex train $* ${resume[*]}" >> "$LOGS/driver.log"
    "$PY" -m armreflex.training.cli "$@" --out "$out" "${resume[@]}" --no-progress \
        >> "$LOGS/$name.log" 2>&1
    echo "$(date -u +%FT%TZ) end   $name: rc=$?" >> "$LOGS/driver.log"
}

ship() {  # ship OUT CONFIG : install the run's SHIP_AT milestone as OUT
    local ckpt=${1%.zip}.ckpt
    [ "$SHIP_AT" = 0 ] && return
    if [ -f "$ckpt/model_$SHIP_AT.zip" ]; then
        "$PY" -m armreflex.training.cli ship "$ckpt" --steps "$SHIP_AT" --config "$2" \
            --out "$1" >> "$LOGS/driver.log" 2>&1
        echo "$(date -u +%FT%TZ) ship  $(basename "$1" .zip) at $SHIP_AT: rc=$?" >> "$LOGS/driver.log"
    else
        echo "$(date -u +%FT%TZ) ship  $(basename "$1" .zip): no milestone at $SHIP_AT" \
            >> "$LOGS/driver.log"
    fi
}

staged() {  # staged TARGET OUT CONFIG ARGS... : stage 1, stage 2, then the milestone shipped
    local target=$1 out=$2 config=$3; shift 3
    # with a stage 2 to come, a stage 1 whose milestone exists is done: rerunning it would
    # only export the (later) checkpoint under the stage-1 config before stage 2 does again
    if [ "$FT_STEPS" = 0 ] || [ ! -f "${out%.zip}.ckpt/model_$STEPS.zip" ]; then
        run "$out" "$target" --config "$config" --steps "$STEPS" "$@"
    fi
    if [ "$FT_STEPS" != 0 ]; then
        config="$CONFIGS/finetune/$(basename "$config")"
        run "$out" "$target" --config "$config" --steps "$FT_STEPS" "$@"
    fi
    ship "$out" "$config"
}

out_for() {  # out_for NAME SEED
    if [ "$2" = 0 ]; then echo "models/$1.zip"; else echo "models/seeds/$1_seed$2.zip"; fi
}

queue_a() {
    [ "$GLOBAL" = 1 ] && run models/global_ppo.zip global --steps "$GLOBAL_STEPS"
    for seed in $SEEDS; do
        staged local "$(out_for local_sac "$seed")" "$CONFIGS/local.toml" --seed "$seed"
    done
    staged local models/local_sac_fixed.zip "$CONFIGS/local_fixed.toml"
}

queue_b() {
    for seed in $SEEDS; do
        staged local "$(out_for sac_only "$seed")" "$CONFIGS/sac_only.toml" --seed "$seed"
    done
    staged local models/local_sac_nolstm.zip "$CONFIGS/local_nolstm.toml"
    staged ddpg models/ddpg.zip "$CONFIGS/ddpg.toml"
}

distill() {  # distill OUT TEACHER CONFIG SEED : one DAgger run, resumed where it stopped
    run "$1" distill --teacher "$2" --config "$3" --seed "$4" --workers "$DISTILL_WORKERS"
}

queue_distill() {  # the shipped student; DISTILL=all adds its other teacher, ablations, seeds
    distill models/reflex.npz mpc "$CONFIGS/distill.toml" 0
    distill models/reflex_100hz.npz mpc "$CONFIGS/distill_100hz.toml" 0
    [ "$DISTILL" = all ] || return 0
    distill models/reflex_oracle.npz mpc-oracle "$CONFIGS/distill.toml" 0
    distill models/reflex_nolstm.npz mpc "$CONFIGS/distill_nolstm.toml" 0
    distill models/reflex_goal.npz mpc "$CONFIGS/distill_goal.toml" 0
    for seed in 1 2; do
        distill "models/seeds/reflex_seed$seed.npz" mpc "$CONFIGS/distill.toml" "$seed"
    done
}

case "${1:-all}" in
    a) queue_a ;;
    b) queue_b ;;
    all) queue_a & queue_b & wait ;;
    distill) queue_distill ;;
    *) echo "usage: $0 [a|b|all|distill]" >&2; exit 2 ;;
esac
