"""Telemetry on real frames: every message round trips, and carries the vehicle's state.

The source is a real :class:`~sitl.vehicle.SimulatedVehicle`, aligned for 3 s of sim time.
"""

from __future__ import annotations

import importlib.metadata
import math
from dataclasses import replace

import numpy as np
import pytest
from pymavlink import mavutil

from autopilot.commander import Failsafe
from autopilot.firmware import IDLE_THROTTLE
from autopilot.hardware import BatterySample, GpsFixType, GpsSample, LidarScan
from autopilot.mavlink import SERVICE_CAPABILITIES, Address, Message, mavlink
from autopilot.mavlink.streams import StreamScheduler
from autopilot.mavlink.telemetry import (
    OBSTACLE_SLOTS,
    SIM_EPOCH_UNIX_US,
    UID_PREFIX,
    UINT16_MAX,
    Telemetry,
    answer_timesync,
    obstacle_distance_layout,
)
from autopilot.modes import FlightMode, VehicleKind
from sitl.state import VehicleState
from sitl.vehicle import SimulatedVehicle, VehicleConfig
from sitl.world import load_world
from tests.autopilot.mavlink import Link, f32, same_float

WORLDS = {VehicleKind.COPTER: "aerial-train", VehicleKind.ROVER: "terrestrial-train"}
PX4_CUSTOM_MODE = {
    FlightMode.POSCTL: 3 << 16,
    FlightMode.OFFBOARD: 6 << 16,
    FlightMode.TAKEOFF: 4 << 16 | 2 << 24,
    FlightMode.HOLD: 4 << 16 | 3 << 24,
    FlightMode.MISSION: 4 << 16 | 4 << 24,
    FlightMode.RTL: 4 << 16 | 5 << 24,
    FlightMode.LAND: 4 << 16 | 6 << 24,
}
"""PX4's px4_custom_mode.h, written out: custom_mode = main << 16 | sub << 24."""
MAVUTIL_NAME = {
    FlightMode.POSCTL: "POSCTL",
    FlightMode.OFFBOARD: "OFFBOARD",
    FlightMode.TAKEOFF: "TAKEOFF",
    FlightMode.HOLD: "LOITER",
    FlightMode.MISSION: "MISSION",
    FlightMode.RTL: "RTL",
    FlightMode.LAND: "LAND",
}
AUTO_FLAGS = (
    mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
)
PREARM = mavlink.MAV_SYS_STATUS_PREARM_CHECK


Vehicle = SimulatedVehicle


class NoTruth(SimulatedVehicle):
    """A source without ground truth (a real vehicle)."""

    @property
    def truth(self) -> VehicleState | None:  # type: ignore[override]  # a real vehicle has none
        return None


def make(kind: VehicleKind, seconds: float = 3.0, cls: type[Vehicle] = Vehicle) -> Vehicle:
    vehicle = cls(VehicleConfig(kind, load_world(WORLDS[kind]), lidar_engine="numpy"))
    vehicle.run(seconds)
    return vehicle


@pytest.fixture(scope="module", params=list(VehicleKind), ids=lambda kind: kind.value)
def aligned(request: pytest.FixtureRequest) -> Vehicle:
    """A vehicle whose estimator has aligned, disarmed; tests must not change it."""
    return make(request.param)


@pytest.fixture(scope="module")
def copter() -> Vehicle:
    """An aligned copter, disarmed; tests must not change it."""
    return make(VehicleKind.COPTER)


@pytest.fixture
def fresh_copter() -> Vehicle:
    """An aligned copter a test may change."""
    return make(VehicleKind.COPTER)


def down(msg: Message) -> Message:
    """``msg`` as a ground station decodes it from the vehicle's frame."""
    decoded = Link().down([msg])
    assert len(decoded) == 1
    assert decoded[0].get_type() == msg.get_type()
    return decoded[0]


def same_field(sent: object, received: object) -> bool:
    if isinstance(sent, float):
        assert isinstance(received, float)
        return same_float(f32(sent), received)
    if isinstance(sent, list | tuple):
        assert isinstance(received, list)
        return len(sent) == len(received) and all(
            same_field(a, b) for a, b in zip(sent, received, strict=True)
        )
    return sent == received


# ---------------------------------------------------------------------------- frames


def test_every_message_round_trips_through_real_frames(aligned: Vehicle) -> None:
    telemetry = Telemetry(aligned)
    factories = {**telemetry.factories(), "SIM_STATE": telemetry.sim_state}
    built = 0
    for name, factory in factories.items():
        built_now = factory()
        assert built_now is not None, name  # HOME_POSITION too: where it stands, before arming
        for msg in built_now if isinstance(built_now, list) else [built_now]:
            received = down(msg)
            for field in msg.get_fieldnames():
                sent, got = getattr(msg, field), getattr(received, field)
                assert same_field(sent, got), (name, field, sent, got)
        built += 1
    assert built == len(factories)


def test_before_alignment_only_state_messages_are_built() -> None:
    vehicle = make(VehicleKind.COPTER, seconds=0.0)
    built = {name for name, factory in Telemetry(vehicle).factories().items() if factory()}
    assert built == {
        "HEARTBEAT",
        "SYS_STATUS",
        "EXTENDED_SYS_STATE",
        "SYSTEM_TIME",
        "AUTOPILOT_VERSION",
    }


def test_the_factories_feed_the_stream_scheduler(aligned: Vehicle) -> None:
    streams = StreamScheduler()
    for name, factory in Telemetry(aligned).factories().items():
        streams.register(name, factory)
    sent = {m.get_type() for m in streams.poll(aligned.clock.now_us)}
    assert {"HEARTBEAT", "SYS_STATUS", "ATTITUDE", "GLOBAL_POSITION_INT", "GPS_RAW_INT"} <= sent
    assert "HOME_POSITION" in sent  # aligned: the home arming will set, as PX4 sends it


# ---------------------------------------------------------------------------- state


@pytest.mark.parametrize("mode", list(FlightMode), ids=lambda mode: mode.name)
def test_heartbeat_custom_mode_is_px4s(copter: Vehicle, mode: FlightMode) -> None:
    commander = copter.firmware.commander
    previous, commander.mode = commander.mode, mode
    try:
        msg = down(Telemetry(copter).heartbeat())
    finally:
        commander.mode = previous
    assert msg.custom_mode == PX4_CUSTOM_MODE[mode] == mode.custom_mode
    assert mavutil.mode_string_v10(msg) == MAVUTIL_NAME[mode]
    assert msg.autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    flags = msg.base_mode & ~mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if mode is FlightMode.POSCTL:
        expected = (
            mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        )
    elif mode is FlightMode.OFFBOARD:
        expected = mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    else:
        expected = AUTO_FLAGS
    assert flags == expected


def test_heartbeat_type_per_vehicle(aligned: Vehicle) -> None:
    expected = {
        VehicleKind.COPTER: mavlink.MAV_TYPE_QUADROTOR,
        VehicleKind.ROVER: mavlink.MAV_TYPE_GROUND_ROVER,
    }
    assert down(Telemetry(aligned).heartbeat()).type == expected[aligned.config.kind]


def test_heartbeat_armed_flag_and_system_status(fresh_copter: Vehicle) -> None:
    telemetry = Telemetry(fresh_copter)
    disarmed = down(telemetry.heartbeat())
    assert not disarmed.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert disarmed.system_status == mavlink.MAV_STATE_STANDBY
    commander = fresh_copter.firmware.commander
    assert commander.arm().accepted
    armed = down(telemetry.heartbeat())
    assert armed.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert armed.system_status == mavlink.MAV_STATE_ACTIVE
    commander.failsafe = Failsafe("battery critical", fresh_copter.clock.now_us)
    assert down(telemetry.heartbeat()).system_status == mavlink.MAV_STATE_CRITICAL


def test_sys_status_prearm_bit_follows_the_commander(fresh_copter: Vehicle) -> None:
    telemetry = Telemetry(fresh_copter)
    commander = fresh_copter.firmware.commander
    assert commander.prearm_failure() is None
    ready = down(telemetry.sys_status())
    assert ready.onboard_control_sensors_present & PREARM
    assert ready.onboard_control_sensors_enabled & PREARM
    assert ready.onboard_control_sensors_health & PREARM
    geofence = commander.geofence
    assert geofence is not None
    commander.geofence = replace(geofence, north_min=1e3, north_max=2e3)
    assert commander.prearm_failure() == "outside the geofence"
    blocked = down(telemetry.sys_status())
    assert not blocked.onboard_control_sensors_health & PREARM
    assert blocked.onboard_control_sensors_present & PREARM
    assert commander.arm(force=True).accepted  # "always healthy when armed"
    assert down(telemetry.sys_status()).onboard_control_sensors_health & PREARM
    commander.geofence = geofence


def test_sys_status_before_any_state_is_not_armable() -> None:
    msg = down(Telemetry(make(VehicleKind.COPTER, seconds=0.0)).sys_status())
    assert not msg.onboard_control_sensors_health & PREARM
    assert not msg.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_AHRS
    assert msg.voltage_battery == UINT16_MAX
    assert msg.current_battery == -1
    assert msg.battery_remaining == -1


def test_sys_status_sensors_and_battery(aligned: Vehicle) -> None:
    msg = down(Telemetry(aligned).sys_status())
    sensors = (
        mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
        | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
        | mavlink.MAV_SYS_STATUS_SENSOR_GPS
        | mavlink.MAV_SYS_STATUS_AHRS
        | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    )
    baro = mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    assert msg.onboard_control_sensors_present & sensors == sensors
    assert bool(msg.onboard_control_sensors_present & baro) == (
        aligned.config.kind is VehicleKind.COPTER
    )
    assert msg.onboard_control_sensors_enabled == msg.onboard_control_sensors_present
    assert msg.onboard_control_sensors_health == msg.onboard_control_sensors_present
    battery = aligned.firmware.last_battery
    assert battery is not None
    assert msg.voltage_battery == round(battery.voltage_v * 1000)
    assert msg.current_battery == round(battery.current_a * 100)
    assert msg.battery_remaining == math.ceil(battery.remaining * 100)


def test_sys_status_gps_unhealthy_without_a_fix(fresh_copter: Vehicle) -> None:
    gps = fresh_copter.firmware.last_gps
    assert gps is not None
    fresh_copter.firmware.last_gps = replace(gps, fix_type=GpsFixType.NO_FIX)
    msg = down(Telemetry(fresh_copter).sys_status())
    assert msg.onboard_control_sensors_present & mavlink.MAV_SYS_STATUS_SENSOR_GPS
    assert not msg.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_GPS


def test_extended_sys_state(fresh_copter: Vehicle) -> None:
    msg = down(Telemetry(fresh_copter).extended_sys_state())
    assert msg.vtol_state == mavlink.MAV_VTOL_STATE_UNDEFINED
    assert msg.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND


# ---------------------------------------------------------------------------- estimate


def test_attitude_and_local_position_are_the_estimate(aligned: Vehicle) -> None:
    telemetry = Telemetry(aligned)
    now = aligned.firmware.ekf.kinematics()
    imu = aligned.firmware.last_imu
    assert imu is not None
    attitude = down(telemetry.attitude())
    quaternion = down(telemetry.attitude_quaternion())
    local = down(telemetry.local_position_ned())
    assert attitude.time_boot_ms == local.time_boot_ms == now.time_us // 1000
    assert attitude.yaw == pytest.approx(now.yaw, abs=1e-6)
    rates = imu.gyro_frd - np.array(now.gyro_bias)
    assert [attitude.rollspeed, attitude.pitchspeed, attitude.yawspeed] == pytest.approx(
        rates, abs=1e-6
    )
    q = [quaternion.q1, quaternion.q2, quaternion.q3, quaternion.q4]
    assert q == pytest.approx(now.quaternion, abs=1e-6)
    assert [local.x, local.y, local.z] == pytest.approx(now.position_ned, abs=1e-5)
    assert [local.vx, local.vy, local.vz] == pytest.approx(now.velocity_ned, abs=1e-6)


def test_global_position_is_the_geodetic_estimate(aligned: Vehicle) -> None:
    msg = down(Telemetry(aligned).global_position_int())
    now = aligned.firmware.ekf.kinematics()
    lat, lon, alt = aligned.config.geo.to_geodetic(np.array(now.position_ned))
    assert abs(msg.lat * 1e-7 - lat) <= 1e-7
    assert abs(msg.lon * 1e-7 - lon) <= 1e-7
    assert msg.alt == round(alt * 1000)
    assert msg.relative_alt == round(-now.position_ned[2] * 1000)  # no home: the origin
    assert [msg.vx, msg.vy, msg.vz] == [round(v * 100) for v in now.velocity_ned]
    assert msg.hdg == round(math.degrees(now.yaw) % 360 * 100) % 36000
    assert 0 <= msg.hdg < 36000


def test_home_position_and_relative_altitude_after_arming(fresh_copter: Vehicle) -> None:
    telemetry = Telemetry(fresh_copter)
    # Before arming, as PX4: the home arming will set, where the vehicle stands.
    standing = fresh_copter.firmware.ekf.kinematics().position_ned
    before = down(telemetry.home_position())
    assert [before.x, before.y, before.z] == pytest.approx(standing, abs=1e-5)
    assert fresh_copter.firmware.commander.arm().accepted
    home_ned = fresh_copter.firmware.commander.home_ned
    assert home_ned is not None
    home = down(telemetry.home_position())
    lat, lon, alt = fresh_copter.config.geo.to_geodetic(home_ned)
    assert (home.latitude, home.longitude, home.altitude) == (
        round(lat * 1e7),
        round(lon * 1e7),
        round(alt * 1000),
    )
    assert [home.x, home.y, home.z] == pytest.approx(home_ned, abs=1e-5)
    assert list(home.q) == [1.0, 0.0, 0.0, 0.0]
    assert (home.approach_x, home.approach_y, home.approach_z) == (0.0, 0.0, 0.0)
    now = fresh_copter.firmware.ekf.kinematics()
    relative = (home_ned[2] - now.position_ned[2]) * 1000
    assert down(telemetry.global_position_int()).relative_alt == round(relative)


def test_vfr_hud(fresh_copter: Vehicle) -> None:
    telemetry = Telemetry(fresh_copter)
    now = fresh_copter.firmware.ekf.kinematics()
    msg = down(telemetry.vfr_hud())
    assert msg.groundspeed == pytest.approx(math.hypot(*now.velocity_ned[:2]), abs=1e-6)
    assert msg.heading == round(math.degrees(now.yaw) % 360) % 360
    assert msg.alt == pytest.approx(fresh_copter.config.geo.alt_m - now.position_ned[2])
    assert msg.climb == pytest.approx(-now.velocity_ned[2], abs=1e-6)
    assert msg.throttle == 0  # disarmed
    assert fresh_copter.firmware.commander.arm().accepted
    fresh_copter.run(0.1)  # the commander's next step idles the motors
    assert down(telemetry.vfr_hud()).throttle == round(100 * IDLE_THROTTLE)


def test_estimator_status_is_the_estimators(aligned: Vehicle) -> None:
    status = aligned.firmware.ekf.status()
    msg = down(Telemetry(aligned).estimator_status())
    assert msg.time_usec == status.time_us
    assert msg.flags == int(status.flags)
    assert msg.vel_ratio == f32(status.vel_ratio)
    assert msg.pos_horiz_ratio == f32(status.pos_horiz_ratio)
    assert msg.pos_vert_ratio == f32(status.pos_vert_ratio)
    assert msg.mag_ratio == f32(status.mag_ratio)
    assert msg.pos_horiz_accuracy == f32(status.pos_horiz_accuracy)
    assert msg.pos_vert_accuracy == f32(status.pos_vert_accuracy)


def test_altitude(aligned: Vehicle) -> None:
    msg = down(Telemetry(aligned).altitude())
    now = aligned.firmware.ekf.kinematics()
    gps = aligned.firmware.last_gps
    assert gps is not None
    assert msg.altitude_monotonic == f32(gps.alt_m)
    assert msg.altitude_amsl == f32(aligned.config.geo.alt_m - now.position_ned[2])
    assert msg.altitude_local == f32(-now.position_ned[2])
    assert msg.altitude_relative == f32(-now.position_ned[2])
    assert math.isnan(msg.altitude_terrain)
    assert msg.bottom_clearance < 0


# ---------------------------------------------------------------------------- sensors


def test_gps_raw_int_is_the_last_sample(aligned: Vehicle) -> None:
    gps = aligned.firmware.last_gps
    assert gps is not None
    msg = down(Telemetry(aligned).gps_raw_int())
    assert msg.time_usec == gps.time_us
    assert msg.fix_type == mavlink.GPS_FIX_TYPE_3D_FIX
    assert (msg.lat, msg.lon, msg.alt) == (
        round(gps.lat_deg * 1e7),
        round(gps.lon_deg * 1e7),
        round(gps.alt_m * 1000),
    )
    assert (msg.eph, msg.epv) == (UINT16_MAX, UINT16_MAX)  # DOPs: not reported
    assert (msg.h_acc, msg.v_acc) == (round(gps.eph_m * 1000), round(gps.epv_m * 1000))
    assert msg.vel_acc == round(gps.speed_accuracy_mps * 1000)
    north, east = float(gps.vel_ned[0]), float(gps.vel_ned[1])
    assert msg.vel == round(math.hypot(north, east) * 100)
    assert msg.cog == round(math.degrees(math.atan2(east, north)) % 360 * 100) % 36000
    assert msg.satellites_visible == gps.satellites


def test_gps_raw_int_without_a_fix(fresh_copter: Vehicle) -> None:
    fresh_copter.firmware.last_gps = GpsSample(
        time_us=1, fix_type=GpsFixType.NO_FIX, lat_deg=0.0, lon_deg=0.0, alt_m=0.0,
        vel_ned=np.zeros(3), eph_m=99.0, epv_m=99.0, speed_accuracy_mps=9.0, satellites=0,
    )  # fmt: skip
    msg = down(Telemetry(fresh_copter).gps_raw_int())
    assert msg.fix_type == mavlink.GPS_FIX_TYPE_NO_FIX
    assert (msg.vel, msg.cog) == (UINT16_MAX, UINT16_MAX)
    assert msg.h_acc == 99_000


def test_battery_status_and_charge_state(fresh_copter: Vehicle) -> None:
    telemetry = Telemetry(fresh_copter)
    battery = fresh_copter.firmware.last_battery
    assert battery is not None
    msg = down(telemetry.battery_status())
    assert list(msg.voltages) == [round(battery.voltage_v * 1000)] + [UINT16_MAX] * 9
    assert msg.current_battery == round(battery.current_a * 100)
    assert msg.battery_remaining == math.ceil(battery.remaining * 100)
    assert msg.charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_OK
    assert (msg.current_consumed, msg.energy_consumed) == (-1, -1)
    assert msg.temperature == 0x7FFF
    params = fresh_copter.firmware.commander.params
    states = {
        params.battery_critical: mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL,
        params.battery_emergency: mavlink.MAV_BATTERY_CHARGE_STATE_EMERGENCY,
    }
    for remaining, state in states.items():
        fresh_copter.firmware.last_battery = BatterySample(1, 13.9, 20.0, remaining)
        assert down(telemetry.battery_status()).charge_state == state


def test_battery_above_65_volts_spills_into_cell_1(fresh_copter: Vehicle) -> None:
    fresh_copter.firmware.last_battery = BatterySample(1, 70.0, 1.0, 0.5)
    voltages = list(down(Telemetry(fresh_copter).battery_status()).voltages)
    assert voltages[:3] == [UINT16_MAX - 1, 70_000 - (UINT16_MAX - 1), UINT16_MAX]


def test_obstacle_distance_maps_back_onto_the_lidar_beams(aligned: Vehicle) -> None:
    scan = aligned.firmware.last_scan
    assert scan is not None
    msg = down(Telemetry(aligned).obstacle_distance())
    assert msg.sensor_type == mavlink.MAV_DISTANCE_SENSOR_LASER
    assert msg.frame == mavlink.MAV_FRAME_BODY_FRD
    assert msg.time_usec == scan.time_us
    assert (msg.min_distance, msg.max_distance) == (
        round(scan.min_range_m * 100),
        round(scan.max_range_m * 100),
    )
    beams = len(scan.angles_rad)
    angles = [msg.angle_offset + slot * msg.increment_f for slot in range(beams)]
    assert angles == pytest.approx(np.degrees(scan.angles_rad), abs=1e-9)
    for slot, metres in enumerate(scan.ranges_m):
        expected = msg.max_distance + 1 if metres >= scan.max_range_m else round(metres * 100)
        assert msg.distances[slot] == expected
    assert list(msg.distances[beams:]) == [UINT16_MAX] * (OBSTACLE_SLOTS - beams)


def test_obstacle_distance_layout_of_both_lidars(aligned: Vehicle) -> None:
    scan = aligned.firmware.last_scan
    assert scan is not None
    expected = {VehicleKind.COPTER: (-128.25, 13.5), VehicleKind.ROVER: (0.0, 36.0)}
    layout = obstacle_distance_layout(scan)
    assert (layout.offset_deg, layout.increment_deg) == expected[aligned.config.kind]
    assert layout.beams == tuple(range(len(scan.ranges_m)))
    msg = down(Telemetry(aligned).obstacle_distance())
    assert (msg.angle_offset, msg.increment_f) == expected[aligned.config.kind]  # exact in float32
    assert msg.increment == round(expected[aligned.config.kind][1])


def test_a_beam_without_return_reads_no_obstacle(fresh_copter: Vehicle) -> None:
    scan = fresh_copter.firmware.last_scan
    assert scan is not None
    ranges = scan.ranges_m.copy()
    ranges[3] = scan.max_range_m
    ranges[4] = scan.min_range_m
    fresh_copter.firmware.last_scan = replace(scan, ranges_m=ranges)
    msg = down(Telemetry(fresh_copter).obstacle_distance())
    assert msg.distances[3] == msg.max_distance + 1
    assert msg.distances[4] == msg.min_distance


def test_obstacle_distance_layout_refuses_what_one_message_cannot_carry() -> None:
    def scan(angles: list[float]) -> LidarScan:
        return LidarScan(0, np.radians(angles), np.ones(len(angles)), 0.1, 10.0)

    with pytest.raises(ValueError, match="evenly spaced"):
        obstacle_distance_layout(scan([0.0, 10.0, 25.0]))
    with pytest.raises(ValueError, match="evenly spaced"):
        obstacle_distance_layout(scan([0.0, -10.0, -25.0]))
    with pytest.raises(ValueError, match="72 slots"):
        obstacle_distance_layout(scan([float(k) for k in range(73)]))


def test_counter_clockwise_beams_go_into_the_slots_backwards() -> None:
    """The authors' terrestrial LIDAR: beam k at −39.09·k° (counter-clockwise); the slots
    run clockwise, so slot 0 holds beam 9 at −351.80° and slot 9 beam 0 at 0°."""
    step = 39 * 6.28 / 359
    angles = -step * np.arange(10, dtype=np.float64)
    layout = obstacle_distance_layout(LidarScan(0, angles, np.ones(10), 0.12, 3.5))
    assert layout.beams == tuple(range(9, -1, -1))
    assert layout.offset_deg == pytest.approx(np.degrees(angles[-1]))
    assert layout.increment_deg == pytest.approx(np.degrees(step))


# ---------------------------------------------------------------------------- system


def test_system_time(copter: Vehicle) -> None:
    now = copter.clock.now_us
    msg = down(Telemetry(copter).system_time())
    assert msg.time_unix_usec == SIM_EPOCH_UNIX_US + now
    assert msg.time_boot_ms == now // 1000
    assert down(Telemetry(copter, epoch_unix_us=None).system_time()).time_unix_usec == 0


def test_autopilot_version(copter: Vehicle) -> None:
    msg = down(Telemetry(copter).autopilot_version())
    caps = msg.capabilities
    assert caps & SERVICE_CAPABILITIES == SERVICE_CAPABILITIES
    assert caps & mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    for absent in (
        mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT,
        mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET,
        mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT,
        mavlink.MAV_PROTOCOL_CAPABILITY_FTP,
    ):
        assert not caps & absent
    version = msg.flight_sw_version
    major, minor, patch = (int(p) for p in importlib.metadata.version("navstack").split("."))
    assert (version >> 24, version >> 16 & 0xFF, version >> 8 & 0xFF) == (major, minor, patch)
    assert version & 0xFF == mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL
    assert msg.uid == UID_PREFIX | 1 << 8 | 1
    other = down(Telemetry(copter, Address(system=7)).autopilot_version())
    assert other.uid != msg.uid
    assert other.uid == down(Telemetry(copter, Address(system=7)).autopilot_version()).uid


def test_sim_state_is_the_ground_truth(copter: Vehicle) -> None:
    truth = copter.truth
    msg = down(Telemetry(copter).sim_state())
    assert [msg.q1, msg.q2, msg.q3, msg.q4] == pytest.approx(truth.quaternion, abs=1e-7)
    assert [msg.xacc, msg.yacc, msg.zacc] == pytest.approx(truth.specific_force_frd, abs=1e-5)
    assert [msg.xgyro, msg.ygyro, msg.zgyro] == pytest.approx(truth.angular_velocity_frd, abs=1e-7)
    assert [msg.vn, msg.ve, msg.vd] == pytest.approx(truth.velocity_ned, abs=1e-7)
    lat, lon, alt = copter.config.geo.to_geodetic(truth.position_ned)
    assert (msg.lat_int, msg.lon_int) == (round(lat * 1e7), round(lon * 1e7))
    assert msg.alt == pytest.approx(alt, abs=1e-4)


def test_sim_state_needs_a_ground_truth() -> None:
    assert Telemetry(make(VehicleKind.COPTER, seconds=0.0, cls=NoTruth)).sim_state() is None


def test_timesync_answers_requests_only() -> None:
    link = Link()
    request = link.up(mavlink.MAVLink_timesync_message(0, 123_456_789))
    answer = answer_timesync(request, 2_500_000)
    assert answer is not None
    received = down(answer)
    assert (received.tc1, received.ts1) == (2_500_000_000, 123_456_789)
    assert answer_timesync(received, 2_500_000) is None  # a response is not answered
    at_boot = answer_timesync(request, 0)
    assert at_boot is not None and at_boot.tc1 != 0
    heartbeat = link.up(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    assert answer_timesync(heartbeat, 1) is None


def _all_round_scan(ranges_by_degree: dict[int, float]) -> LidarScan:
    """A 360-beam scan (one per degree from forward, clockwise), 10 m everywhere but where
    given."""
    ranges = np.full(360, 10.0)
    for degree, metres in ranges_by_degree.items():
        ranges[degree] = metres
    return LidarScan(1_000_000, np.radians(np.arange(360.0)), ranges, 0.1, 10.0)


def test_px4_layout_is_72_north_aligned_sectors(fresh_copter: Vehicle) -> None:
    """The px4-72 layout: an obstacle 2 m off the body's 10° (nearest in the sector), the
    vehicle heading its estimated yaw ψ: sector round((10° + ψ) / 5°) holds it."""
    fresh_copter.firmware.last_scan = _all_round_scan({10: 2.0, 11: 2.5, 190: 10.0})
    yaw = math.degrees(fresh_copter.firmware.ekf.kinematics().yaw)
    msg = down(Telemetry(fresh_copter, obstacle_layout="px4-72").obstacle_distance())
    assert msg.frame == mavlink.MAV_FRAME_LOCAL_NED
    assert (msg.increment, msg.increment_f, msg.angle_offset) == (5, 0.0, 0.0)
    sector = round((10 + yaw) / 5) % 72
    assert msg.distances[sector] == 200
    others = [d for i, d in enumerate(msg.distances) if i != sector]
    assert set(others) == {msg.max_distance + 1}  # every sector has beams, none returns


def test_distance_sensors_layout_is_a_ring_of_eight(fresh_copter: Vehicle) -> None:
    fresh_copter.firmware.last_scan = _all_round_scan({93: 1.5, 300: 3.0})
    telemetry = Telemetry(fresh_copter, obstacle_layout="distance-sensors")
    assert telemetry.obstacle_distance() is None
    assert "DISTANCE_SENSOR" in telemetry.factories()
    assert "DISTANCE_SENSOR" not in Telemetry(fresh_copter).factories()
    sensors = telemetry.distance_sensors()
    assert sensors is not None
    messages = [down(m) for m in sensors]
    assert [m.orientation for m in messages] == list(range(8))
    assert [m.id for m in messages] == list(range(8))
    # 93° is the right-facing sensor's (YAW_90, [67.5°, 112.5°)); 300° is YAW_315's.
    readings = [m.current_distance for m in messages]
    assert readings == [1000, 1000, 150, 1000, 1000, 1000, 1000, 300]
    assert all(m.horizontal_fov == pytest.approx(math.radians(45)) for m in messages)
