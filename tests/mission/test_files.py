"""Mission files: round trips, QGC-written files, bad files and their messages, conversions."""

from __future__ import annotations

import json
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from autopilot.geodesy import GeoReference
from autopilot.mavlink import mavlink
from autopilot.mavlink.missions import MissionProtocol, item_from_wire
from autopilot.mission import MissionCommand, SpeedChange
from mission.files import (
    Mission,
    MissionFileError,
    Waypoint,
    format_goals,
    format_plan,
    format_wpl,
    parse_goals,
    parse_plan,
    parse_wpl,
    read_mission,
    write_mission,
)
from tests.autopilot.mavlink import FakeClock, Link, commander_on_ground, of_type
from tests.fuzzing import FUZZ, mutated

GEO = GeoReference()
NAN = math.nan
GLOBAL, LOCAL, MISSION_FRAME, REL = 0, 1, 2, 3
WP, LOITER, RTL, LAND, TAKEOFF = 16, 19, 20, 21, 22

# A plan as QGroundControl 4.4 saves it for PX4 (a quadrotor at the SITL's default home):
# takeoff to 10 m, two waypoints (the second in AMSL, with a 2 s hold and 1.5 m
# acceptance radius), a 5 s loiter, return to launch.
QGC_PLAN = """{
    "fileType": "Plan",
    "geoFence": {
        "circles": [
        ],
        "polygons": [
        ],
        "version": 2
    },
    "groundStation": "QGroundControl",
    "mission": {
        "cruiseSpeed": 15,
        "firmwareType": 12,
        "globalPlanAltitudeMode": 1,
        "hoverSpeed": 5,
        "items": [
            {
                "AMSLAltAboveTerrain": null,
                "Altitude": 10,
                "AltitudeMode": 1,
                "autoContinue": true,
                "command": 22,
                "doJumpId": 1,
                "frame": 3,
                "params": [0, 0, 0, null, 47.397742, 8.545594, 10],
                "type": "SimpleItem"
            },
            {
                "AMSLAltAboveTerrain": null,
                "Altitude": 10,
                "AltitudeMode": 1,
                "autoContinue": true,
                "command": 16,
                "doJumpId": 2,
                "frame": 3,
                "params": [0, 0, 0, null, 47.3979219, 8.545594, 10],
                "type": "SimpleItem"
            },
            {
                "AMSLAltAboveTerrain": null,
                "Altitude": 500,
                "AltitudeMode": 2,
                "autoContinue": true,
                "command": 16,
                "doJumpId": 3,
                "frame": 0,
                "params": [2, 1.5, 0, 90, 47.3979219, 8.5457927, 500],
                "type": "SimpleItem"
            },
            {
                "AMSLAltAboveTerrain": null,
                "Altitude": 8,
                "AltitudeMode": 1,
                "autoContinue": true,
                "command": 19,
                "doJumpId": 4,
                "frame": 3,
                "params": [5, 0, 0, null, 47.397742, 8.5457927, 8],
                "type": "SimpleItem"
            },
            {
                "autoContinue": true,
                "command": 20,
                "doJumpId": 5,
                "frame": 2,
                "params": [0, 0, 0, 0, 0, 0, 0],
                "type": "SimpleItem"
            }
        ],
        "plannedHomePosition": [
            47.397742,
            8.545594,
            488
        ],
        "vehicleType": 2,
        "version": 2
    },
    "rallyPoints": {
        "points": [
        ],
        "version": 2
    },
    "version": 1
}
"""

# As MAVProxy's ``wp save`` writes it (ArduPilot convention: item 0 is home, current 1).
MAVPROXY_WPL = (
    "QGC WPL 110\n"
    "0\t1\t0\t16\t0.000000\t0.000000\t0.000000\t0.000000\t47.397742\t8.545594\t488.000000\t1\n"
    "1\t0\t3\t22\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t5.000000\t1\n"
    "2\t0\t3\t16\t0.00000000\t0.00000000\t0.00000000\t0.00000000\t47.397787\t8.5456602\t5.0\t1\n"
    "3\t0\t3\t21\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t1\n"
)

GOALS_TOML = """\
vehicle = "copter"
world = "aerial-train"
takeoff_alt = 1.5

[[goal]]
north = 2.0
east = -1.0
up = 1.5

[[goal]]
north = -3.0
east = 2.5
up = 2.0
"""


def wp(x: float, y: float, z: float, frame: int = REL, **kw: object) -> Waypoint:
    params = kw.pop("params", (0.0, 0.0, 0.0, NAN))
    return Waypoint(kw.pop("command", WP), frame, params, x, y, z, **kw)  # type: ignore[arg-type]


GLOBAL_MISSION = Mission(
    (
        wp(NAN, NAN, 5.0, command=TAKEOFF),
        wp(47.3979219, 8.545594, 10.0, params=(2.0, 1.5, 0.0, 90.0)),
        wp(47.397787, 8.5456602, 500.25, frame=GLOBAL, autocontinue=False),
        wp(0.1 + 0.2, -1 / 3, -4.0, frame=LOCAL),
        wp(47.397742, 8.5457927, 8.0, command=LOITER, params=(5.0, 0.0, 0.0, NAN)),
        wp(0.0, 0.0, 0.0, frame=MISSION_FRAME, command=RTL, params=(0.0, 0.0, 0.0, 0.0)),
    ),
    vehicle="copter",
    home=(47.397742, 8.545594, 488.0),
)


def error(func: object, *args: object, **kwargs: object) -> str:
    with pytest.raises(MissionFileError) as info:
        func(*args, **kwargs)  # type: ignore[operator]
    return str(info.value)


# ---------------------------------------------------------------------------- Waypoint


def test_waypoint_equality_treats_nan_as_equal() -> None:
    a = wp(1.0, 2.0, NAN, frame=LOCAL)
    b = Waypoint(WP, LOCAL, [0, 0, 0, float("nan")], 1, 2, float("nan"))  # type: ignore[arg-type]
    assert a == b and hash(a) == hash(b)
    assert b.params == (0.0, 0.0, 0.0, b.params[3]) and isinstance(b.x, float)
    assert a != wp(1.0, 2.0, 0.0, frame=LOCAL)
    assert Mission((a,)) == Mission((b,), source="elsewhere")


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"frame": 8}, r"frame 8 \(MAV_FRAME_BODY_NED\) is not supported"),
        ({"command": 70000}, "not a MAV_CMD"),
        ({"x": 91.0}, r"latitude 91.0 out of range"),
        ({"y": -181.0}, r"longitude -181.0 out of range"),
        ({"z": math.inf}, "finite or NaN"),
        ({"frame": LOCAL, "x": 1e6}, "do not fit MISSION_ITEM_INT"),
        ({"params": (0.0, 0.0)}, "param1-4"),
    ],
)
def test_waypoint_rejects(kwargs: dict[str, object], message: str) -> None:
    fields: dict[str, object] = {
        "command": WP,
        "frame": REL,
        "params": (0, 0, 0, 0),
        "x": 47.0,
        "y": 8.0,
        "z": 5.0,
    }
    with pytest.raises(ValueError, match=message):
        Waypoint(**(fields | kwargs))  # type: ignore[arg-type]


def test_mission_rejects_bad_metadata() -> None:
    with pytest.raises(ValueError, match="vehicle"):
        Mission((), vehicle="boat")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="home"):
        Mission((), home=(47.0, 8.0, NAN))
    with pytest.raises(ValueError, match="out of range"):
        Mission((), home=(95.0, 8.0, 0.0))
    with pytest.raises(ValueError, match="hover_speed_m_s"):
        Mission((), hover_speed_m_s=0.0)


# ---------------------------------------------------------------------------- .plan


def test_plan_round_trip(tmp_path: Path) -> None:
    mission = Mission(
        GLOBAL_MISSION.waypoints,
        vehicle="rover",
        home=(-35.363262, 149.165237, 584.09),
        cruise_speed_m_s=2.5,
        hover_speed_m_s=1.25,
    )
    assert parse_plan(format_plan(mission)) == mission
    path = tmp_path / "out.plan"
    write_mission(mission, path)
    assert read_mission(path) == mission
    assert read_mission(path).source == str(path)


def test_plan_as_qgc_writes_it() -> None:
    plan = json.loads(format_plan(GLOBAL_MISSION))
    assert (plan["fileType"], plan["version"], plan["groundStation"]) == ("Plan", 1, "navstack")
    assert plan["geoFence"] == {"circles": [], "polygons": [], "version": 2}
    assert plan["rallyPoints"] == {"points": [], "version": 2}
    m = plan["mission"]
    assert (m["firmwareType"], m["vehicleType"], m["version"]) == (12, 2, 2)
    assert (m["cruiseSpeed"], m["hoverSpeed"]) == (15.0, 5.0)
    assert m["plannedHomePosition"] == [47.397742, 8.545594, 488.0]
    first, amsl, local, rtl = m["items"][0], m["items"][2], m["items"][3], m["items"][5]
    assert first == {
        "AMSLAltAboveTerrain": None,
        "Altitude": 5.0,
        "AltitudeMode": 1,
        "autoContinue": True,
        "command": 22,
        "doJumpId": 1,
        "frame": 3,
        "params": [0.0, 0.0, 0.0, None, None, None, 5.0],
        "type": "SimpleItem",
    }
    assert (amsl["AltitudeMode"], amsl["autoContinue"]) == (2, False)
    assert "AltitudeMode" not in local and "AltitudeMode" not in rtl
    assert [item["doJumpId"] for item in m["items"]] == [1, 2, 3, 4, 5, 6]
    assert parse_plan(format_plan(Mission(GLOBAL_MISSION.waypoints, "rover", (0, 0, 0)))).vehicle
    with pytest.raises(ValueError, match="home"):
        format_plan(Mission(GLOBAL_MISSION.waypoints))


def test_real_qgc_plan() -> None:
    mission = parse_plan(QGC_PLAN, "survey.plan")
    assert mission.vehicle == "copter"
    assert mission.home == (47.397742, 8.545594, 488.0)
    assert (mission.cruise_speed_m_s, mission.hover_speed_m_s) == (15.0, 5.0)
    assert [w.command for w in mission.waypoints] == [TAKEOFF, WP, WP, LOITER, RTL]
    assert math.isnan(mission.waypoints[0].params[3])
    items = mission.to_mission_items(GEO)
    assert [i.command for i in items] == [22, 16, 16, 19, 20]
    assert items[0].position_ned[2] == -10.0
    assert items[2].hold_time_s == 2.0 and items[2].acceptance_radius_m == 1.5
    assert items[2].yaw == pytest.approx(math.pi / 2)
    assert items[3].hold_time_s == 5.0
    goals = mission.to_goals(GEO)
    expected = [(20.0, 0.0, -10.0), (20.0, 15.0, -12.0), (0.0, 15.0, -8.0)]
    assert len(goals) == 3
    for goal, want in zip(goals, expected, strict=True):
        np.testing.assert_allclose(goal, want, atol=0.02)
    # Relative altitudes are above home: a home 2 m up lifts the relative ones only.
    lifted = mission.to_goals(GEO, home_z=-2.0)
    assert [g[2] for g in lifted] == pytest.approx([-12.0, -12.0, -10.0])


def test_qgc_plan_uploads_like_a_ground_station() -> None:
    """The wire items go through the vehicle's mission protocol unchanged."""
    mission = parse_plan(QGC_PLAN)
    commander = commander_on_ground()
    protocol = MissionProtocol(commander, GEO, FakeClock())
    link = Link()
    wires = mission.to_wire_items()
    replies = link.down(
        protocol.handle(link.up(link.gcs.mission_count_encode(1, 1, len(wires), 0)))
    )
    while requests := of_type(replies, "MISSION_REQUEST_INT"):
        [request] = requests
        replies = link.down(protocol.handle(link.up(wires[request.seq].message(1, 1, request.seq))))
    [ack] = of_type(replies, "MISSION_ACK")
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED
    expected = mission.to_mission_items(GEO)
    assert [i.command for i in commander.mission] == [i.command for i in expected]
    for got, want in zip(commander.mission, expected, strict=True):
        np.testing.assert_allclose(got.position_ned, want.position_ned, atol=1e-5)


def _plan_with(change: object) -> str:
    plan = json.loads(QGC_PLAN)
    change(plan)  # type: ignore[operator]
    return json.dumps(plan, indent=4)


def _set(path: str, value: object) -> object:
    def change(plan: dict[str, object]) -> None:
        *parents, last = path.split("/")
        target: object = plan
        for key in parents:
            target = target[int(key) if key.isdigit() else key]  # type: ignore[index]
        if value is KeyError:
            del target[int(last) if last.isdigit() else last]  # type: ignore[attr-defined]
        else:
            target[int(last) if last.isdigit() else last] = value  # type: ignore[index]

    return change


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (_set("fileType", "Mission"), r"fileType: expected 'Plan', got 'Mission'"),
        (_set("version", 2), r"version: plan file version 2 is not supported"),
        (_set("mission", KeyError), r"mission: missing"),
        (_set("mission/items", KeyError), r"mission\.items: missing"),
        (_set("mission/items", {}), r"mission\.items: expected an array"),
        (_set("mission/version", 1), r"mission\.version: mission version 1"),
        (_set("mission/firmwareType", 3), r"mission\.firmwareType: 3 is not PX4"),
        (_set("mission/vehicleType", 1), r"mission\.vehicleType: 1 is neither"),
        (_set("mission/hoverSpeed", -1), r"mission\.hoverSpeed: must be positive"),
        (_set("mission/cruiseSpeed", "fast"), r"mission\.cruiseSpeed: expected a number"),
        (_set("mission/plannedHomePosition", [47, 8]), r"plannedHomePosition: expected 3"),
        (_set("mission/plannedHomePosition/2", None), r"plannedHomePosition\[2\]: expected"),
        (_set("mission/plannedHomePosition/0", 91), r"plannedHomePosition: home lat"),
        (
            _set("mission/items/1", {"type": "ComplexItem", "complexItemType": "survey"}),
            r"mission\.items\[1\]: complex item 'survey' is not supported",
        ),
        (_set("mission/items/1/type", "Thing"), r"items\[1\]\.type: expected 'SimpleItem'"),
        (_set("mission/items/2/command", "16"), r"items\[2\]\.command: expected an integer"),
        (_set("mission/items/2/command", True), r"items\[2\]\.command: expected an integer"),
        (_set("mission/items/2/frame", KeyError), r"items\[2\]\.frame: missing"),
        (_set("mission/items/2/frame", 8), r"items\[2\]: frame 8 \(MAV_FRAME_BODY_NED\)"),
        (_set("mission/items/3/params", [0, 0]), r"items\[3\]\.params: expected 7 values"),
        (_set("mission/items/3/params/4", "47"), r"items\[3\]\.params\[4\]: expected a number"),
        (_set("mission/items/3/params/4", 95), r"items\[3\]: latitude 95.0 out of range"),
        (_set("mission/items/0/autoContinue", 1), r"items\[0\]\.autoContinue: expected true"),
        (_set("mission/items/4", []), r"items\[4\]: expected an object"),
        (_set("geoFence/polygons", [{}]), r"geoFence\.polygons: navstack has no geofence"),
        (_set("rallyPoints/points", [[47, 8, 10]]), r"rallyPoints\.points: navstack has no"),
    ],
)
def test_bad_plan(change: object, message: str) -> None:
    text = error(parse_plan, _plan_with(change), "bad.plan")
    assert text.startswith("bad.plan: ")
    assert re.search(message, text), text


def test_bad_plan_json() -> None:
    text = error(parse_plan, '{\n    "fileType": "Plan",\n    oops\n}', "broken.plan")
    assert text.startswith("broken.plan: line 3, column 5: not valid JSON")
    assert error(parse_plan, "[]", "list.plan") == (
        "list.plan: top level: expected an object/table, got list"
    )
    nan = QGC_PLAN.replace('"params": [2, 1.5, 0, 90', '"params": [NaN, 1.5, 0, 90')
    assert "mission.items[2].params[0]: must be finite" in error(parse_plan, nan)


# ---------------------------------------------------------------------------- QGC WPL 110


def test_wpl_round_trip(tmp_path: Path) -> None:
    assert parse_wpl(format_wpl(GLOBAL_MISSION)) == GLOBAL_MISSION
    homeless = Mission(GLOBAL_MISSION.waypoints)
    assert parse_wpl(format_wpl(homeless)) == homeless
    assert parse_wpl(format_wpl(homeless, home_item=False), home_item=False) == homeless
    rover = Mission(GLOBAL_MISSION.waypoints, vehicle="rover")
    assert parse_wpl(format_wpl(rover), vehicle="rover") == rover
    for name in ("m.waypoints", "m.txt", "m.WPL"):
        write_mission(GLOBAL_MISSION, tmp_path / name)
        assert read_mission(tmp_path / name) == GLOBAL_MISSION


def test_wpl_layout() -> None:
    lines = format_wpl(GLOBAL_MISSION).splitlines()
    assert lines[0] == "QGC WPL 110"
    home = ["0", "1", "0", "16", *["0.0"] * 4, "47.397742", "8.545594", "488.0", "1"]
    assert lines[1] == "\t".join(home)
    assert lines[2] == "\t".join(["1", "0", "3", "22", *["0.0"] * 3, *["nan"] * 3, "5.0", "1"])
    assert lines[4].split("\t")[-1] == "0"  # autocontinue off
    assert len(lines) == 1 + 1 + len(GLOBAL_MISSION.waypoints)
    no_home = format_wpl(Mission(GLOBAL_MISSION.waypoints)).splitlines()[1]
    assert no_home.split("\t")[8:11] == ["0.0", "0.0", "0.0"]
    assert format_wpl(GLOBAL_MISSION, home_item=False).splitlines()[1].startswith("0\t0\t3\t22")


def test_wpl_from_mavproxy() -> None:
    text = MAVPROXY_WPL.replace("\n2\t", "\n# a comment\n\n2\t").replace("\n", "\r\n")
    mission = parse_wpl(text, "mav.txt")
    assert mission.home == (47.397742, 8.545594, 488.0)
    assert [w.command for w in mission.waypoints] == [TAKEOFF, WP, LAND]
    items = mission.to_mission_items(GEO)
    assert math.isnan(items[0].position_ned[0]) and items[0].position_ned[2] == -5.0
    assert np.isnan(items[2].position_ned[:2]).all()  # LAND at 0, 0: where it is
    [goal] = mission.to_goals(GEO)
    np.testing.assert_allclose(goal, (5.0, 5.0, -5.0), atol=0.02)
    # Without the home convention item 0 is the first waypoint.
    px4 = parse_wpl(text, home_item=False)
    assert px4.home is None and len(px4.waypoints) == 4
    spaces = parse_wpl(MAVPROXY_WPL.replace("\t", "  "))
    assert spaces == mission


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", r"line 1: expected 'QGC WPL 110', got ''"),
        ("QGC WPL 100\n", r"line 1: expected 'QGC WPL 110', got 'QGC WPL 100'"),
        ("QGC WPL 110\n", r"line 1: no item 0 \(the home position\)"),
        (MAVPROXY_WPL + "4\t0\t3\t16\t0\t0\n", r"line 6: expected 12 fields"),
        (
            MAVPROXY_WPL.replace("47.397787", "47,397787"),
            r"line 4, column 9 \(LAT\): expected a number, got '47,397787'",
        ),
        (
            MAVPROXY_WPL.replace("3\t0\t3\t21", "3\t0\t3.0\t21"),
            r"line 5, column 3 \(COORD_FRAME\): expected an integer, got '3.0'",
        ),
        (
            MAVPROXY_WPL.replace("3\t0\t3\t21", "4\t0\t3\t21"),
            r"line 5, column 1 \(INDEX\): expected 3, got 4",
        ),
        (
            MAVPROXY_WPL.replace("1\t0\t3\t22", "1\t2\t3\t22"),
            r"line 3, column 2 \(CURRENT_WP\): expected 0 or 1, got 2",
        ),
        (
            MAVPROXY_WPL.replace("5.0\t1\n", "5.0\t7\n"),
            r"line 4, column 12 \(AUTOCONTINUE\): expected 0 or 1, got 7",
        ),
        (MAVPROXY_WPL.replace("5.0\t1\n", "inf\t1\n"), r"line 4: params must be finite or NaN"),
        (
            MAVPROXY_WPL.replace("3\t0\t3\t21", "3\t0\t9\t21"),
            r"line 5: frame 9 \(MAV_FRAME_BODY_OFFSET_NED\) is not supported",
        ),
        (
            MAVPROXY_WPL.replace("0\t1\t0\t16", "0\t1\t3\t16"),
            r"line 2: item 0 is the home position: expected command 16 \(NAV_WAYPOINT\) in "
            r"frame 0 \(MAV_FRAME_GLOBAL\), got command 16 in frame 3",
        ),
        (
            MAVPROXY_WPL.replace("488.000000\t1", "nan\t1"),
            r"line 2: home: home must be three finite numbers",
        ),
    ],
)
def test_bad_wpl(text: str, message: str) -> None:
    got = error(parse_wpl, text, "bad.waypoints")
    assert got.startswith("bad.waypoints: ")
    assert re.search(message, got), got


# ---------------------------------------------------------------------------- .toml goals


def test_goals_read() -> None:
    mission = parse_goals(GOALS_TOML, "goals.toml")
    assert (mission.vehicle, mission.world, mission.home) == ("copter", "aerial-train", None)
    takeoff, first, _ = mission.waypoints
    assert (takeoff.command, takeoff.frame, takeoff.z) == (TAKEOFF, LOCAL, -1.5)
    assert first == Waypoint(WP, LOCAL, (0, 0, 0, NAN), 2.0, -1.0, -1.5)
    goals = mission.to_goals(GEO)
    np.testing.assert_allclose(goals, [(2.0, -1.0, -1.5), (-3.0, 2.5, -2.0)])
    items = mission.to_mission_items(GEO)
    assert items[0].command is MissionCommand.NAV_TAKEOFF and items[0].position_ned[2] == -1.5
    assert math.isnan(items[1].yaw) and math.isnan(items[1].acceptance_radius_m)


def test_goals_rover_and_defaults() -> None:
    rover = parse_goals('vehicle = "rover"\n[[goal]]\nnorth = 1\neast = 2\n')
    [goal] = rover.to_goals(GEO)
    assert goal[:2].tolist() == [1.0, 2.0] and math.isnan(goal[2])
    copter = parse_goals("[[goal]]\nnorth = 1\neast = 2\nup = 3\n")
    assert copter.vehicle == "copter" and copter.world is None
    assert len(copter.waypoints) == 1


def test_goals_round_trip(tmp_path: Path) -> None:
    for text in (GOALS_TOML, 'vehicle = "rover"\n[[goal]]\nnorth = 1.5\neast = -2.0\n'):
        mission = parse_goals(text)
        assert parse_goals(format_goals(mission)) == mission
    rover = Mission(
        (
            Waypoint(WP, LOCAL, (0, 0, 0, NAN), 1.0, 2.0, NAN),
            Waypoint(WP, LOCAL, (0, 0, 0, NAN), -2.0, 0.4, -0.25),
        ),
        vehicle="rover",
        world="terrestrial-unknown",
    )
    path = tmp_path / "rover.toml"
    write_mission(rover, path)
    assert read_mission(path) == rover
    assert "up = 0.25" in path.read_text()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[[goal]\nnorth = 1", r"not valid TOML: .*line 1"),
        ("[[goal]]\nnorth = 1\neast = 2\nupp = 3\n", r"goal\[0\]\.upp: unknown field"),
        (
            "[[goal]]\nnorth = 1\neast = 2\nup = 1\n[[goal]]\neast = 2\nup = 1\n",
            r"goal\[1\]\.north: missing",
        ),
        ("[[goal]]\nnorth = 1\neast = 2\n", r"goal\[0\]\.up: missing \(a copter's goal needs"),
        ('[[goal]]\nnorth = "1"\neast = 2\nup = 1\n', r"goal\[0\]\.north: expected a number"),
        ("[[goal]]\nnorth = nan\neast = 2\nup = 1\n", r"goal\[0\]\.north: must be finite"),
        ('vehicle = "boat"\n[[goal]]\nnorth = 1\neast = 2\n', r"vehicle: must be one of"),
        ("vehicle = 2\n[[goal]]\nnorth = 1\neast = 2\n", r"vehicle: expected a string"),
        ("world = 1\n[[goal]]\nnorth = 1\neast = 2\nup = 1\n", r"world: expected a string"),
        (
            'vehicle = "rover"\ntakeoff_alt = 1\n[[goal]]\nnorth = 1\neast = 2\n',
            r"takeoff_alt: only a copter",
        ),
        (
            "takeoff_alt = -1\n[[goal]]\nnorth = 1\neast = 2\nup = 1\n",
            r"takeoff_alt: must be positive",
        ),
        ('vehicle = "copter"\n', r"goal: missing"),
        ("goal = []\n", r"goal: no goals"),
        ("goal = 3\n", r"goal: expected an array"),
        ("goal = [1]\n", r"goal\[0\]: expected an object/table"),
        ("home = [47, 8]\n[[goal]]\nnorth = 1\neast = 2\nup = 1\n", r"home: unknown field"),
    ],
)
def test_bad_goals(text: str, message: str) -> None:
    got = error(parse_goals, text, "bad.toml")
    assert got.startswith("bad.toml: ")
    assert re.search(message, got), got


def test_format_goals_refuses_what_it_cannot_hold() -> None:
    with pytest.raises(ValueError, match=r"waypoints\[0\]: a goal list's takeoff is"):
        format_goals(GLOBAL_MISSION)
    takeoff = parse_goals(GOALS_TOML).waypoints[0]
    with pytest.raises(ValueError, match=r"waypoints\[1\]: a goal list holds NAV_WAYPOINTs"):
        format_goals(Mission((takeoff, *GLOBAL_MISSION.waypoints[1:])))
    held = Mission((Waypoint(WP, LOCAL, (2.0, 0, 0, NAN), 1.0, 2.0, -1.0),))
    with pytest.raises(ValueError, match=r"waypoints\[0\]: a goal list"):
        format_goals(held)
    with pytest.raises(ValueError, match=r"waypoints\[0\]: a copter's goal needs a height"):
        format_goals(Mission((Waypoint(WP, LOCAL, (0, 0, 0, NAN), 1.0, 2.0, NAN),)))
    with pytest.raises(ValueError, match="at least one goal"):
        format_goals(Mission((takeoff,)))
    with pytest.raises(ValueError, match=r"waypoints\[0\]: a goal list's takeoff"):
        format_goals(Mission((takeoff,), vehicle="rover"))
    sunk = replace(takeoff, z=NAN)
    with pytest.raises(ValueError, match=r"waypoints\[0\]: a goal list's takeoff"):
        format_goals(Mission((sunk, *parse_goals(GOALS_TOML).waypoints[1:])))


# ---------------------------------------------------------------------------- conversions


def test_goals_to_plan_and_back() -> None:
    goals = parse_goals(GOALS_TOML)
    as_global = goals.to_global(GEO)
    assert as_global.home == (GEO.lat_deg, GEO.lon_deg, GEO.alt_m)
    assert {w.frame for w in as_global.waypoints} == {REL}
    assert as_global.waypoints[1].z == 1.5  # 1.5 m above home
    again = parse_plan(format_plan(as_global)).to_local_ned(GEO)
    assert again.world is None  # a .plan does not say
    for a, b in zip(again.waypoints, goals.waypoints, strict=True):
        assert (a.command, a.frame, a.params[:3]) == (b.command, b.frame, b.params[:3])
        np.testing.assert_allclose([a.x, a.y, a.z], [b.x, b.y, b.z], atol=1e-6)
    assert parse_goals(format_goals(again.to_local_ned(GEO))).waypoints[0] == goals.waypoints[0]
    # A home 1 m below the origin: heights above it grow by 1 m.
    assert goals.to_global(GEO, home_z=1.0).waypoints[1].z == 2.5


def test_plan_to_local_ned_matches_the_autopilot() -> None:
    mission = parse_plan(QGC_PLAN)
    local = mission.to_local_ned(GEO)
    assert local.waypoints[-1] == mission.waypoints[-1]  # RTL stays in MAV_FRAME_MISSION
    ours = [w for w in local.waypoints if w.command in (WP, LOITER)]
    for w, goal in zip(ours, mission.to_goals(GEO), strict=True):
        np.testing.assert_allclose([w.x, w.y, w.z], goal, atol=0.01)
    terrain = Mission((wp(47.0, 8.0, 10.0, frame=10),), source="t.plan")
    assert error(terrain.to_local_ned, GEO) == (
        "t.plan: waypoints[0]: frame 10 (MAV_FRAME_GLOBAL_TERRAIN_ALT) has no fixed altitude"
    )


def test_wire_items() -> None:
    wires = GLOBAL_MISSION.to_wire_items()
    assert (wires[0].x, wires[0].y, wires[0].z) == (0, 0, 5.0)  # no position: "here"
    assert (wires[1].x, wires[1].y) == (473979219, 85455940)
    assert (wires[3].x, wires[3].y) == (3000, -3333)  # 1e-4 m
    assert wires[2].autocontinue == 0 and all(w.current == 0 for w in wires)
    assert math.isnan(wires[0].param4)
    for i, wire in enumerate(wires):
        wire.message(1, 1, i).pack(mavlink.MAVLink(None))  # fits the message
    np.testing.assert_allclose(item_from_wire(wires[3], GEO, 0.0).position_ned, [0.3, -0.3333, -4])


def test_a_qgc_flight_speed_item_is_flown_and_is_no_goal() -> None:
    plan = json.loads(QGC_PLAN)
    speed = {"autoContinue": True, "command": 178, "doJumpId": 6, "frame": 2,
             "params": [1, 3, -1, 0, 0, 0, 0], "type": "SimpleItem"}  # fmt: skip
    plan["mission"]["items"].insert(1, speed)  # where QGC's mission settings put it
    mission = parse_plan(json.dumps(plan), "speed.plan")
    items = mission.to_mission_items(GEO)
    assert [i.command for i in items] == [22, 178, 16, 16, 19, 20]
    assert items[1].speed == SpeedChange(1.0, 3.0, -1.0)
    assert len(mission.to_goals(GEO)) == 3


def test_mission_items_refuse_what_navstack_cannot_fly() -> None:
    plan = json.loads(QGC_PLAN)
    servo = {"autoContinue": True, "command": 183, "doJumpId": 6, "frame": 2,
             "params": [1, 1500, 0, 0, 0, 0, 0], "type": "SimpleItem"}  # fmt: skip
    plan["mission"]["items"].insert(2, servo)
    mission = parse_plan(json.dumps(plan), "servo.plan")
    assert error(mission.to_mission_items, GEO) == (
        "servo.plan: waypoints[2]: command 183 is not supported"
    )
    assert error(mission.to_goals, GEO).startswith("servo.plan: waypoints[2]: ")
    paused = Mission((wp(47.3977, 8.5455, 5.0, autocontinue=False),), source="p.plan")
    assert "autocontinue 0 is not supported" in error(paused.to_mission_items, GEO)


def test_read_mission_errors(tmp_path: Path) -> None:
    assert error(read_mission, tmp_path / "m.kml") == (
        f"{tmp_path / 'm.kml'}: unknown mission file type '.kml' "
        "(known: .plan, .waypoints, .wpl, .txt, .toml)"
    )
    assert error(read_mission, tmp_path / "absent.plan").endswith(
        "cannot read: No such file or directory"
    )
    with pytest.raises(MissionFileError, match="unknown mission file type"):
        write_mission(GLOBAL_MISSION, tmp_path / "m.json")
    latin = tmp_path / "latin.toml"
    latin.write_bytes(b"world = '\xe9'\n")
    assert "cannot read" in error(read_mission, latin)


# ------------------------------------------------------------------ goals a policy can fly


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (("north = 2.0", "north = 6.0"), r"goal\[0\]: outside the arena \(±5 m\) of aerial-train"),
        (("east = -1.0", "east = -2.0"), r"goal\[0\]: inside an obstacle of aerial-train"),
        (("up = 1.5", "up = 5.5"), r"goal\[0\]: altitude 5\.5 m is not between 0 and"),
        (("up = 2.0", "up = -1"), r"goal\[1\]: altitude -1 m is not between 0 and"),
        (("takeoff_alt = 1.5", "takeoff_alt = 7"), r"takeoff_alt: 7 m is not below the arena"),
        (('world = "aerial-train"', 'world = "atlantis"'), r"world: no world named 'atlantis'"),
        (('world = "aerial-train"', 'world = "terrestrial-train"'), r"world: .* terrestrial robot"),
    ],
)
def test_a_goal_list_refuses_goals_its_world_has_no_room_for(
    edit: tuple[str, str], message: str
) -> None:
    got = error(parse_goals, GOALS_TOML.replace(*edit), "goals.toml")
    assert got.startswith("goals.toml: ") and re.search(message, got), got


def test_a_waypoint_without_a_position_is_no_goal() -> None:
    """A local waypoint at ``nan, nan`` went up as (0, 0) and became the policy's goal: it
    is refused, naming the waypoint (a global one the item conversion refuses already)."""
    here = MAVPROXY_WPL + "4\t0\t1\t16\t0\t0\t0\t0\tnan\tnan\t-1.5\t1\n"
    mission = parse_wpl(here, "here.waypoints")
    got = error(mission.to_goals, GEO)
    assert got == "here.waypoints: waypoints[3]: a goal needs a position: its x/latitude or " + (
        "y/longitude is NaN"
    )


# ---------------------------------------------------------------------------- fuzz

FUZZ_TEXTS = [(parse_plan, QGC_PLAN), (parse_wpl, MAVPROXY_WPL), (parse_goals, GOALS_TOML)]


@FUZZ
@given(st.data())
def test_fuzz_mutated_mission_files_load_or_are_refused(data: st.DataObject) -> None:
    """A mutated ``.plan``, ``QGC WPL`` or goal list is refused (MissionFileError), or is
    a mission whose goals are finite positions (or is refused when asked for them)."""
    parse, text = data.draw(st.sampled_from(FUZZ_TEXTS))
    try:
        mission = parse(data.draw(mutated(text)), "fuzz")
        goals = mission.to_goals(GEO)
    except MissionFileError as exc:
        assert str(exc).startswith("fuzz: ")
        return
    assert all(np.all(np.isfinite(goal[:2])) for goal in goals)
