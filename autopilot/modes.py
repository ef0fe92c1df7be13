"""Flight modes with PX4's numbering, as MAVLink carries them.

PX4 packs its mode into HEARTBEAT ``custom_mode`` as ``(main << 16) | (sub << 24)``;
MAVSDK, MAVProxy and QGroundControl decode it that way when the autopilot is PX4.
"""

from __future__ import annotations

from enum import Enum, IntEnum


class VehicleKind(Enum):
    """What the autopilot flies."""

    COPTER = "copter"
    ROVER = "rover"


class MainMode(IntEnum):
    """PX4 ``PX4_CUSTOM_MAIN_MODE``."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7


class AutoSubMode(IntEnum):
    """PX4 ``PX4_CUSTOM_SUB_MODE_AUTO``."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6


class FlightMode(Enum):
    """The modes navstack flies, each a PX4 (main, sub) pair.

    The rover's HOLD is PX4's AUTO.LOITER, as on a PX4 rover.
    """

    POSCTL = (MainMode.POSCTL, 0)
    OFFBOARD = (MainMode.OFFBOARD, 0)
    TAKEOFF = (MainMode.AUTO, AutoSubMode.TAKEOFF)
    HOLD = (MainMode.AUTO, AutoSubMode.LOITER)
    MISSION = (MainMode.AUTO, AutoSubMode.MISSION)
    RTL = (MainMode.AUTO, AutoSubMode.RTL)
    LAND = (MainMode.AUTO, AutoSubMode.LAND)

    @property
    def main(self) -> int:
        return int(self.value[0])

    @property
    def sub(self) -> int:
        return int(self.value[1])

    @property
    def custom_mode(self) -> int:
        """The HEARTBEAT ``custom_mode`` word."""
        return (self.main << 16) | (self.sub << 24)

    @classmethod
    def from_main_sub(cls, main: int, sub: int) -> FlightMode | None:
        """The mode of a PX4 (main, sub) pair, ``None`` if navstack does not fly it.

        Main modes without sub modes ignore ``sub``, as PX4 does.
        """
        for mode in cls:
            if mode.main == main and (mode.main != MainMode.AUTO or mode.sub == sub):
                return mode
        return None

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> FlightMode | None:
        return cls.from_main_sub((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)


AVAILABLE_MODES: dict[VehicleKind, frozenset[FlightMode]] = {
    VehicleKind.COPTER: frozenset(FlightMode),
    VehicleKind.ROVER: frozenset(
        {FlightMode.HOLD, FlightMode.OFFBOARD, FlightMode.MISSION, FlightMode.RTL}
    ),
}
