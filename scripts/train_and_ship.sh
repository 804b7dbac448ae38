#!/usr/bin/env bash
# Train shipped configs one after another and copy each final model to checkpoints/<config>/.
# Usage: scripts/train_and_ship.sh CONFIG_STEM...   (e.g. cpu_lamp_replacement cpu_bottle_capping)
#        TRAIN_ARGS="--set samples_per_epoch=1536" scripts/train_and_ship.sh ...   (extra skillformer-train args)
#        SHIP_ONLY=1 scripts/train_and_ship.sh STEM    (copy an already finished run)
#        SHIP_ONLY=1 RUN_SUFFIX=_q3 scripts/train_and_ship.sh STEM   (... from artifacts/runs/STEM_q3)
# Runs strictly sequentially: two trainings at once on 2 cores thrash OpenMP and are ~10x slower.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/.." && pwd)
PY="$ROOT/.venv/bin/python"
mkdir -p "$ROOT/artifacts/logs" "$ROOT/checkpoints"
for stem in "$@"; do
  log="$ROOT/artifacts/logs/train_${stem}.log"
  echo "[$(date +%T)] training $stem (log: $log)"
  start=$(date +%s)
  if [ -z "${SHIP_ONLY:-}" ]; then
    # shellcheck disable=SC2086
    "$PY" -m skillformer_ros.train_cli --config "$ROOT/config/train/${stem}.yaml" --overwrite ${TRAIN_ARGS:-} > "$log" 2>&1
  fi
  end=$(date +%s)
  run="$ROOT/artifacts/runs/${stem}${RUN_SUFFIX:-}"
  latest=$(cat "$run/checkpoints/LATEST")
  rm -rf "$ROOT/checkpoints/${stem}.tmp"
  cp -r "$run/checkpoints/$latest/model" "$ROOT/checkpoints/${stem}.tmp"
  if [ -n "${SHIP_ONLY:-}" ]; then start=$(stat -c %Y "$run/config.yaml"); end=$(stat -c %Y "$run/checkpoints/$latest"); fi
  printf '{"config": "%s", "train_seconds": %d, "step": "%s", "train_args": "%s"}\n' "$stem" $((end - start)) "$latest" "${TRAIN_ARGS:-}" \
    > "$ROOT/checkpoints/${stem}.tmp/train_cost.json"
  rm -rf "$ROOT/checkpoints/${stem}"
  mv "$ROOT/checkpoints/${stem}.tmp" "$ROOT/checkpoints/${stem}"
  echo "[$(date +%T)] $stem done in $((end - start)) s -> checkpoints/${stem}"
done
