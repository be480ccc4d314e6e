#!/usr/bin/env bash
# The GPU check of issue #13 (scripts/benchmarks/gpu_check.py): the device tests, PER vs native PER vs Imp-PER
# on the Pong Nature CNN, and the sweep throughput, on one CUDA device, into one JSON file
# ($OUT/gpu_check.json, or --out PATH). The checkout's own code is put first on PYTHONPATH, so the
# package installed elsewhere is not the one measured. Without CUDA it stops at once (exit 2).
# It runs $PYTHON (default: python from PATH); the tests set it to their own interpreter.
#   scripts/benchmarks/gpu_check.sh [--out PATH] [--rounds N --updates N]   # on the GPU machine
#   scripts/benchmarks/gpu_check.sh --device cpu --quick --task cartpole --out /tmp/dry.json   # CPU dry run
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
export PYTHONPATH="$root${PYTHONPATH:+:$PYTHONPATH}"
cd "$root"
exec "${PYTHON:-python}" scripts/benchmarks/gpu_check.py "$@"
