#!/usr/bin/env bash
# Retrains the two PPO models shipped in ncbf_gym/models/ (a thin call of the CLI).
# Each run: ncbf_gym/ACC-v0 with the shipped configs/ppo.yaml (150k steps, 4 envs, random
# lead, seed 0); about 80 s each on one CPU core. Needs the rl extra: pip install ".[rl]".
set -euo pipefail
cd "$(dirname "$0")/.."
ncbf-gym train --overwrite --filter none --out results/train/ppo        # PPO, no filter
ncbf-gym train --overwrite --filter ncbf --out results/train/ppo_ncbf   # PPO behind the default filter
for name in ppo ppo_ncbf; do
  cp "results/train/$name/model.zip" "ncbf_gym/models/$name.zip"
  cp "results/train/$name/config.yaml" "ncbf_gym/models/$name.yaml"
  cp "results/train/$name/train_summary.json" "ncbf_gym/models/$name.train_summary.json"
done
