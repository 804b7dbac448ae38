#!/usr/bin/env bash
# The remaining ablations/baselines of the results table, one at a time (see scripts/train_and_ship.sh).
cd "$(dirname "$0")/.."
# A training still running (e.g. from an interrupted queue) finishes first: never two at once.
while pgrep -f "skillformer_ros.train_cli" > /dev/null; do sleep 10; done
for stem in cpu_blind_cube_search_vision_only cpu_lamp_replacement_no_events cpu_bottle_capping_no_events \
            cpu_bottle_capping_film cpu_blind_cube_search_film cpu_lamp_replacement_no_tactile_no_events \
            cpu_bottle_capping_no_tactile_no_events cpu_blind_cube_search_no_tactile_no_events \
            cpu_blind_cube_search_k1 rewind_lamp_replacement rewind_bottle_capping rewind_blind_cube_search \
            cpu_lamp_replacement_h2 cpu_bottle_capping_h2 cpu_blind_cube_search_h2 \
            cpu_lamp_replacement_no_faf cpu_bottle_capping_no_faf cpu_blind_cube_search_no_faf; do
  if [ -f "checkpoints/$stem/config.json" ]; then echo "skip $stem"; continue; fi
  scripts/train_and_ship.sh "$stem" || echo "FAILED $stem"
done
