#!/usr/bin/env bash
# do-mpc on its own CSTR example: nominal and robust (multi-stage) MPC, closed loop on five plants.
# Usage: compare/do_mpc/run.sh [--steps N] [--plants nominal|all] [--out PATH] [--ours OURS.json]
# Creates compare/do_mpc/.venv with the pinned requirements, writes out/do_mpc.json,
# then prints the table and draws out/compare.svg (with --ours, our controller's JSON too).
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
# shellcheck source=../venv.sh
. "$here/../venv.sh"

# Split our own --ours flag off; the rest goes to the do-mpc run.
ours=()
args=()
out="$here/out/do_mpc.json"
while [ $# -gt 0 ]; do
    case "$1" in
        --ours) ours=(--ours "$2"); shift 2 ;;
        --ours=*) ours=(--ours "${1#--ours=}"); shift ;;
        --out) out="$2"; args+=("$1" "$2"); shift 2 ;;
        --out=*) out="${1#--out=}"; args+=("$1"); shift ;;
        *) args+=("$1"); shift ;;
    esac
done

export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
start=$(date +%s)
"$venv/bin/python" "$here/cstr_do_mpc.py" "${args[@]}"
echo "do-mpc run: $(( $(date +%s) - start )) s"
"$venv/bin/python" "$here/compare.py" "$out" "${ours[@]}" --fig "$(dirname "$out")/compare.svg"
