#!/usr/bin/env bash
# Section V.B with CasADi + IPOPT: builds the problem, solves it from computed torque (exact
# Hessian, then limited-memory), prints K, iterations and wall times, writes results/*.json.
# Usage: compare/casadi_vb/run.sh [--repeats N] [--out PATH]
# Creates compare/casadi_vb/.venv with the pinned requirements on first use.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
# shellcheck source=../venv.sh
. "$here/../venv.sh"

# Single-threaded numerics, pinned to one core when taskset is available.
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 VECLIB_MAXIMUM_THREADS=1 \
    NUMEXPR_NUM_THREADS=1
pin=()
if command -v taskset >/dev/null 2>&1 && taskset -c 1 true 2>/dev/null; then
    pin=(taskset -c 1)
fi
exec "${pin[@]}" "$venv/bin/python" "$here/vb_ipopt.py" "$@"
