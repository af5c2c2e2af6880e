"""A third-party client against the emulator: MAVSDK 4.x (native binding, no mavsdk_server).

MAVSDK listens on ``udpin://`` and the emulated fleet (in a thread of this process) sends to it.
MAVSDK must discover every UAV as an autopilot system, read its position and heading through
the Telemetry plugin, and decode a BEARING_REPORT through MavlinkDirect with the dialect XML.
"""

from __future__ import annotations

import json
import math
import socket
import threading
from pathlib import Path
from typing import Any

import pytest
from support import wait_for

from gcs.dialect import xml_path
from gcs.frames import LocalFrame
from gcs.mission_file import load_mission
from sim_vehicles.fleet import EmulatedFleet, FleetConfig

MISSION = Path(__file__).resolve().parent.parent / "missions" / "paper-4uav.yaml"


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait(cond, timeout_s: float):  # type: ignore[no-untyped-def]
    return wait_for(cond, timeout_s, step_s=0.05)


def _finite(value, attr: str):  # type: ignore[no-untyped-def]
    return value if math.isfinite(getattr(value, attr)) else None


@pytest.fixture()
def sdk_and_fleet():  # type: ignore[no-untyped-def]
    from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk

    port = _free_udp_port()
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    result = sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
    assert result == ConnectionResult.SUCCESS, result
    mission = load_mission(MISSION, include_truth=True)
    fleet = EmulatedFleet(
        mission, FleetConfig(gcs_url=f"udpout:127.0.0.1:{port}", seed=3, speedup=1.0)
    )
    th = threading.Thread(target=fleet.run, daemon=True)
    th.start()
    try:
        yield sdk, fleet, mission
    finally:
        fleet.stop()
        th.join(5.0)
        fleet.close()
        sdk.destroy()


def test_mavsdk_discovers_every_uav_and_reads_position_and_heading(sdk_and_fleet) -> None:  # type: ignore[no-untyped-def]
    from mavsdk.plugins.telemetry.telemetry import Telemetry

    sdk, fleet, mission = sdk_and_fleet
    want = {int(u.sysid) for u in mission.uavs}

    def autopilots():  # type: ignore[no-untyped-def]
        systems = [s for s in sdk.get_systems() if s.has_autopilot()]
        return systems if {s.get_system_id() for s in systems} >= want else None

    systems = _wait(autopilots, 15.0)
    assert systems, f"MAVSDK saw {[s.get_system_id() for s in sdk.get_systems()]}"
    frame = LocalFrame(mission.origin)
    for system in systems:
        sysid = system.get_system_id()
        if sysid not in want:
            continue
        index = [int(u.sysid) for u in mission.uavs].index(sysid)
        tel = Telemetry(system)
        pos = _wait(lambda tel=tel: _finite(tel.position(), "latitude_deg"), 10.0)
        assert pos, f"no position for system {sysid}"
        true_lat, true_lon, _ = frame.to_geodetic(
            *map(float, fleet.world.kinematics.position_m[index])
        )
        # within ~100 m of where the emulated UAV is now (30 m/s, telemetry at 4 Hz)
        assert abs(pos.latitude_deg - true_lat) < 1e-3
        assert abs(pos.longitude_deg - true_lon) < 1.5e-3
        rel = pos.relative_altitude_m
        assert abs(rel - mission.uavs[index].position_m[2]) < 50.0
        hdg = _wait(lambda tel=tel: _finite(tel.heading(), "heading_deg"), 10.0)
        assert hdg, f"no heading for system {sysid}"
        # uncommanded, each UAV holds its start heading: psi = 0 (east) = compass 90 deg
        assert abs(hdg.heading_deg - 90.0) < 2.0


def test_mavsdk_mavlink_direct_decodes_bearing_report(sdk_and_fleet) -> None:  # type: ignore[no-untyped-def]
    from mavsdk.plugins.mavlink_direct.mavlink_direct import MavlinkDirect

    sdk, fleet, mission = sdk_and_fleet
    system = _wait(lambda: sdk.first_autopilot(1.0), 15.0)
    assert system is not None
    direct = MavlinkDirect(system)
    direct.load_custom_xml(xml_path().read_text())
    got: list[dict[str, Any]] = []
    lock = threading.Lock()

    def on_message(msg, _user) -> None:  # type: ignore[no-untyped-def]
        with lock:
            got.append(
                {"sys": msg.system_id, "comp": msg.component_id, **json.loads(msg.fields_json)}
            )

    handle = direct.subscribe_message("BEARING_REPORT", on_message)
    try:
        # a scan every dt = 3 s of simulated time (speedup 1)
        assert _wait(lambda: len(got) > 0, 15.0), "no BEARING_REPORT decoded by MAVSDK"
    finally:
        direct.unsubscribe_message(handle)
    with lock:
        m = got[0]
    assert m["comp"] == 191  # the sensor is its own component (MAV_COMP_ID_ONBOARD_COMPUTER)
    assert m["sys"] in {int(u.sysid) for u in mission.uavs}
    for key in ("time_usec", "scan_seq", "index", "count", "azimuth", "elevation", "azimuth_std"):
        assert key in m, m
    assert int(m["time_usec"]) % 3_000_000 == 0  # stamped with the simulated step time
    if int(m["count"]) > 0:
        assert 0.0 <= float(m["azimuth"]) < 2.0 * math.pi
        assert float(m["azimuth_std"]) > 0.0


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_mavsdk_reads_each_autopilots_mode_and_in_air(autopilot: str) -> None:
    """MAVSDK tells ArduPilot from PX4 and decodes each one's custom mode: HOLD, RTL and MISSION
    by name; MAVSDK 4.1's Telemetry.FlightMode has no value for ArduPlane GUIDED or PX4 Guided
    Course (its core maps GUIDED to a mode the plugin lacks), so those read UNKNOWN, as they do
    against a real autopilot. in_air comes from EXTENDED_SYS_STATE."""
    from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk
    from mavsdk.plugins.telemetry.telemetry import FlightMode, Telemetry

    from gcs.link.autopilots import px4_custom_mode

    if autopilot == "ardupilot":
        modes = {1: 12, 2: 11, 3: 10}  # LOITER, RTL, AUTO
    else:
        modes = {1: px4_custom_mode(4, 3), 2: px4_custom_mode(4, 5), 3: px4_custom_mode(4, 4)}
    want = {
        1: FlightMode.HOLD,
        2: FlightMode.RETURN_TO_LAUNCH,
        3: FlightMode.MISSION,
        4: FlightMode.UNKNOWN,  # in its guided mode (see the docstring)
    }
    port = _free_udp_port()
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    assert sdk.add_any_connection(f"udpin://127.0.0.1:{port}") == ConnectionResult.SUCCESS
    mission = load_mission(MISSION, include_truth=True)
    fleet = EmulatedFleet(
        mission,
        FleetConfig(gcs_url=f"udpout:127.0.0.1:{port}", seed=3, speedup=1.0, autopilot=autopilot),
    )
    for v in fleet.vehicles:
        if v.sysid in modes:
            assert v.autopilot.set_mode(modes[v.sysid]) == 0
    th = threading.Thread(target=fleet.run, daemon=True)
    th.start()
    try:

        def autopilots() -> list[Any] | None:
            found = [y for y in sdk.get_systems() if y.has_autopilot()]
            return found if {y.get_system_id() for y in found} >= set(want) else None

        systems = _wait(autopilots, 15.0)
        assert systems
        tels = {s.get_system_id(): Telemetry(s) for s in systems}

        def seen() -> dict[int, Any] | None:
            got = {i: (t.flight_mode(), t.in_air()) for i, t in tels.items() if i in want}
            return got if got == {i: (m, True) for i, m in want.items()} else None

        got = _wait(seen, 15.0)
        assert got, {i: (t.flight_mode(), t.in_air()) for i, t in tels.items()}
    finally:
        fleet.stop()
        th.join(5.0)
        fleet.close()
        sdk.destroy()
