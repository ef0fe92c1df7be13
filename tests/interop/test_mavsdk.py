"""MAVSDK (the in-process ``mavsdk`` 4.x binding, asyncio API) flies `navstack sitl`.

A standard MAVSDK script, unchanged: connect, wait for the health checks, arm, take off,
fly offboard, fly a mission, land. Where the vehicle ends up is checked, and durations
are measured in *sim* time: a pymavlink listener on the offboard-API link reads the
vehicle's ``time_boot_ms``, so the expected distances do not depend on how well the
machine keeps the speedup.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import pytest

from tests.interop.harness import Peer, Sitl, peer, running_sitl

mavsdk = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan  # noqa: E402
from mavsdk.asyncio.plugins.offboard import (  # noqa: E402
    OffboardAsync,
    VelocityBodyYawspeed,
    VelocityNedYaw,
)
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync  # noqa: E402

pytestmark = [pytest.mark.sitl, pytest.mark.slow, pytest.mark.timeout(180)]

SPEEDUP = "3"
"""Sim seconds per wall second: MAVSDK's timeouts and its 20 Hz setpoint stream are in
wall time (at 3x a setpoint every 0.15 s of sim time, against COM_OF_LOSS_T 1 s)."""
T = TypeVar("T")


class Drone:
    """One MAVSDK system and its plugins, plus the sim-time listener."""

    def __init__(self, system: Any, watch: Peer) -> None:
        self.system = system
        self.action = ActionAsync(system)
        self.telemetry = TelemetryAsync(system)
        self.offboard = OffboardAsync(system)
        self.mission = MissionAsync(system)
        self.watch = watch

    async def sim_ms(self) -> int:
        """The vehicle's time now [ms] (the listener is pumped by :func:`listen`)."""
        return self.watch.time_boot_ms

    async def until(self, what: str, check: Callable[[], Awaitable[T]], timeout: float) -> T:
        """Poll ``check`` (every 20 ms) until it returns something truthy."""

        async def poll() -> T:
            while not (value := await check()):
                await asyncio.sleep(0.02)
            return value

        try:
            return await asyncio.wait_for(poll(), timeout)
        except TimeoutError:
            raise AssertionError(
                f"timed out after {timeout} s waiting for {what}; texts {self.watch.texts[-6:]}"
            ) from None

    async def sim_sleep(self, seconds: float) -> None:
        """Wait ``seconds`` of sim time."""
        end = await self.sim_ms() + seconds * 1e3

        async def done() -> bool:
            return await self.sim_ms() >= end

        await self.until(f"{seconds} s of sim time", done, 10 + seconds)

    async def position(self) -> np.ndarray:
        pv = await self.telemetry.position_velocity_ned()
        p = pv.position
        return np.array([p.north_m, p.east_m, p.down_m])

    async def settled(self, after_s: float = 1.0, over_s: float = 1.0) -> np.ndarray:
        """Where the vehicle is, ``after_s`` of sim time from now (an overshoot is over),
        averaged over ``over_s`` more: a hover wanders by a few decimetres with its
        estimate, so one sample would not do."""
        await self.sim_sleep(after_s)
        end = await self.sim_ms() + over_s * 1e3
        samples = []
        while await self.sim_ms() < end:
            samples.append(await self.position())
            await asyncio.sleep(0.03)
        return np.mean(samples, axis=0)

    async def mode_is(self, mode: FlightMode, timeout: float = 10.0) -> None:
        async def check() -> bool:
            return await self.telemetry.flight_mode() == mode

        await self.until(f"flight mode {mode.name}", check, timeout)

    async def ready(self) -> None:
        """What MAVSDK's examples wait for before arming."""

        async def healthy() -> bool:
            h = await self.telemetry.health()
            return h.is_global_position_ok and h.is_home_position_ok and h.is_armable

        await self.until("health: global position, home, armable", healthy, 20.0)

    async def disarmed_on_ground(self, timeout: float = 30.0) -> None:
        async def check() -> bool:
            return not await self.telemetry.armed()

        await self.until("disarmed", check, timeout)
        assert await self.telemetry.landed_state() == LandedState.ON_GROUND


async def connect(sitl: Sitl, watch: Peer) -> tuple[Any, Drone]:
    config = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    instance = mavsdk.Mavsdk(config)
    await instance.add_any_connection(f"udpin://127.0.0.1:{sitl.gcs_port}")
    system = await instance.first_autopilot(timeout_s=15.0)
    assert system is not None, "MAVSDK found no autopilot"
    assert await system.get_system_id() == sitl.sysid
    return instance, Drone(system, watch)


async def listen(watch: Peer) -> None:
    """Keep reading the listener, so its socket never fills up with stale telemetry."""
    while True:
        watch.pump(0.0)
        await asyncio.sleep(0.005)


def fly(sitl: Sitl, scenario: Callable[[Drone], Awaitable[T]], timeout: float = 120.0) -> T:
    """Run ``scenario`` with a connected Drone; MAVSDK torn down after."""

    async def main() -> T:
        with peer(sitl.offboard_port, sitl.sysid) as watch:
            listener = asyncio.create_task(listen(watch))
            instance, drone = await connect(sitl, watch)
            try:
                return await asyncio.wait_for(scenario(drone), timeout)
            finally:
                listener.cancel()
                instance.destroy()

    return asyncio.run(main())


async def take_off(drone: Drone) -> np.ndarray:
    await drone.ready()
    await drone.action.arm()
    await drone.action.takeoff()

    async def hovering() -> bool:  # PX4 loiters once the takeoff is done
        return (
            await drone.telemetry.in_air()
            and (await drone.position())[2] < -1.5
            and await drone.telemetry.flight_mode() == FlightMode.HOLD
        )

    await drone.until("the takeoff to end in HOLD, in the air", hovering, 20.0)
    return await drone.settled()


async def land(drone: Drone) -> np.ndarray:
    await drone.action.land()
    await drone.disarmed_on_ground()
    return await drone.position()


def test_copter_offboard_velocity_moves_north_by_v_times_t(tmp_path: Path) -> None:
    speed, seconds = 1.0, 4.0

    async def scenario(drone: Drone) -> dict[str, Any]:
        hover = await take_off(drone)
        await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await drone.offboard.start()
        await drone.mode_is(FlightMode.OFFBOARD)
        start = await drone.position()
        start_ms = await drone.sim_ms()
        await drone.offboard.set_velocity_ned(VelocityNedYaw(speed, 0.0, 0.0, 0.0))
        await drone.sim_sleep(seconds)
        flown_ms = await drone.sim_ms() - start_ms
        await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        stopped = await drone.settled()
        await drone.offboard.stop()
        await drone.mode_is(FlightMode.HOLD)
        landed = await land(drone)
        return {"hover": hover, "start": start, "stopped": stopped, "landed": landed,
                "flown_s": flown_ms / 1e3}  # fmt: skip

    with running_sitl(tmp_path, speedup=SPEEDUP, extra=("--start=-3,0",)) as sitl:
        r = fly(sitl, scenario)
    moved = r["stopped"] - r["start"]
    expected = speed * r["flown_s"]
    print(
        f"\nMAVSDK copter: hover at {np.round(r['hover'], 2)}, flew {moved[0]:.2f} m north "
        f"(expected {expected:.2f} m for {r['flown_s']:.2f} s sim at {speed} m/s), "
        f"{moved[1]:+.2f} m east, {moved[2]:+.2f} m down; landed at {np.round(r['landed'], 2)}"
    )
    assert r["hover"][2] < -1.5  # took off
    assert moved[0] == pytest.approx(expected, abs=0.2 * expected)
    assert abs(moved[1]) < 0.5  # vy 0, but the estimate wanders (GPS noise)
    assert abs(moved[2]) < 0.8  # no altitude hold in a velocity setpoint: estimate drift
    # LAND holds the spot it started at, as well as the estimate it follows does.
    assert np.linalg.norm(r["landed"][:2] - r["stopped"][:2]) < 0.8
    assert abs(r["landed"][2]) < 0.6  # on the ground (estimated: the start was at 0)


def test_goto_location_flies_at_the_current_speed_set(tmp_path: Path) -> None:
    """MAVSDK's set_current_speed (DO_CHANGE_SPEED) then goto_location (DO_REPOSITION)."""
    from autopilot.geodesy import GeoReference

    geo, speed, seconds = GeoReference(), 0.5, 3.0

    async def scenario(drone: Drone) -> dict[str, Any]:
        hover = await take_off(drone)
        await drone.action.set_current_speed(speed)
        lat, lon, _ = geo.to_geodetic(np.array([hover[0] + 3.0, hover[1], 0.0]))
        start = await drone.position()
        await drone.action.goto_location(lat, lon, geo.alt_m - hover[2], 0.0)
        await drone.sim_sleep(seconds)
        moved = await drone.position() - start
        end = await drone.settled(6.0)
        landed = await land(drone)
        return {"hover": hover, "moved": moved, "end": end, "landed": landed}

    with running_sitl(tmp_path, speedup=SPEEDUP, extra=("--start=-3,0",)) as sitl:
        r = fly(sitl, scenario)
    print(
        f"\nMAVSDK goto at {speed} m/s: {r['moved'][0]:.2f} m north in {seconds} s sim "
        f"(at MPC_XY_CRUISE, 1 m/s: {seconds:.1f} m), ended at {np.round(r['end'], 2)}"
    )
    # The go-to accelerates at MPC_ACC_HOR's pace to 0.5 m/s: a little under v * t.
    assert speed * seconds - 0.5 < r["moved"][0] < speed * seconds + 0.2
    assert np.linalg.norm(r["end"][:2] - r["hover"][:2] - np.array([3.0, 0.0])) < 0.5
    assert abs(r["landed"][2]) < 0.6


def test_rover_offboard_body_velocity_and_yaw_rate_drives_an_arc(tmp_path: Path) -> None:
    forward, yaw_rate_deg, seconds = 0.3, -15.0, 4.0  # 0.3 m/s: RD_MAX_SPEED

    async def scenario(drone: Drone) -> dict[str, Any]:
        await drone.ready()
        start = await drone.position()
        heading0 = (await drone.telemetry.heading()).heading_deg
        await drone.action.arm()
        await drone.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
        await drone.offboard.start()
        await drone.mode_is(FlightMode.OFFBOARD)
        start_ms = await drone.sim_ms()
        await drone.offboard.set_velocity_body(
            VelocityBodyYawspeed(forward, 0.0, 0.0, yaw_rate_deg)
        )
        await drone.sim_sleep(seconds)
        driven_ms = await drone.sim_ms() - start_ms
        await drone.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
        end = await drone.settled(1.0, 0.3)
        heading1 = (await drone.telemetry.heading()).heading_deg
        await drone.offboard.stop()
        await drone.action.disarm()
        await drone.disarmed_on_ground(5.0)
        return {"start": start, "end": end, "turned": heading1 - heading0,
                "driven_s": driven_ms / 1e3}  # fmt: skip

    with running_sitl(tmp_path, vehicle="rover", speedup=SPEEDUP, extra=("--start=-2,-1",)) as sitl:
        r = fly(sitl, scenario)
    moved = r["end"] - r["start"]
    turned = math.remainder(r["turned"], 360.0)
    expected_turn = yaw_rate_deg * r["driven_s"]
    print(
        f"\nMAVSDK rover: from {np.round(r['start'][:2], 2)} to {np.round(r['end'][:2], 2)}: "
        f"{np.linalg.norm(moved[:2]):.2f} m, turned {turned:.1f} deg (commanded "
        f"{expected_turn:.1f} deg over {r['driven_s']:.2f} s sim at {forward} m/s)"
    )
    # The chord of the arc, a little short of v·t: the speed ramps up at RD_MAX_ACCEL.
    assert 0.6 * forward * r["driven_s"] < np.linalg.norm(moved[:2]) < forward * r["driven_s"]
    assert moved[0] > 0.5  # it set off north, its heading at the start
    assert moved[1] < 0.0  # and curved left (negative yaw rate)
    assert turned == pytest.approx(expected_turn, abs=0.15 * abs(expected_turn))


def waypoints() -> list[tuple[float, float]]:
    """North, east of each waypoint [m]: along the arena's east axis, 2 m from every
    cylinder (at (±2, ±2), r 0.6)."""
    return [(0.0, 0.0), (0.0, 2.5), (0.0, -2.5)]


def test_mission_flies_to_the_last_waypoint(tmp_path: Path) -> None:
    from autopilot.geodesy import GeoReference

    geo, altitude = GeoReference(), 2.5
    # MAVSDK uploads a speed as a DO_CHANGE_SPEED item before the first waypoint that has
    # it and before each where it changes, and downloads it back onto the waypoints.
    speeds = [0.8, 0.8, 0.5]
    items = []
    for (north, east), speed in zip(waypoints(), speeds, strict=True):
        lat, lon, _ = geo.to_geodetic(np.array([north, east, 0.0]))
        items.append(
            MissionItem(
                latitude_deg=lat,
                longitude_deg=lon,
                relative_altitude_m=altitude,
                speed_m_s=speed,
                is_fly_through=False,
                acceptance_radius_m=0.3,
            )
        )

    async def scenario(drone: Drone) -> dict[str, Any]:
        await drone.mission.upload_mission(MissionPlan(items))
        downloaded = await drone.mission.download_mission()
        await drone.ready()
        await drone.action.arm()
        await drone.mission.start_mission()
        await drone.mode_is(FlightMode.MISSION)
        await drone.until("the mission to finish", drone.mission.is_mission_finished, 60.0)
        progress = await drone.mission.mission_progress()
        end = await drone.settled(1.5, 2.0)
        landed = await land(drone)
        return {"downloaded": downloaded, "end": end, "landed": landed,
                "progress": (progress.current, progress.total)}  # fmt: skip

    with running_sitl(tmp_path, speedup=SPEEDUP, extra=("--start=-3,0",)) as sitl:
        r = fly(sitl, scenario)
    last = np.array([*waypoints()[-1], -altitude])
    print(
        f"\nMAVSDK mission: {len(items)} waypoints, progress {r['progress']}, ended at "
        f"{np.round(r['end'], 2)} (last waypoint {last}), landed at {np.round(r['landed'], 2)}"
    )
    got = r["downloaded"].mission_items
    assert len(got) == len(items)
    for sent, back in zip(items, got, strict=True):
        assert back.latitude_deg == pytest.approx(sent.latitude_deg, abs=1e-7)
        assert back.longitude_deg == pytest.approx(sent.longitude_deg, abs=1e-7)
        assert back.relative_altitude_m == pytest.approx(altitude, abs=1e-3)
        assert back.speed_m_s == pytest.approx(sent.speed_m_s)
    assert r["progress"] == (len(items), len(items))
    # navstack holds where the vehicle is once the last item's hold time (MAVSDK sends
    # 0.5 s) is over, i.e. past the waypoint if it overshot, not at the waypoint as PX4
    # does: 0.3 to 0.6 m off here, hence 0.8 m.
    assert np.linalg.norm(r["end"][:2] - last[:2]) < 0.8
    assert abs(r["end"][2] - last[2]) < 0.6
    assert np.linalg.norm(r["landed"][:2] - r["end"][:2]) < 0.8
    assert abs(r["landed"][2]) < 0.6
