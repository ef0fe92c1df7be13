"""What the vehicle streams, with PX4's content: one factory per message.

:class:`Telemetry` reads a :class:`~autopilot.mavlink.telemetry.source.TelemetrySource`
(the simulated vehicle, or anything shaped like it: its firmware, and its ground truth
where there is one) and builds each message on demand; the runner registers its factories
with :class:`~autopilot.mavlink.streams.StreamScheduler`, which decides when each is due::

    telemetry = Telemetry(vehicle, address)
    for name, factory in telemetry.factories().items():
        streams.register(name, factory)
    streams.register("SIM_STATE", telemetry.sim_state)  # only when ground truth is asked for

A factory returns ``None`` while its message cannot be built (no estimate before the
estimator has aligned, no GPS sample yet, no home before arming, ...). MISSION_CURRENT is
:meth:`MissionProtocol.mission_current_message`. :func:`answer_timesync` answers TIMESYNC.

The messages come in three groups, after PX4's ``src/modules/mavlink/streams`` (each
method's docstring has the details):

- :mod:`~autopilot.mavlink.telemetry.status`: HEARTBEAT (MAV_TYPE_QUADROTOR /
  MAV_TYPE_GROUND_ROVER, MAV_AUTOPILOT_PX4; ``base_mode`` CUSTOM_MODE_ENABLED, SAFETY_ARMED
  when armed, and the flags PX4 derives from the control mode (POSCTL: MANUAL_INPUT |
  STABILIZE; AUTO.*: AUTO | GUIDED | STABILIZE; OFFBOARD: STABILIZE); ``custom_mode``
  PX4's (main << 16) | (sub << 24); ``system_status`` STANDBY disarmed, ACTIVE armed,
  CRITICAL armed in a failsafe), SYS_STATUS, EXTENDED_SYS_STATE, SYSTEM_TIME,
  AUTOPILOT_VERSION;
- :mod:`~autopilot.mavlink.telemetry.state`: the estimate's attitude, local and global
  position, speed, accuracy and home (body rates are the last gyro sample less the
  estimated gyro bias, PX4's vehicle_angular_velocity), and SIM_STATE's ground truth;
- :mod:`~autopilot.mavlink.telemetry.sensors`: the last GPS solution, battery reading
  and LIDAR sweep (in one of the obstacle layouts: the task's beams, PX4's 72 sectors, or a
  ring of rangefinders).

Timestamps: ``time_boot_ms`` / ``time_usec`` are vehicle time since boot (the sim clock),
of the sample or solution a message carries, else of now. Units are converted in one place,
:mod:`~autopilot.mavlink.telemetry.units`.
"""

from autopilot.mavlink import SERVICE_CAPABILITIES, Address
from autopilot.mavlink.offboard import OFFBOARD_CAPABILITIES
from autopilot.mavlink.streams import Factory
from autopilot.mavlink.telemetry.sensors import (
    OBSTACLE_LAYOUTS,
    OBSTACLE_SLOTS,
    ObstacleLayout,
    SensorMessages,
    obstacle_distance_layout,
)
from autopilot.mavlink.telemetry.source import FirmwareState, GroundTruth, TelemetrySource
from autopilot.mavlink.telemetry.state import StateMessages
from autopilot.mavlink.telemetry.status import (
    FLIGHT_SW_VERSION,
    SENSORS_PRESENT,
    SIM_EPOCH_UNIX_US,
    UID_PREFIX,
    StatusMessages,
    answer_timesync,
)
from autopilot.mavlink.telemetry.units import UINT16_MAX


class Telemetry(StatusMessages, StateMessages, SensorMessages):
    """PX4-content telemetry of one vehicle, one method per message.

    Args:
        source: the vehicle to report.
        address: this vehicle's MAVLink address (AUTOPILOT_VERSION ``uid``).
        capabilities: AUTOPILOT_VERSION ``capabilities``: the microservices' bits and
            SET_POSITION_TARGET_LOCAL_NED (:mod:`autopilot.mavlink.offboard`).
        epoch_unix_us: UNIX time of vehicle time 0 [µs] for SYSTEM_TIME; ``None`` when
            unknown (SYSTEM_TIME then carries 0, as MAVLink asks).
        obstacle_layout: how the LIDAR is reported (:data:`OBSTACLE_LAYOUTS`).
    """

    def __init__(
        self,
        source: TelemetrySource,
        address: Address | None = None,
        capabilities: int = SERVICE_CAPABILITIES | OFFBOARD_CAPABILITIES,
        epoch_unix_us: int | None = SIM_EPOCH_UNIX_US,
        obstacle_layout: str = "task",
    ) -> None:
        if obstacle_layout not in OBSTACLE_LAYOUTS:
            raise ValueError(f"obstacle layout must be one of {OBSTACLE_LAYOUTS}")
        self.obstacle_layout = obstacle_layout
        self.source = source
        self.address = address or Address()
        self.capabilities = capabilities
        self.epoch_unix_us = epoch_unix_us

    def factories(self) -> dict[str, Factory]:
        """Every message but SIM_STATE, by name, for ``StreamScheduler.register``
        (DISTANCE_SENSOR in the ``distance-sensors`` layout only)."""
        rangefinders: dict[str, Factory] = {}
        if self.obstacle_layout == "distance-sensors":
            rangefinders["DISTANCE_SENSOR"] = self.distance_sensors
        return {
            "HEARTBEAT": self.heartbeat,
            "SYS_STATUS": self.sys_status,
            "EXTENDED_SYS_STATE": self.extended_sys_state,
            "ATTITUDE": self.attitude,
            "ATTITUDE_QUATERNION": self.attitude_quaternion,
            "LOCAL_POSITION_NED": self.local_position_ned,
            "GLOBAL_POSITION_INT": self.global_position_int,
            "GPS_RAW_INT": self.gps_raw_int,
            "BATTERY_STATUS": self.battery_status,
            "HOME_POSITION": self.home_position,
            "VFR_HUD": self.vfr_hud,
            "ESTIMATOR_STATUS": self.estimator_status,
            "ALTITUDE": self.altitude,
            "OBSTACLE_DISTANCE": self.obstacle_distance,
            "SYSTEM_TIME": self.system_time,
            "AUTOPILOT_VERSION": self.autopilot_version,
            **rangefinders,
        }


__all__ = [
    "FLIGHT_SW_VERSION",
    "OBSTACLE_LAYOUTS",
    "OBSTACLE_SLOTS",
    "SENSORS_PRESENT",
    "SIM_EPOCH_UNIX_US",
    "UID_PREFIX",
    "UINT16_MAX",
    "FirmwareState",
    "GroundTruth",
    "ObstacleLayout",
    "Telemetry",
    "TelemetrySource",
    "answer_timesync",
    "obstacle_distance_layout",
]
