#!/usr/bin/env bash
# Regenerate docs/report (the project's current results of the paper's experiment) in one command:
#   bash benchmarks/paper_report.sh
# Resumable: cells already in results/paper are reused; delete results/paper to recompute everything.
set -euo pipefail
cd "$(dirname "$0")/.."
ckf-pin sweep experiments/paper.toml --output results/paper
ckf-pin report results/paper --output docs/report --mode smoothed --force
ckf-pin report results/paper --output docs/report/causal --mode causal --force
