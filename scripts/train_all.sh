#!/usr/bin/env bash
# Background training driver for every shipped model (CPU only).
#
#   nohup scripts/train_all.sh > out/train_logs/driver.out 2>&1 &
#
# Two queues run side by side (this machine has 2 cores; each training uses
# one torch thread), each training logging to out/train_logs/<name>.log and
# checkpointing to models/<name>.ckpt/ (resume: rerun this script, every
# command passes --resume). The LSTM predictor (models/lstm.pt) is trained by
# `armreflex train lstm` on its own; queue A waits for it when the full SAC
# config asks for the LSTM predictor.
#
# Budgets (env steps) are set here so that a fair ablation gets one budget:
# FULL_STEPS for the full SAC layer (it also keeps a copy at ABL_STEPS, see
# [run] milestones), ABL_STEPS for every ablation and for DDPG.
set -u
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
LOGS=out/train_logs
mkdir -p "$LOGS"
FULL_STEPS=${FULL_STEPS:-150000}
ABL_STEPS=${ABL_STEPS:-25000}
GLOBAL_STEPS=${GLOBAL_STEPS:-300000}
FULL_CONFIG=${FULL_CONFIG:-training/configs/local.toml}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1

run() {  # run NAME ARGS... : one training, logged
    local name=$1; shift
    echo "$(date -u +%FT%TZ) start $name: armreflex train $*" >> "$LOGS/driver.log"
    "$PY" -m armreflex.training.cli "$@" --resume --no-progress > "$LOGS/$name.log" 2>&1
    echo "$(date -u +%FT%TZ) end   $name: rc=$?" >> "$LOGS/driver.log"
}

queue_a() {
    run local_sac local --config "$FULL_CONFIG" --steps "$FULL_STEPS" --out models/local_sac.zip
    run local_sac_fixed local --variant fixed --steps "$ABL_STEPS" --out models/local_sac_fixed.zip
}

queue_b() {
    run global_ppo global --steps "$GLOBAL_STEPS" --out models/global_ppo.zip
    run local_sac_nolstm local --variant nolstm --steps "$ABL_STEPS" --out models/local_sac_nolstm.zip
    run sac_only local --variant sac_only --steps "$ABL_STEPS" --out models/sac_only.zip
    run ddpg ddpg --steps "$ABL_STEPS" --out models/ddpg.zip
}

case "${1:-all}" in
    a) queue_a ;;
    b) queue_b ;;
    all) queue_a & queue_b & wait ;;
    *) echo "usage: $0 [a|b|all]" >&2; exit 2 ;;
esac
