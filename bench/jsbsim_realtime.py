"""How many JSBSim UAVs (``--airframe jsbsim``) one core flies in real time.

Steps S aircraft of the paper's fleet (copies of its four UAVs) through ``--seconds`` of
simulated time at the emulator's substep and prints, per UAV count, the wall time and the
process's CPU time with the real-time factor of each; the UAVs one core keeps in real time is
S x (simulated / CPU seconds) at the largest S measured. On a shared machine the wall time says
how loaded it is; the CPU time is the cost.

    python bench/jsbsim_realtime.py --counts 4,16,64 --seconds 30
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

from gcs.mission_file import load_mission
from sim_vehicles.jsbsim_airframe import JsbsimAirframe


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mission", default="missions/paper-4uav.yaml")
    ap.add_argument("--counts", default="4,16,64")
    ap.add_argument("--seconds", type=float, default=30.0)
    a = ap.parse_args()
    m = load_mission(a.mission)
    for n in (int(x) for x in a.counts.split(",")):
        uavs = tuple(
            replace(m.uavs[i % m.n_uavs], name=f"u{i}", sysid=1 + i % 255) for i in range(n)
        )
        af = JsbsimAirframe(uavs)
        af.set_commands(af.heading_rad + 1.0, 40.0, af.position_m[:, 2] + 50.0)
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(int(a.seconds / 3.0)):
            af.step(3.0)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        print(
            f"{n:4d} UAVs: {a.seconds:g} s simulated in {wall:6.2f} s wall "
            f"(x{a.seconds / wall:6.1f}), {cpu:6.2f} s CPU (x{a.seconds / cpu:6.1f}) -> "
            f"{n * a.seconds / cpu:6.0f} UAVs in real time on one core",
            flush=True,
        )


if __name__ == "__main__":
    main()
