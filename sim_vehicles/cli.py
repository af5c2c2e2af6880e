"""``standoff-sim``: the emulated fleet on MAVLink (see :mod:`sim_vehicles.fleet`).

Example::

    standoff-sim --mission missions/paper-4uav.yaml --gcs udpout:127.0.0.1:14550 --speedup 10

Watch it in MAVProxy (each UAV is its own system)::

    mavproxy.py --master=udpin:127.0.0.1:14550 --console --map
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import sys
import time
from collections.abc import Sequence

from gcs.dialect import mavlink as mav
from gcs.link.url import mavlink_url_arg
from gcs.logs import add_logging_arguments, configure_from_args
from gcs.mission import AUTOPILOTS, with_wind
from gcs.mission_file import MissionError, load_mission
from gcs.version import package_version
from sim_vehicles.airframe import AIRFRAMES
from sim_vehicles.clocks import add_clock_arguments, clock_options
from sim_vehicles.fleet import (
    EmulatedFleet,
    FleetConfig,
    add_fault_arguments,
    fault_options,
    install_signal_handlers,
)

log = logging.getLogger("sim_vehicles.cli")  # also when run as __main__


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="standoff-sim",
        description="Emulated fixed-wing fleet with bearing-only sensors, on MAVLink 2.",
    )
    p.add_argument("--version", action="version", version=f"%(prog)s {package_version()}")
    p.add_argument("--mission", required=True, help="mission YAML (with its truth section)")
    p.add_argument(
        "--gcs",
        required=True,
        type=mavlink_url_arg,
        help="ground station endpoint, e.g. udpout:127.0.0.1:14550",
    )
    p.add_argument("--speedup", type=float, default=1.0, help="simulated/wall time (<= 0: max)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the sensor noise")
    p.add_argument(
        "--noise-deg", type=float, default=None, help="override every sensor's sigma (deg)"
    )
    p.add_argument("--truth-log", default=None, help="write the true states here (npz)")
    p.add_argument(
        "--duration", type=float, default=None, help="mission seconds (default: mission's)"
    )
    p.add_argument(
        "--gcs-timeout", type=float, default=5.0, help="GCS failsafe after S wall seconds"
    )
    p.add_argument(
        "--lockstep",
        action="store_true",
        help="hold the clock at each step until the GCS's setpoints arrived (like SITL lockstep)",
    )
    p.add_argument("--lockstep-timeout", type=float, default=1.0, help="wall seconds per step")
    p.add_argument(
        "--cpus",
        default=None,
        metavar="LIST",
        help="run on these CPUs only (comma-separated; the loop bench keeps the emulator off "
        "the daemon's CPU, as vehicles are other machines)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument(
        "--airframe",
        choices=AIRFRAMES,
        default="kinematic",
        help="how the UAVs respond to their setpoints: the mission's kinematic model, or "
        "ArduPlane in GUIDED (bank-to-turn, P heading loop, TECS; see sim_vehicles.airframe)",
    )
    p.add_argument(
        "--autopilot",
        choices=AUTOPILOTS,
        default=None,
        help="mimic this autopilot on every UAV (heartbeat, modes, commands, parameters); "
        "default: each UAV's own 'autopilot' key (ardupilot)",
    )
    p.add_argument(
        "--sensors-only",
        action="store_true",
        help="emulate only the targets and the bearing sensors; the vehicles are real "
        "autopilots heard on --vehicles (see sim_vehicles.sensors_only)",
    )
    p.add_argument(
        "--vehicles",
        nargs="+",
        metavar="ENDPOINT",
        type=mavlink_url_arg,
        default=None,
        help="with --sensors-only: MAVLink endpoints where the autopilots can be heard, "
        "e.g. udpin:127.0.0.1:14560",
    )
    p.add_argument(
        "--wind-mps", type=float, default=None, help="steady wind speed (m/s; default: mission's)"
    )
    p.add_argument(
        "--wind-from-deg",
        type=float,
        default=None,
        help="compass direction the wind blows FROM (deg; default: the mission's)",
    )
    add_fault_arguments(p)
    add_clock_arguments(p)
    add_logging_arguments(p)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(list(argv) if argv is not None else None)
    configure_from_args(args)
    if args.vehicles is not None and not args.sensors_only:
        parser.error("--vehicles needs --sensors-only (the full emulator flies its own vehicles)")
    if args.sensors_only and not args.vehicles:
        parser.error("--sensors-only needs --vehicles ENDPOINT [ENDPOINT ...]")
    try:
        mission = load_mission(args.mission, include_truth=True)
    except MissionError as exc:  # the one place the emulator's command reports a mission error
        log.error("%s", exc)
        return 2
    if mission.truth is None:
        log.error("%s: the emulator needs the mission's truth section", args.mission)
        return 2
    try:
        mission = with_wind(mission, args.wind_mps, args.wind_from_deg)
    except ValueError as exc:
        print(f"standoff-sim: {exc}", file=sys.stderr)
        return 2
    if args.cpus is not None:
        try:
            os.sched_setaffinity(0, {int(c) for c in str(args.cpus).split(",")})
        except (AttributeError, ValueError, OSError) as exc:
            log.error("standoff-sim: --cpus %s: %s", args.cpus, exc)
            return 2
    if args.sensors_only:
        from sim_vehicles.sensors_only import run_from_args

        return run_from_args(args, mission)
    try:
        faults = fault_options(args, mission)
        faults.update(clock_options(args, mission.n_uavs))
    except ValueError as exc:
        log.error("standoff-sim: %s", exc)
        return 2
    cfg = FleetConfig(
        gcs_url=args.gcs,
        seed=args.seed,
        noise_sigma_rad=None if args.noise_deg is None else math.radians(args.noise_deg),
        speedup=args.speedup,
        duration_s=args.duration,
        truth_log=args.truth_log,
        gcs_timeout_s=args.gcs_timeout,
        lockstep=args.lockstep,
        lockstep_timeout_s=args.lockstep_timeout,
        airframe=args.airframe,
        autopilot=args.autopilot,
        **faults,
    )
    try:
        fleet = EmulatedFleet(mission, cfg)
    except (ValueError, OSError) as exc:
        log.error("standoff-sim: %s", exc)
        return 2
    install_signal_handlers(fleet.stop)
    last = [0.0]

    def progress(k: int, t: float) -> None:
        now = time.monotonic()
        if not args.quiet and now - last[0] >= 5.0:
            last[0] = now
            log.info("sim t=%.0f s step %d/%d", t, k, fleet.n_steps, extra={"t_s": float(t)})

    fleet.on_step = progress
    if not args.quiet:
        ids = ", ".join(str(v.sysid) for v in fleet.vehicles)
        log.info("standoff-sim: %s, systems %s -> %s", mission.name, ids, args.gcs)
    try:
        steps = fleet.run()
    finally:
        fleet.close()
    if not args.quiet:
        log.info(
            "standoff-sim: done, %d steps, counters %s, link %s",
            steps,
            dict(fleet.counters),
            fleet.link_counters(),
            extra={"steps": int(steps)},
        )
        for v in fleet.vehicles:
            ap = v.autopilot
            acks = {
                mav.enums["MAV_RESULT"][r].name.removeprefix("MAV_RESULT_"): n
                for r, n in sorted(ap.acks.items())
            }
            log.info(
                "standoff-sim: system %d %s in %s: ACKs sent %s",
                v.sysid,
                ap.name,
                ap.mode_name,
                acks,
                extra={"sysid": int(v.sysid)},
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
