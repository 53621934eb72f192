#!/usr/bin/env bash
# Regenerates the benchmark table and pictures quoted in README.md (a thin call of the CLI):
# the default grid of configs/benchmark.yaml with the shipped PPO models.
set -euo pipefail
cd "$(dirname "$0")/.."
ncbf-gym benchmark --overwrite --out results/benchmark  # replaces an earlier run of this script
mkdir -p docs/img
cp results/benchmark/safety_performance.png docs/img/benchmark_safety_performance.png
cp results/benchmark/traces_brake.png docs/img/benchmark_traces_brake.png
