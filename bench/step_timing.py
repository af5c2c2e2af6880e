"""The 4x2 pipeline step and the 4x2 loop latency alone (``standoff-gcs bench``'s figures for
one case, in a minute or two instead of the whole bench), as JSON on stdout.

    python bench/step_timing.py LABEL [--no-loop] [--guidance paper|ring]

Runs :func:`gcs.tools.bench.bench_case` on the generated 4x2 mission (the whole 1300 s mission,
5 noise-filtered replays, pinned to one CPU; each replay also with the numpy reference in place
of the compiled kernels), :func:`gcs.tools.bench.bench_throughput` (evaluate's closed-loop runs
per second on that one CPU: 2 whole paper-4uav runs) and :func:`gcs.tools.bench.bench_loop` on
4x2 only (1200 mission s, 401 steps; ``phases``: wall and CPU per phase of the latency,
:mod:`gcs.daemon.phases`). Run it with ``PYTHONPATH`` set to another tree (e.g. a
``git archive`` of an older revision) to time that tree with the same script;
bench/grid_timing.sh does so. ``--guidance`` flies the step, throughput and loop cases with that
guidance law instead of the missions' own (in trees that take the option).
"""

from __future__ import annotations

import inspect
import json
import os
import sys

import gcs.tools.bench as bench


def main(label: str, loop: bool, guidance: str | None = None) -> None:
    out: dict[str, object] = {"label": label, "load_avg_start": os.getloadavg()}
    g = {} if guidance is None else {"guidance": guidance}
    if guidance is not None:
        out["guidance"] = guidance
    with bench.pinned_cpu(True):
        case = bench.bench_case(4, 2, 433, 10, replays=5, **g)
        if hasattr(bench, "bench_throughput"):  # (older trees lack it, or its guidance)
            takes = "guidance" in inspect.signature(bench.bench_throughput).parameters
            if takes or guidance is None:
                out["throughput"] = bench.bench_throughput(2, None, **g)
    out["case"] = {k: v for k, v in case.items() if k != "stages_p99"}
    if loop:
        # 1200 mission s: 401 steps (a p99 of 81 steps is its second-largest); per phase too
        bench.LOOP_CASES = ((4, 2, 20.0, 1200.0),)  # type: ignore[assignment]
        takes_g = "guidance" in inspect.signature(bench.bench_loop).parameters
        out["loop"] = bench.bench_loop(10, pin=True, **(g if takes_g else {}))
    out["load_avg_end"] = os.getloadavg()
    print(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    args = sys.argv[1:]
    guidance = args[args.index("--guidance") + 1] if "--guidance" in args else None
    label = args[0] if args and not args[0].startswith("--") else "this tree"
    main(label, "--no-loop" not in args, guidance)
