#!/usr/bin/env bash
# Score local-layer candidates on validation seeds, as the shipped local_sac was chosen:
# each SB3 zip (a run's output, checkpoint model.zip or milestone model_<steps>.zip) is
# exported with `armreflex train export` into a copy of models/, then `armreflex eval
# --planner hrl --backend float` runs EPISODES episodes (default 40) from seed 100000 on
# each scene (validation seeds: disjoint from the bench's 1000+ and training's 1e6+).
#
#   scripts/validate_candidates.sh [--config CFG] [--episodes N] MODEL.zip ...
#
# Prints one Markdown row per candidate (success / moving-arm collisions per scene) and
# keeps the JSON of every evaluation under out/candidates/.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=.venv/bin
CONFIG=training/configs/local.toml
EPISODES=40
SCENES=(static dynamic-fast cluttered goal-blocked)
while [[ $# -gt 0 && $1 == --* ]]; do
  case $1 in
    --config) CONFIG=$2; shift 2 ;;
    --episodes) EPISODES=$2; shift 2 ;;
    *) echo "error: unknown option $1" >&2; exit 2 ;;
  esac
done
if [[ $# -eq 0 ]]; then
  echo "error: give at least one MODEL.zip" >&2; exit 2
fi
for model in "$@"; do
  if [[ ! -f $model && -f ${model%.zip}.npz ]]; then  # a shipped model: no SB3 zip is kept
    echo "error: $model: no such model file (the repository keeps only its policy" \
      "${model%.zip}.npz; retrain it with scripts/train_all.sh, see docs/training.md)" >&2
    exit 2
  fi
  [[ -f $model ]] || { echo "error: $model: no such model file" >&2; exit 2; }
done
printf '| candidate |'; printf ' %s |' "${SCENES[@]}"; printf '\n|---|'
printf -- '---|%.0s' "${SCENES[@]}"; printf '\n'
for model in "$@"; do
  tag=$(echo "$model" | tr '/' '_' | sed 's/\.zip$//')
  dir=out/candidates/$tag
  rm -rf "$dir" && mkdir -p "$dir"
  cp models/*.npz models/*.json models/lstm.pt "$dir"/
  "$BIN"/armreflex train export "$model" --config "$CONFIG" --out "$dir/local_sac.npz" >/dev/null
  row="| $model |"
  for scene in "${SCENES[@]}"; do
    "$BIN"/armreflex eval --planner hrl --backend float --models "$dir" --scene "$scene" \
      --episodes "$EPISODES" --seed 100000 --workers 2 --quiet --json "$dir/$scene.json" >/dev/null
    row+=$("$BIN"/python -c "import json,sys; a=json.load(open(sys.argv[1]))['aggregate'];\
print(f\" {100*a['success_rate']:.1f} / {100*a['collision_moving_rate']:.1f} % |\", end='')" \
      "$dir/$scene.json")
  done
  echo "$row"
done
