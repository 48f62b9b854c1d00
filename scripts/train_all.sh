#!/usr/bin/env bash
# Background training driver for every shipped model (CPU only).
#
#   nohup scripts/train_all.sh > out/train_logs/driver.out 2>&1 &
#
# Two queues run side by side (this machine has 2 cores; each training uses
# one torch thread), each training logging to out/train_logs/<name>.log and
# checkpointing to models/<name>.ckpt/ (resume: rerun this script; a command
# passes --resume when its checkpoint exists, since `train --resume` with
# nothing to resume exits 2). The LSTM predictor (models/lstm.pt) is trained
# by `armreflex train lstm` on its own.
#
# Budgets are learning (RL) steps, as `--steps` counts them: every SAC/DDPG
# run first does its 10,000 warm-start steps ([warmstart] prefill_steps),
# then this many learning steps. They are set here so that a fair ablation
# gets one budget: FULL_STEPS for the full SAC layer (it also keeps a copy at
# ABL_STEPS, see local.toml's [run] milestones), ABL_STEPS for every ablation
# and for DDPG (10k learning + 10k warm start = the shipped ablations' 20k
# env steps). GLOBAL_STEPS is PPO's (no warm start).
set -u
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
LOGS=out/train_logs
mkdir -p "$LOGS"
FULL_STEPS=${FULL_STEPS:-140000}
ABL_STEPS=${ABL_STEPS:-10000}
GLOBAL_STEPS=${GLOBAL_STEPS:-300000}
FULL_CONFIG=${FULL_CONFIG:-training/configs/local.toml}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1

run() {  # run NAME ARGS... : one training of models/NAME.zip, logged
    local name=$1; shift
    local resume=()
    [ -f "models/$name.ckpt/model.zip" ] && resume=(--resume)
    echo "$(date -u +%FT%TZ) start $name: armreflex train $* ${resume[*]}" >> "$LOGS/driver.log"
    "$PY" -m armreflex.training.cli "$@" --out "models/$name.zip" "${resume[@]}" --no-progress \
        > "$LOGS/$name.log" 2>&1
    echo "$(date -u +%FT%TZ) end   $name: rc=$?" >> "$LOGS/driver.log"
}

queue_a() {
    run local_sac local --config "$FULL_CONFIG" --steps "$FULL_STEPS"
    run local_sac_fixed local --variant fixed --steps "$ABL_STEPS"
}

queue_b() {
    run global_ppo global --steps "$GLOBAL_STEPS"
    run local_sac_nolstm local --variant nolstm --steps "$ABL_STEPS"
    run sac_only local --variant sac_only --steps "$ABL_STEPS"
    run ddpg ddpg --steps "$ABL_STEPS"
}

case "${1:-all}" in
    a) queue_a ;;
    b) queue_b ;;
    all) queue_a & queue_b & wait ;;
    *) echo "usage: $0 [a|b|all]" >&2; exit 2 ;;
esac
