#!/usr/bin/env bash
# Stage 2 with other settings (an experiment, not shipped): each experiment config resumes a
# copy of one stage-1 checkpoint (the run's last checkpoint at 400k learning steps, replay
# buffer included) for stage 2's 50k learning steps, and is scored on the validation seeds
# as the shipped stage 2 was (scripts/validate_candidates.sh, 40 episodes per scene from
# seed 100000, float backend).
#
#   experiments/stage2_knobs.sh RUN.ckpt [NAME ...]     # NAME: alpha10 alpha0 gain1 (default all)
#
# RUN.ckpt: a stage-1 run stopped at its 400k end, e.g. the folder that
#   armreflex train local --config training/configs/local.toml --seed 0 --steps 400000 \
#       --out out/stage1/local_sac.zip
# leaves (out/stage1/local_sac.ckpt). Each experiment NAME trains
# experiments/configs/local_s2_NAME.toml under out/stage2_knobs/NAME/ (its log there) and
# prints its validation row; the same checkpoint and config give the same row.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
[[ $# -ge 1 ]] || { echo "usage: $0 RUN.ckpt [NAME ...]" >&2; exit 2; }
src=$1; shift
names=("$@")
[[ ${#names[@]} -gt 0 ]] || names=(alpha10 alpha0 gain1)
[[ -f $src/state.json && -f $src/model.zip ]] || {
  echo "error: $src: not a resumable checkpoint folder (no state.json and model.zip)" >&2; exit 2; }
read -r steps seed < <("$PY" -c "import json,sys; s=json.load(open(sys.argv[1]));\
print(s.get('learning_steps', -1), s.get('seed', 0))" "$src/state.json")
[[ $steps == 400000 ]] || {
  echo "error: $src/state.json: learning_steps=$steps, stage 2 starts from a 400000 checkpoint" >&2
  exit 2; }
for name in "${names[@]}"; do
  [[ -f experiments/configs/local_s2_$name.toml ]] || {
    echo "error: $name: no config experiments/configs/local_s2_$name.toml" >&2; exit 2; }
done
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
models=()
for name in "${names[@]}"; do
  dst=out/stage2_knobs/$name
  rm -rf "$dst" && mkdir -p "$dst"
  cp -r "$src" "$dst/local_sac.ckpt"
  echo "$(date -u +%T) $name: stage 2 from $src (seed $seed)" >&2
  "$PY" -m armreflex.training.cli local --config "experiments/configs/local_s2_$name.toml" \
    --seed "$seed" --steps 450000 --out "$dst/local_sac.zip" --resume --no-progress \
    > "$dst/train.log" 2>&1 || { echo "error: $name: training failed, see $dst/train.log" >&2; exit 1; }
  models+=("$dst/local_sac.zip")
done
for i in "${!names[@]}"; do  # the table's header once, then a row per experiment
  scripts/validate_candidates.sh --config "experiments/configs/local_s2_${names[$i]}.toml" \
    "${models[$i]}" | if [[ $i == 0 ]]; then cat; else tail -n 1; fi
done
