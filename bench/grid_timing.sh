#!/usr/bin/env bash
# The README's paper-4uav grid timed before (a given revision) and after (this tree), then the
# same grid through a Dask LocalCluster, back to back on this machine, with the cells compared.
#
#   bench/grid_timing.sh [RUNS] [BEFORE_REV] [WORKERS]     (defaults: 50 c94d78b 2)
#
# RUNS 50 is the README's full grid (4 noise levels x 3 alphas, plus the true-trajectory runs).
# Results go to $OUT (default /tmp/standoff-grid-timing): before.json, after.json, local.json
# (each with its runs journal) and report.txt. The before tree is a `git archive` of BEFORE_REV
# run through PYTHONPATH with this venv's packages; both run from $OUT so that neither tree is
# picked up from the working directory. Load averages are printed beside each wall time: on a
# shared machine compare only runs made back to back. GRID_EXTRA adds evaluate options (e.g.
# "--steps 20" for a smoke test), BEFORE_EXTRA options for the before run only (e.g. "--guidance
# paper" where the before tree's default is the ring), NICE a niceness for the three runs. Each
# tree first flies one short untimed run, so that numba's compile cache of the freshly extracted
# before tree is not counted in its wall time.
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"
runs="${1:-50}"
before_rev="${2:-c94d78b}"
workers="${3:-2}"
out="${OUT:-/tmp/standoff-grid-timing}"
py="${PY:-$repo/.venv/bin/python}"  # the interpreter (its packages serve both trees)
mkdir -p "$out"
rm -rf "$out/before-tree"
mkdir -p "$out/before-tree"
git -C "$repo" archive "$before_rev" | tar -x -C "$out/before-tree"
grid=(evaluate --mission "$repo/missions/paper-4uav.yaml" --runs "$runs"
      --noise-deg 0,0.5,1,2 --alpha 1,0.9,0.8 --seed 1 --workers "$workers")
cd "$out"
report="$out/report.txt"
: >"$report"
run() {  # name, PYTHONPATH, extra args...
    local name="$1" path="$2"
    shift 2
    rm -f "$out/$name.json" "$out/$name.runs.jsonl"
    echo "== $name: $(uptime)" | tee -a "$report"
    local t0 t1
    t0=$(date +%s.%N)
    # shellcheck disable=SC2086  # GRID_EXTRA is a list of options
    PYTHONPATH="$path" nice -n "${NICE:-0}" "$py" -m gcs.cli "${grid[@]}" \
        --json "$out/$name.json" ${GRID_EXTRA:-} "$@" >"$out/$name.txt" 2>&1
    t1=$(date +%s.%N)
    echo "   $name wall $("$py" -c "print(round($t1 - $t0, 1))") s" \
        "(load after: $(cut -d' ' -f1-3 /proc/loadavg))" | tee -a "$report"
}
warm() {  # PYTHONPATH: one short run, untimed (fills the tree's numba cache)
    PYTHONPATH="$1" "$py" -m gcs.cli evaluate --mission "$repo/missions/paper-4uav.yaml" \
        --runs 1 --noise-deg 0 --alpha 1 --steps 5 --workers 1 >/dev/null 2>&1 || true
}
warm "$out/before-tree"
warm "$repo"
# shellcheck disable=SC2086  # BEFORE_EXTRA is a list of options
run before "$out/before-tree" ${BEFORE_EXTRA:-}
run after "$repo" --guidance paper   # the paper's guidance (Table 3; the before tree's default)
run local "$repo" --scheduler local --guidance paper
{
    echo "== after vs before"
    "$py" "$repo/bench/grid_compare.py" "$out/before.json" "$out/after.json"
    echo "== local vs after"
    "$py" "$repo/bench/grid_compare.py" "$out/after.json" "$out/local.json"
} | tee -a "$report"
