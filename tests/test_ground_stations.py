"""Ground stations open the emulated fleet: parameters (stock pymavlink ``param_fetch_all``), an
empty mission, AUTOPILOT_VERSION, SYS_STATUS bits without alarms; a stock pymavlink loading the
standoff dialect exactly as the README says; honest frame counting; one daemon per port."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil

from gcs.daemon.runner import Daemon, DaemonConfig
from gcs.dialect import mavlink as mav
from gcs.link import bound_address, encode_bearing_scan, open_link
from gcs.link.codec import command_int, command_long
from gcs.mission import Mission
from gcs.mission_file import load_mission
from sim_vehicles.autopilot import make_autopilot
from sim_vehicles.fleet import EmulatedFleet, FleetConfig
from sim_vehicles.world import World

ROOT = Path(__file__).resolve().parent.parent
MISSION = ROOT / "missions" / "paper-4uav.yaml"


@pytest.fixture(scope="module")
def full() -> Mission:
    return load_mission(MISSION, include_truth=True)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait(cond: Any, timeout_s: float, step_s: float = 0.02) -> Any:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        v = cond()
        if v:
            return v
        time.sleep(step_s)
    return cond()


@pytest.fixture(params=["ardupilot", "px4"])
def stock_gcs(request: Any, full: Mission) -> Iterator[tuple[Any, EmulatedFleet, str]]:
    """A stock pymavlink ground station (mavutil, its own dialect) and the emulated fleet."""
    port = _free_udp_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    fleet = EmulatedFleet(
        full,
        FleetConfig(gcs_url=f"udpout:127.0.0.1:{port}", speedup=1.0, autopilot=request.param),
    )
    th = threading.Thread(target=fleet.run, daemon=True)
    th.start()
    try:
        yield conn, fleet, request.param
    finally:
        fleet.stop()
        th.join(5.0)
        fleet.close()
        conn.close()


def _recv(conn: Any, mtype: str, sysid: int, timeout_s: float = 5.0) -> Any:
    end = time.monotonic() + timeout_s
    while (left := end - time.monotonic()) > 0:
        m = conn.recv_match(type=mtype, blocking=True, timeout=left)
        if m is not None and m.get_srcSystem() == sysid:
            return m
    return None


def test_pymavlink_param_fetch_all_completes(stock_gcs: Any, full: Mission) -> None:
    conn, fleet, kind = stock_gcs
    assert _recv(conn, "HEARTBEAT", 2) is not None
    conn.target_system, conn.target_component = 2, 1
    conn.param_fetch_all()
    got: dict[str, float] = {}
    count = None
    end = time.monotonic() + 10.0
    while time.monotonic() < end and (count is None or len(got) < count):
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        if m is None or m.get_srcSystem() != 2:
            continue
        count = int(m.param_count)
        got[str(m.param_id)] = float(m.param_value)
    assert count is not None and len(got) == count >= 15, (count, sorted(got))
    spec = full.uavs[1]
    if kind == "ardupilot":
        assert got["MAV_SYSID"] == 2.0  # ArduPlane 4.7's name (not SYSID_THISMAV)
        assert got["AIRSPEED_MIN"] == pytest.approx(spec.speed_min_mps)
        assert got["AIRSPEED_MAX"] == pytest.approx(spec.speed_max_mps)
        assert 30.0 < got["ROLL_LIMIT_DEG"] < 70.0
    else:
        # PX4 sends INT32 parameters byte-wise in the float (PARAM_ENCODE_BYTEWISE)
        raw = got["MAV_SYS_ID"]
        assert int.from_bytes(__import__("struct").pack("<f", raw), "little") == 2
        assert got["FW_AIRSPD_MIN"] == pytest.approx(spec.speed_min_mps)
        assert got["FW_AIRSPD_MAX"] == pytest.approx(spec.speed_max_mps)
        assert 30.0 < got["FW_R_LIM"] < 70.0


def test_empty_mission_answers(stock_gcs: Any) -> None:
    conn, fleet, kind = stock_gcs
    assert _recv(conn, "HEARTBEAT", 3) is not None
    conn.target_system, conn.target_component = 3, 1
    conn.waypoint_request_list_send()
    m = _recv(conn, "MISSION_COUNT", 3)
    assert m is not None and m.count == 0
    conn.mav.mission_count_send(3, 1, 4, 0)  # an upload of 4 items: refused at once
    ack = _recv(conn, "MISSION_ACK", 3)
    assert ack is not None and ack.type == mav.MAV_MISSION_DENIED
    conn.mav.mission_clear_all_send(3, 1, 0)
    ack = _recv(conn, "MISSION_ACK", 3)
    assert ack is not None and ack.type == mav.MAV_MISSION_ACCEPTED
    # SYS_STATUS: every present sensor healthy and the geofence healthy (MAVProxy's fence
    # module says "fence breach" when that bit is missing from the health mask)
    st = _recv(conn, "SYS_STATUS", 3)
    present, health = st.onboard_control_sensors_present, st.onboard_control_sensors_health
    assert present & health == present
    assert health & mav.MAV_SYS_STATUS_GEOFENCE
    ext = _recv(conn, "EXTENDED_SYS_STATE", 3)
    assert ext is not None and ext.landed_state == mav.MAV_LANDED_STATE_IN_AIR


def _handled(ap: Any, msg: Any) -> list[Any]:
    msg._header = mav.MAVLink_header(msg.id, srcSystem=255, srcComponent=190)
    return list(ap.handle(msg))


@pytest.mark.parametrize("kind", ["ardupilot", "px4"])
def test_autopilot_version_on_request(full: Mission, kind: str) -> None:
    world = World(full, seed=0)
    sent: list[int] = []
    ap = make_autopilot(kind, 0, full.uavs[0], world.kinematics, full.origin, sent.append)
    sysid = ap.sysid
    for cmd, params in (
        (mav.MAV_CMD_REQUEST_MESSAGE, (mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION,)),
        (mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, (1,)),
    ):
        replies = _handled(ap, command_long(sysid, 1, cmd, params))
        assert [r.result for r in replies] == [mav.MAV_RESULT_ACCEPTED]
        ap.after_reply()
        assert sent[-1] == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION
    assert _handled(ap, command_long(sysid, 1, mav.MAV_CMD_REQUEST_MESSAGE, (99999,)))[
        0
    ].result == (mav.MAV_RESULT_FAILED)
    v = ap.make(mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    major, minor = v.flight_sw_version >> 24, (v.flight_sw_version >> 16) & 0xFF
    assert (major, minor) == ((4, 7) if kind == "ardupilot" else (1, 18))
    bytewise = bool(v.capabilities & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)
    assert bytewise == (kind == "px4")
    assert v.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2


def test_param_set_moves_the_envelope_the_autopilot_flies(full: Mission) -> None:
    world = World(full, seed=0)
    ap = make_autopilot("ardupilot", 0, full.uavs[0], world.kinematics, full.origin)
    fast = full.uavs[0].speed_max_mps - 1.0
    speed = command_int(ap.sysid, 1, mav.MAV_CMD_GUIDED_CHANGE_SPEED, params=(0, fast))
    assert _handled(ap, speed)[0].result == mav.MAV_RESULT_ACCEPTED
    new_max = fast - 5.0
    reply = _handled(ap, mav.MAVLink_param_set_message(ap.sysid, 1, b"AIRSPEED_MAX", new_max, 9))
    assert [(r.param_id, r.param_value) for r in reply] == [("AIRSPEED_MAX", new_max)]
    assert _handled(ap, speed)[0].result == mav.MAV_RESULT_FAILED  # now above AIRSPEED_MAX
    assert _handled(ap, mav.MAVLink_param_set_message(ap.sysid, 1, b"NO_SUCH", 1.0, 9)) == []
    read = mav.MAVLink_param_request_read_message(ap.sysid, 1, b"MAV_SYSID", -1)
    assert [r.param_value for r in _handled(ap, read)] == [float(ap.sysid)]
    # MAVLink FTP: refused at once (no files), so ground stations fall back to PARAM_* fast
    open_ro = bytes([0, 0, 0, 4, 0, 0, 0, 0, 0, 0, 0, 0]) + b"@PARAM/param.pck"
    ftp = mav.MAVLink_file_transfer_protocol_message(
        0, ap.sysid, 1, list(open_ro.ljust(251, b"\0"))
    )
    (nak,) = _handled(ap, ftp)
    assert (nak.payload[3], nak.payload[5], nak.payload[12]) == (129, 4, 10)  # NAK FileNotFound


# ---- a stock pymavlink loads the dialect exactly as the README says -------------------------
def _stock_pymavlink_copy(dest: Path, keep: tuple[str, ...] = ()) -> Path:
    """A throwaway copy of the installed pymavlink package (without its prebuilt dialects but
    the v2.0 ones named in ``keep``)."""
    import pymavlink

    src = Path(pymavlink.__file__).resolve().parent
    kept = {"__init__.py", *(f"{k}.py" for k in keep)}

    def skip(folder: str, names: list[str]) -> list[str]:
        if Path(folder).parent.name == "dialects" or Path(folder).name == "__pycache__":
            return [n for n in names if n not in kept and n.endswith((".py", ".xml", ".pyc"))]
        return [n for n in names if n == "__pycache__"]

    shutil.copytree(src, dest / "pymavlink", ignore=skip)
    return dest / "pymavlink"


_READ_ONE = """
import json, sys
from pymavlink import mavutil
conn = mavutil.mavlink_connection(sys.argv[1])
m = conn.recv_match(type="BEARING_REPORT", blocking=True, timeout=20)
print(json.dumps(None if m is None else m.to_dict()))
"""


def test_stock_pymavlink_loads_the_dialect_as_the_readme_says(tmp_path: Path) -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "python -m gcs.dialect install" in readme
    assert "MAVLINK20=1 MAVLINK_DIALECT=standoff" in readme
    assert "--dialect=standoff" in readme
    copy = _stock_pymavlink_copy(tmp_path)
    env = dict(os.environ, PYTHONPATH=f"{tmp_path}{os.pathsep}{ROOT}")
    env.pop("MAVLINK_DIALECT", None)
    r = subprocess.run(
        [sys.executable, "-m", "gcs.dialect", "install"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert (copy / "dialects" / "v20" / "standoff.py").is_file(), r.stdout
    port = _free_udp_port()
    # the reader: a stock pymavlink (the copy), MAVLINK20=1 MAVLINK_DIALECT=standoff, no gcs
    env2 = dict(os.environ, PYTHONPATH=str(tmp_path), MAVLINK20="1", MAVLINK_DIALECT="standoff")
    reader = subprocess.Popen(
        [sys.executable, "-c", _READ_ONE, f"udpin:127.0.0.1:{port}"],
        env=env2,
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    sensor = open_link(f"udpout:127.0.0.1:{port}", 7, int(mav.MAV_COMP_ID_ONBOARD_COMPUTER))
    try:
        (msg,) = encode_bearing_scan(sensor.mav, 3_000_000, 42, [1.25], [-0.5], [0.02], [0.03])
        end = time.monotonic() + 60.0
        while reader.poll() is None and time.monotonic() < end:
            sensor.send(msg)
            time.sleep(0.05)
        out, err = reader.communicate(timeout=10)
    finally:
        sensor.close()
        if reader.poll() is None:
            reader.kill()
    got = json.loads(out.strip().splitlines()[-1])
    assert got is not None, err
    assert got["mavpackettype"] == "BEARING_REPORT"  # not UNKNOWN_1001000
    assert (got["time_usec"], got["scan_seq"], got["count"]) == (3_000_000, 42, 1)
    assert got["azimuth"] == pytest.approx(1.25, abs=1e-6)


# ---- honest frame counting ---------------------------------------------------------------------
def test_autopilot_dialect_frames_are_decoded_or_ignored_never_rejected(full: Mission) -> None:
    from pymavlink.dialects.v20 import all as everything

    gcs_m = load_mission(MISSION, include_truth=False)
    link = open_link("udpin:127.0.0.1:0", 255, 190)
    daemon = Daemon(gcs_m, DaemonConfig(mavlink_url="udpin"), link)
    try:
        vehicle = mav.MAVLink(None, srcSystem=1, srcComponent=1)
        hb = mav.MAVLink_heartbeat_message(
            mav.MAV_TYPE_FIXED_WING, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 217, 15, 4, 3
        )
        now = time.perf_counter()
        # a mission vehicle heard before its HEARTBEAT (a lost first heartbeat): dropped, ignored
        early = mav.MAVLink(None, srcSystem=2, srcComponent=1)
        daemon.receive(bytes(mav.MAVLink_wind_message(0, 0, 0).pack(early)), now, ("127.0.0.1", 8))
        assert daemon.registry.ignored["undiscovered"] == 1
        daemon.receive(bytes(hb.pack(vehicle)), now, ("127.0.0.1", 9))
        ardupilot_own = [
            mav.MAVLink_ahrs_message(0, 0, 0, 1, 1, 0, 0),
            mav.MAVLink_ahrs2_message(0, 0, 0, 0, 0, 0),
            mav.MAVLink_meminfo_message(4000, 60000),
            mav.MAVLink_simstate_message(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0),
            mav.MAVLink_wind_message(0, 0, 0),
            mav.MAVLink_ekf_status_report_message(0, 0, 0, 0, 0, 0),
        ]
        for m in ardupilot_own:
            daemon.receive(bytes(m.pack(vehicle)), now, ("127.0.0.1", 9))
        # a message of another public dialect (all.xml) the standoff dialect does not define
        other = next(i for i in sorted(everything.mavlink_map) if i not in mav.mavlink_map)
        packer = everything.MAVLink(None, srcSystem=1, srcComponent=1)
        cls = everything.mavlink_map[other]
        fake = cls.__new__(cls)
        everything.MAVLink_message.__init__(fake, other, cls.msgname)
        for name, ftype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
            n = cls.array_lengths[cls.ordered_fieldnames.index(name)] if cls.array_lengths else 0
            zero: Any = (
                "" if ftype == "char" else (0.0 if ftype.startswith(("float", "double")) else 0)
            )
            setattr(fake, name, [zero] * n if n and ftype != "char" else zero)
        daemon.receive(bytes(fake.pack(packer)), now, ("127.0.0.1", 9))
        # and a well-formed frame of an id no dialect defines
        unknown = bytearray(bytes(ardupilot_own[0].pack(vehicle)))
        unknown[7:10] = (9_999_999).to_bytes(3, "little")
        daemon.receive(bytes(unknown), now, ("127.0.0.1", 9))
        for m in ardupilot_own:
            assert daemon.received[m.get_type()] == 1, dict(daemon.received)
        assert link.counters["ignored"] == 1
        rej = daemon.rejections()
        assert sum(rej.values()) == rej["unknown_id"] == 1, rej
    finally:
        link.close()


# ---- one daemon per port ---------------------------------------------------------------------
def test_second_daemon_on_a_taken_port_exits_2_naming_the_port(tmp_path: Path) -> None:
    first = open_link("udpin:127.0.0.1:0", 255, 190)
    port = bound_address(first)[1]
    try:
        r = subprocess.run(
            [
                sys.executable,
                "-c",
                "import sys; from gcs.cli import main; sys.exit(main())",
                "run",
                "--mission",
                str(MISSION),
                "--mavlink",
                f"udpin:127.0.0.1:{port}",
                "--no-feed",
            ],
            capture_output=True,
            text=True,
            timeout=60,
            cwd=tmp_path,
        )
        assert r.returncode == 2, (r.returncode, r.stderr)
        assert f"udpin:127.0.0.1:{port}" in r.stderr and "already in use" in r.stderr, r.stderr
        # the first keeps the port: a datagram to it still arrives there
        sender = open_link(f"udpout:127.0.0.1:{port}", 9, 1)
        hb = mav.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3)
        got = _wait(lambda: sender.send(hb) and first.recv(0.05), 5.0)
        sender.close()
        assert got and got[0].get_srcSystem() == 9
    finally:
        first.close()
