"""The companion computer's side of one MAVLink link to a PX4-like vehicle (pymavlink).

:class:`VehicleLink` keeps the newest message of each type the vehicle sends, its
STATUSTEXTs and the vehicle's clock (``time_boot_ms``), and sends what an offboard
controller needs: commands with PX4's retry rule (MAVLink's command protocol: resend with
``confirmation`` + 1 until a COMMAND_ACK for that command arrives), DO_SET_MODE in PX4's
encoding, message intervals, and SET_POSITION_TARGET_LOCAL_NED. Every wait polls against a
wall-clock deadline; nothing here sleeps blindly.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

# autopilot.mavlink first: importing it selects MAVLink 2 before pymavlink loads.
from autopilot.mavlink import mavlink
from autopilot.modes import FlightMode

# isort: split
from pymavlink import mavutil

Message = Any
"""A pymavlink message (its classes are generated, without type information)."""

COMPANION_SYSID = 245
"""Our system id: MAVSDK's default for an onboard API user, distinct from a GCS (255)."""
COMPANION_COMPID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER

TIMESTAMPED = frozenset({"ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "SYSTEM_TIME"})
REORDER_WINDOW_MS = 10_000
"""A timestamped message up to this much older than the one kept arrived out of order and
is not kept [ms of vehicle time]; one older still is the vehicle's clock starting again."""


class LinkError(RuntimeError):
    """The vehicle did not answer, or refused; the message says what and why."""


@dataclass(frozen=True)
class CommandAck:
    """A COMMAND_ACK for one of our commands."""

    command: int
    result: int

    @property
    def accepted(self) -> bool:
        return self.result == mavlink.MAV_RESULT_ACCEPTED

    @property
    def result_name(self) -> str:
        entry = mavlink.enums["MAV_RESULT"].get(self.result)
        return entry.name if entry is not None else str(self.result)


def flight_mode(heartbeat: Message) -> FlightMode | None:
    """The PX4 mode a HEARTBEAT's ``custom_mode`` encodes (main in bits 16–23, sub in
    24–31); ``None`` for a mode navstack does not fly."""
    main = (heartbeat.custom_mode >> 16) & 0xFF
    sub = (heartbeat.custom_mode >> 24) & 0xFF
    for mode in FlightMode:
        if mode.main == main and (mode.sub == sub or mode.sub == 0):
            return mode
    return None


class VehicleLink:
    """One link to one vehicle.

    Args:
        url: a pymavlink connection string, e.g. ``udpin:127.0.0.1:14540`` (where PX4's
            offboard API link sends) or ``tcp:127.0.0.1:5760``.
        source_system, source_component: our MAVLink address.
    """

    def __init__(
        self,
        url: str,
        source_system: int = COMPANION_SYSID,
        source_component: int = COMPANION_COMPID,
    ) -> None:
        self.url = url
        self.conn = mavutil.mavlink_connection(
            url, source_system=source_system, source_component=source_component
        )
        self.mav = self.conn.mav
        self.sysid: int | None = None
        self.compid = mavlink.MAV_COMP_ID_AUTOPILOT1
        self.last: dict[str, Message] = {}
        self.texts: list[str] = []
        self.time_boot_ms = 0
        self.last_heard_s = time.monotonic()
        self._acks: list[CommandAck] = []
        self.listeners: list[Callable[[Message], None]] = []
        self.keep_alive: Callable[[], object] | None = None
        """Called at every pump, whatever waits (a command's acknowledgement included): an
        offboard controller keeps its setpoint stream going through it."""

    def close(self) -> None:
        self.conn.close()

    # ------------------------------------------------------------------ receiving

    def pump(self, timeout_s: float = 0.0) -> int:
        """Take every message that has arrived, waiting up to ``timeout_s`` for the first."""
        count = 0
        deadline = time.monotonic() + timeout_s
        while True:
            msg = self.conn.recv_msg()
            if msg is None:
                remaining = deadline - time.monotonic()
                if count or remaining <= 0:
                    if self.keep_alive is not None:
                        self.keep_alive()
                    return count
                self.conn.select(min(0.01, remaining))
                continue
            if self._take(msg):
                count += 1

    def _take(self, msg: Message) -> bool:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return False
        if self.sysid is None:
            if kind != "HEARTBEAT" or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
                return False
            self.sysid, self.compid = msg.get_srcSystem(), msg.get_srcComponent()
        if msg.get_srcSystem() != self.sysid:
            return False
        self.last_heard_s = time.monotonic()
        if kind in TIMESTAMPED:
            stamp = int(msg.time_boot_ms)
            kept = self.last.get(kind)
            if kept is not None and REORDER_WINDOW_MS > int(kept.time_boot_ms) - stamp > 0:
                return True  # overtaken on the way (a link that reorders): keep the newer
            self.time_boot_ms = max(self.time_boot_ms, stamp)
        self.last[kind] = msg
        if kind == "STATUSTEXT":
            self.texts.append(str(msg.text))
        elif kind == "COMMAND_ACK":
            self._acks.append(CommandAck(int(msg.command), int(msg.result)))
        for listener in self.listeners:
            listener(msg)
        return True

    def wait(self, condition: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Pump until ``condition()`` holds; :class:`LinkError` naming ``what`` if it does
        not within ``timeout_s`` of wall time."""
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                raise LinkError(f"timed out after {timeout_s:.0f} s waiting for {what}")
            self.pump(0.05)

    def wait_heartbeat(self, timeout_s: float) -> Message:
        self.wait(lambda: "HEARTBEAT" in self.last, timeout_s, f"a heartbeat on {self.url}")
        return self.last["HEARTBEAT"]

    @property
    def mode(self) -> FlightMode | None:
        heartbeat = self.last.get("HEARTBEAT")
        return None if heartbeat is None else flight_mode(heartbeat)

    @property
    def armed(self) -> bool:
        heartbeat = self.last.get("HEARTBEAT")
        return heartbeat is not None and bool(
            heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        )

    # ------------------------------------------------------------------ sending

    def command(
        self,
        command: int,
        params: tuple[float, ...] = (),
        timeout_s: float = 1.0,
        retries: int = 3,
    ) -> CommandAck:
        """COMMAND_LONG, resent up to ``retries`` times until its COMMAND_ACK arrives."""
        assert self.sysid is not None, "no heartbeat yet"
        p = [*params, *([0.0] * (7 - len(params)))]
        self._acks.clear()
        for confirmation in range(retries + 1):
            self.mav.command_long_send(self.sysid, self.compid, command, confirmation, *p)
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                self.pump(0.02)
                for ack in self._acks:
                    if ack.command == command and ack.result != mavlink.MAV_RESULT_IN_PROGRESS:
                        return ack
        name = mavlink.enums["MAV_CMD"][command].name
        raise LinkError(f"no COMMAND_ACK for {name} after {retries + 1} tries")

    def set_mode(self, mode: FlightMode) -> CommandAck:
        """MAV_CMD_DO_SET_MODE with PX4's custom main and sub mode."""
        return self.command(
            mavlink.MAV_CMD_DO_SET_MODE,
            (float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(mode.main), float(mode.sub)),
        )

    def set_message_rate(self, message_id: int, rate_hz: float) -> CommandAck:
        return self.command(
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (float(message_id), 1e6 / rate_hz)
        )

    def request_message(self, message_id: int) -> CommandAck:
        return self.command(mavlink.MAV_CMD_REQUEST_MESSAGE, (float(message_id),))

    def set_param(self, name: str, value: float, timeout_s: float = 1.0, retries: int = 3) -> float:
        """PARAM_SET of a float parameter, resent until the vehicle's PARAM_VALUE echoes it;
        returns the value the vehicle holds (a refused value echoes the old one)."""
        assert self.sysid is not None, "no heartbeat yet"
        for _ in range(retries + 1):
            self.last.pop("PARAM_VALUE", None)
            self.mav.param_set_send(
                self.sysid, self.compid, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32
            )
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                self.pump(0.02)
                echo = self.last.get("PARAM_VALUE")
                if echo is not None and str(echo.param_id).rstrip("\x00") == name:
                    return float(echo.param_value)
        raise LinkError(f"no PARAM_VALUE for {name} after {retries + 1} tries")

    def send_body_velocity(
        self,
        forward: float,
        right: float,
        down: float,
        yaw_rate: float,
        time_boot_ms: int | None = None,
    ) -> None:
        """SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_BODY_NED: velocity [m/s] forward /
        right / down in the heading frame and yaw rate [rad/s], MAVSDK's
        ``set_velocity_body`` type mask, stamped ``time_boot_ms`` (the vehicle time the
        setpoint was computed at; default the newest heard)."""
        assert self.sysid is not None, "no heartbeat yet"
        self.mav.set_position_target_local_ned_send(
            self.time_boot_ms if time_boot_ms is None else time_boot_ms,
            self.sysid,
            self.compid,
            mavlink.MAV_FRAME_BODY_NED,
            BODY_VELOCITY_MASK,
            0.0, 0.0, 0.0,
            forward, right, down,
            0.0, 0.0, 0.0,
            0.0, yaw_rate,
        )  # fmt: skip


BODY_VELOCITY_MASK = (
    mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
)
"""0x05C7: velocity and yaw rate, MAVSDK's ``set_velocity_body``."""
