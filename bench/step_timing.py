"""The 4x2 pipeline step and the 4x2 loop latency alone (``standoff-gcs bench``'s figures for
one case, in a minute or two instead of the whole bench), as JSON on stdout.

    python bench/step_timing.py LABEL [--no-loop]

Runs :func:`gcs.tools.bench.bench_case` on the generated 4x2 mission (the whole 1300 s mission,
5 noise-filtered replays, pinned to one CPU; each replay also with the numpy reference in place
of the compiled kernels), :func:`gcs.tools.bench.bench_throughput` (evaluate's closed-loop runs
per second on that one CPU: 2 whole paper-4uav runs) and :func:`gcs.tools.bench.bench_loop` on
4x2 only (1200 mission s, 401 steps; ``phases``: wall and CPU per phase of the latency,
:mod:`gcs.daemon.phases`). Run it with ``PYTHONPATH`` set to another tree (e.g. a
``git archive`` of an older revision) to time that tree with the same script;
bench/grid_timing.sh does so.
"""

from __future__ import annotations

import json
import os
import sys

import gcs.tools.bench as bench


def main(label: str, loop: bool) -> None:
    out: dict[str, object] = {"label": label, "load_avg_start": os.getloadavg()}
    with bench.pinned_cpu(True):
        case = bench.bench_case(4, 2, 433, 10, replays=5)
        if hasattr(bench, "bench_throughput"):  # (older trees lack it)
            out["throughput"] = bench.bench_throughput(2, None)
    out["case"] = {k: v for k, v in case.items() if k != "stages_p99"}
    if loop:
        # 1200 mission s: 401 steps (a p99 of 81 steps is its second-largest); per phase too
        bench.LOOP_CASES = ((4, 2, 20.0, 1200.0),)  # type: ignore[assignment]
        out["loop"] = bench.bench_loop(10, pin=True)
    out["load_avg_end"] = os.getloadavg()
    print(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "this tree", "--no-loop" not in sys.argv)
