"""ArduPilot and PX4: the profiles (gcs.link.autopilots), the emulated PX4 (its modes and ACK
rules) and the daemon flying a PX4 fleet and a mixed fleet end to end."""

from __future__ import annotations

import dataclasses
import math
import threading
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from support import gcs_link, udp_port, wait_for

from gcs.daemon.runner import Daemon, DaemonConfig
from gcs.dialect import mavlink as mav
from gcs.link.autopilots import (
    PLANE_MODE_GUIDED,
    PX4_MODE_GUIDED_COURSE,
    autopilot_name,
    cmd_engage,
    is_guided,
    mode_name,
    px4_custom_mode,
    px4_main_sub,
    setpoint_commands,
)
from gcs.link.codec import command_int, command_long
from gcs.mission import Mission
from gcs.mission_file import MissionError, load_mission, parse_mission
from sim_vehicles.autopilot import PX4Autopilot, make_autopilot, relative_alt_to_enu_z
from sim_vehicles.fleet import EmulatedFleet, FleetConfig
from sim_vehicles.world import World

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4uav.yaml"


@pytest.fixture(scope="module")
def full() -> Mission:
    return load_mission(MISSION, include_truth=True)


# ---- the profiles ----------------------------------------------------------------------------
def test_px4_custom_mode_is_the_union_byte_layout() -> None:
    # union px4_custom_mode {uint16 reserved; uint8 main_mode; uint8 sub_mode}: little endian
    assert px4_custom_mode(4, 19) == 0x13040000 == PX4_MODE_GUIDED_COURSE
    assert px4_custom_mode(4, 3) == 0x03040000  # AUTO.LOITER
    assert px4_main_sub(0x13040000) == (4, 19)
    with pytest.raises(ValueError):
        px4_custom_mode(256, 0)


def test_mode_names_come_from_pymavlink() -> None:
    assert mode_name("ardupilot", 15) == "GUIDED"
    assert mode_name("ardupilot", 12) == "LOITER"
    assert mode_name("ardupilot", 99) == "mode 99"
    assert mode_name("px4", PX4_MODE_GUIDED_COURSE) == "GUIDED_COURSE"
    assert mode_name("px4", px4_custom_mode(4, 3)) == "LOITER"
    assert mode_name("px4", px4_custom_mode(4, 5)) == "RTL"
    assert mode_name("px4", px4_custom_mode(4, 77)) == "PX4 mode 4.77"
    assert mode_name("px4", None) == "unknown"


def test_guided_is_per_autopilot() -> None:
    assert PLANE_MODE_GUIDED == 15
    assert is_guided("ardupilot", 15) and not is_guided("ardupilot", PX4_MODE_GUIDED_COURSE)
    assert is_guided("px4", PX4_MODE_GUIDED_COURSE) and not is_guided("px4", 15)
    assert is_guided(None, 15)  # an autopilot we do not know: ArduPilot's rule
    assert autopilot_name(mav.MAV_AUTOPILOT_PX4) == "px4"
    assert autopilot_name(mav.MAV_AUTOPILOT_ARDUPILOTMEGA) == "ardupilot"
    assert autopilot_name(mav.MAV_AUTOPILOT_GENERIC) is None


def test_engage_and_setpoints_per_autopilot() -> None:
    ap = cmd_engage("ardupilot", 3)
    assert (ap.command, ap.param1, ap.param2) == (mav.MAV_CMD_DO_SET_MODE, 1.0, 15.0)
    px = cmd_engage("px4", 3)
    assert (px.command, px.param1, px.param2, px.param3) == (mav.MAV_CMD_DO_SET_MODE, 1, 4, 19)
    ap_cmds = setpoint_commands("ardupilot", 3, 1, 370.0, 25.0, 400.0, 888.0)
    assert [m.get_type() for _, m in ap_cmds] == ["COMMAND_INT"] * 3
    assert [c for c, _ in ap_cmds] == [43002, 43000, 43001]
    assert ap_cmds[2][1].z == pytest.approx(400.0)  # above home
    px_cmds = setpoint_commands("px4", 3, 1, 370.0, 25.0, 400.0, 888.0)
    assert [m.get_type() for _, m in px_cmds] == ["COMMAND_LONG"] * 3
    cmds = [c for c, _ in px_cmds]
    assert cmds == [
        mav.MAV_CMD_GUIDED_CHANGE_HEADING,
        mav.MAV_CMD_DO_CHANGE_SPEED,
        mav.MAV_CMD_DO_CHANGE_ALTITUDE,
    ]
    hdg, spd, alt = (m for _, m in px_cmds)
    assert (hdg.param1, hdg.param2) == (mav.HEADING_TYPE_COURSE_OVER_GROUND, pytest.approx(10.0))
    assert (spd.param1, spd.param2) == (0.0, 25.0)
    assert (alt.param1, alt.param2) == (pytest.approx(888.0), mav.MAV_FRAME_GLOBAL)  # AMSL
    with pytest.raises(ValueError):
        setpoint_commands("px4", 3, 1, 10.0, 0.0, 400.0, 888.0)
    with pytest.raises(ValueError):
        setpoint_commands("inav", 3, 1, 10.0, 20.0, 400.0, 888.0)


def test_mission_autopilot_key(full: Mission) -> None:
    import yaml

    doc = yaml.safe_load(MISSION.read_text())
    assert {u.autopilot for u in full.uavs} == {"ardupilot"}
    doc["fleet"]["defaults"]["autopilot"] = "px4"
    doc["fleet"]["uavs"][1]["autopilot"] = "ardupilot"
    m = parse_mission(doc, include_truth=True)
    assert [u.autopilot for u in m.uavs] == ["px4", "ardupilot", "px4", "px4"]
    doc["fleet"]["uavs"][2]["autopilot"] = "inav"
    with pytest.raises(MissionError, match=r"fleet\.uavs\[2\]\.autopilot: 'inav' is not an"):
        parse_mission(doc, include_truth=True)


# ---- the emulated PX4 ------------------------------------------------------------------------
def _ack(ap: Any, msg: Any) -> int:
    msg._header = mav.MAVLink_header(msg.id, srcSystem=255, srcComponent=190)
    replies = ap.handle(msg)
    acks = [r for r in replies if r.get_type() == "COMMAND_ACK"]
    assert len(acks) == 1, replies
    return int(acks[0].result)


def test_emulated_px4_modes_and_ack_rules(full: Mission) -> None:
    world = World(full, seed=1)
    k = world.kinematics
    ap = make_autopilot("px4", 0, full.uavs[0], k, full.origin)
    assert isinstance(ap, PX4Autopilot) and ap.guided
    hb = ap.make(mav.MAVLINK_MSG_ID_HEARTBEAT)
    assert (hb.autopilot, hb.custom_mode) == (mav.MAV_AUTOPILOT_PX4, 0x13040000)
    sysid = ap.sysid
    ok, temp = mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_TEMPORARILY_REJECTED
    denied = mav.MAV_RESULT_DENIED
    hdg = command_long(sysid, 1, mav.MAV_CMD_GUIDED_CHANGE_HEADING, (0, 180.0))
    assert _ack(ap, hdg) == ok
    assert k.cmd_heading_rad[0] == pytest.approx(-math.pi / 2)  # compass 180 = south
    assert _ack(ap, command_long(sysid, 1, mav.MAV_CMD_GUIDED_CHANGE_HEADING, (1, 90.0))) == denied
    assert _ack(ap, command_long(sysid, 1, mav.MAV_CMD_GUIDED_CHANGE_HEADING, (0, 360.0))) == denied
    # speeds are clipped to FW_AIRSPD_MIN..MAX, <= 0 is the trim speed
    spec = full.uavs[0]
    assert _ack(ap, command_long(sysid, 1, mav.MAV_CMD_DO_CHANGE_SPEED, (0, 1e3))) == ok
    assert k.cmd_speed_mps[0] == pytest.approx(spec.speed_max_mps)
    assert _ack(ap, command_long(sysid, 1, mav.MAV_CMD_DO_CHANGE_SPEED, (0, -1.0))) == ok
    assert k.cmd_speed_mps[0] == pytest.approx(spec.speed_mps)
    assert _ack(ap, command_long(sysid, 1, mav.MAV_CMD_DO_CHANGE_SPEED, (3, 20.0))) == denied
    amsl = full.origin.alt_m + 700.0
    assert _ack(ap, command_long(sysid, 1, mav.MAV_CMD_DO_CHANGE_ALTITUDE, (amsl, 0))) == ok
    want = relative_alt_to_enu_z(ap.frame, k.position_m[0], 700.0)  # 700 m above home there
    assert k.cmd_altitude_m[0] == pytest.approx(want, abs=0.01)
    assert abs(want - 700.0) < 5.0  # (the Earth's curvature, km from the origin)
    assert _ack(ap, command_long(sysid, 1, mav.MAV_CMD_DO_CHANGE_ALTITUDE, (700.0, 3))) == denied
    # COMMAND_INT is taken too; ArduPlane's slew commands are not PX4's
    assert _ack(ap, command_int(sysid, 1, mav.MAV_CMD_GUIDED_CHANGE_HEADING, 0, (0, 90.0))) == ok
    assert _ack(ap, command_int(sysid, 1, mav.MAV_CMD_GUIDED_CHANGE_SPEED, 0, (0, 20.0))) == (
        mav.MAV_RESULT_UNSUPPORTED
    )
    assert ap.accepted[mav.MAV_CMD_GUIDED_CHANGE_HEADING] == 2
    # modes: LOITER (4.3) accepted; outside Guided Course the setpoints are refused
    loiter = command_long(sysid, 1, mav.MAV_CMD_DO_SET_MODE, (1, 4, 3))
    assert _ack(ap, loiter) == ok and not ap.guided and ap.mode_name == "LOITER"
    assert _ack(ap, hdg) == temp
    assert _ack(ap, command_long(sysid, 1, mav.MAV_CMD_DO_SET_MODE, (1, 7, 0))) == temp
    assert _ack(ap, cmd_engage("px4", sysid)) == ok and ap.guided
    # ArduPilot's GUIDED number means nothing to PX4
    assert _ack(ap, cmd_engage("ardupilot", sysid)) == temp and ap.guided


# ---- the daemon flies PX4 and mixed fleets ----------------------------------------------------
def _with_autopilots(mission: Mission, kinds: list[str]) -> Mission:
    uavs = tuple(
        dataclasses.replace(u, autopilot=a) for u, a in zip(mission.uavs, kinds, strict=True)
    )
    return dataclasses.replace(mission, uavs=uavs)


def fly(full: Mission, kinds: list[str], duration: float, start_mode: str | None) -> Any:
    link = gcs_link()  # a port from the OS, the bound socket handed to the daemon
    port = udp_port(link)
    gcs_m = load_mission(MISSION, include_truth=False)
    daemon = Daemon(
        gcs_m,
        DaemonConfig(mavlink_url="udpin", duration_s=duration, engage=True),
        link,
    )
    fleet = EmulatedFleet(
        _with_autopilots(full, kinds),
        FleetConfig(
            gcs_url=f"udpout:127.0.0.1:{port}", duration_s=duration, speedup=0, lockstep=True
        ),
    )
    td = threading.Thread(target=daemon.run, daemon=True)
    tf = threading.Thread(target=fleet.run, daemon=True)
    td.start()
    if start_mode == "loiter":  # every vehicle starts outside its guided mode: engage must work
        for v in fleet.vehicles:
            loiter = 12 if v.autopilot.name == "ardupilot" else px4_custom_mode(4, 3)
            v.autopilot.set_mode(loiter)
        # Lockstep holds only guided vehicles, so a fleet all in LOITER flies unheld, as fast as
        # the CPU goes: the daemon's discovery and DO_SET_MODE then raced the whole flight (the
        # old one-in-five failure). The vehicles are announced and the daemon's engaging waited
        # for here, on the condition, before the clock runs.
        fleet._send_heartbeats()

        def engaged() -> bool:
            fleet.pump(0.01)
            return all(v.autopilot.guided for v in fleet.vehicles)

        wait_for(engaged, 20.0, "the daemon to engage every vehicle (DO_SET_MODE)")
    tf.start()
    try:
        tf.join(60.0)
        td.join(10.0)
        assert not tf.is_alive() and not td.is_alive()
    finally:
        fleet.stop()
        daemon.stop()
        tf.join(5)
        td.join(5)
        fleet.close()
    return daemon, fleet


@pytest.mark.parametrize(
    "kinds",
    [["px4"] * 4, ["ardupilot", "px4", "ardupilot", "px4"]],
    ids=["px4", "mixed"],
)
def test_daemon_engages_and_flies_px4_and_mixed_fleets(full: Mission, kinds: list[str]) -> None:
    daemon, fleet = fly(full, kinds, duration=30.0, start_mode="loiter")
    c = daemon.counters()
    assert {int(s): v["autopilot"] for s, v in c["vehicles"].items()} == {
        int(u.sysid): k for u, k in zip(full.uavs, kinds, strict=True)
    }
    names = {v["mode_name"] for v in c["vehicles"].values()}
    assert names == {"GUIDED" if k == "ardupilot" else "GUIDED_COURSE" for k in kinds}
    assert all(v.autopilot.guided for v in fleet.vehicles)
    assert c["steps"] == 11
    sp = c["setpoints"]
    # every command sent was accepted; engaging (1 s of wall time between tries, while the
    # unheld clock runs fast) leaves at most the first few of the 11 steps uncommanded
    assert sp["accepted"] == sp["sent"] >= 3 * 4 * 8, sp
    assert sp.get("failed", 0) + sp.get("denied", 0) + sp.get("unsupported", 0) == 0, sp
    for v in fleet.vehicles:
        acks = Counter({mav.enums["MAV_RESULT"][r].name: n for r, n in v.autopilot.acks.items()})
        assert set(acks) <= {"MAV_RESULT_ACCEPTED"}, (v.autopilot.name, acks)
        assert all(n >= 8 for n in v.autopilot.accepted.values()), v.autopilot.accepted
