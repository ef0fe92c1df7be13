"""Start a real `navstack sitl` process on loopback for a test, and stop it after.

Each SITL gets its own PX4 instance number, so its UDP ports (18570+i, 14580+i locally;
14550/14540+i remotely, overridden here to ports the test owns) never collide with another
test's or with a SITL a developer has running on the default ports. Under pytest-xdist each
worker numbers its SITLs from its own share of the instances.
"""

from __future__ import annotations

import math
import os
import select
import struct
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import autopilot.mavlink  # noqa: F401  (first: it selects MAVLink 2 before pymavlink loads)

# isort: split
from pymavlink import mavutil

from mission.sitl_process import SitlProcess as Sitl
from mission.sitl_process import running_sitl as _running_sitl


def _worker_instances() -> Iterator[int]:
    """Instance numbers 20–199, shared out among pytest-xdist's workers (all of them for a
    run in one process): no two workers' SITLs ever take the same ports."""
    worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw"))
    share = 180 // int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    return iter(range(20 + worker * share, 20 + (worker + 1) * share))


_instances = _worker_instances()


@contextmanager
def running_sitl(
    tmp_path: Path,
    vehicle: str = "copter",
    world: str | None = None,
    speedup: str = "4",
    extra: tuple[str, ...] = (),
) -> Iterator[Sitl]:
    """A `navstack sitl` subprocess for the duration of the ``with`` block, on an
    instance number of its own."""
    instance = next(_instances, None)
    if instance is None:
        raise RuntimeError("this test process has used up its share of SITL instances")
    with _running_sitl(
        tmp_path, vehicle, world, instance=instance, speedup=speedup, extra=extra
    ) as sitl:
        yield sitl


# ---------------------------------------------------------------------------- peers

mavlink = mavutil.mavlink
NAN = float("nan")
TIMESTAMPED = ("LOCAL_POSITION_NED", "ATTITUDE", "GLOBAL_POSITION_INT", "SYSTEM_TIME")
"""Messages whose ``time_boot_ms`` tells the vehicle's time."""


class Peer:
    """A pymavlink peer listening where the vehicle sends (``udpin:127.0.0.1:PORT``).

    :meth:`pump` reads what has arrived and keeps the latest message of each type, the
    STATUSTEXTs, the COMMAND_ACKs and the vehicle's time; every wait is a condition
    polled against a wall-clock deadline, never a bare sleep.
    """

    def __init__(
        self,
        port: int,
        sysid: int,
        source_system: int = 255,
        source_component: int = mavlink.MAV_COMP_ID_MISSIONPLANNER,
    ) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}",
            source_system=source_system,
            source_component=source_component,
        )
        self.conn.target_system = sysid
        self.conn.target_component = mavlink.MAV_COMP_ID_AUTOPILOT1
        self.sysid = sysid
        self.mav = self.conn.mav
        self.last: dict[str, object] = {}
        self.texts: list[str] = []
        self.acks: list[object] = []
        self.heartbeats: list[object] = []
        self.time_boot_ms = 0
        self.on_message: list[object] = []

    def close(self) -> None:
        self.conn.close()

    # -------------------------------------------------------------- receiving

    def _take(self, msg: object) -> None:
        kind = msg.get_type()  # type: ignore[attr-defined]
        if kind == "BAD_DATA" or msg.get_srcSystem() != self.sysid:  # type: ignore[attr-defined]
            return
        self.last[kind] = msg
        if kind in TIMESTAMPED:
            self.time_boot_ms = max(self.time_boot_ms, msg.time_boot_ms)  # type: ignore[attr-defined]
        if kind == "STATUSTEXT":
            self.texts.append(msg.text)  # type: ignore[attr-defined]
        elif kind == "COMMAND_ACK":
            self.acks.append(msg)
        elif kind == "HEARTBEAT":
            self.heartbeats.append(msg)
        for hook in self.on_message:
            hook(msg)  # type: ignore[operator]

    def pump(self, timeout: float = 0.02) -> int:
        """Read every message that has arrived (waiting up to ``timeout`` for the first)."""
        count = 0
        deadline = time.monotonic() + timeout
        while True:
            msg = self.conn.recv_msg()
            if msg is not None:
                self._take(msg)
                count += 1
                continue
            left = deadline - time.monotonic()
            if count or left <= 0:
                return count
            select.select([self.conn.port], [], [], left)

    def wait(self, condition: object, timeout: float, what: str) -> object:
        """Pump until ``condition()`` is truthy; its value, or AssertionError after
        ``timeout`` wall seconds."""
        deadline = time.monotonic() + timeout
        while True:
            value = condition()  # type: ignore[operator]
            if value:
                return value
            if time.monotonic() > deadline:
                raise AssertionError(
                    f"timed out after {timeout} s waiting for {what}; mode {self.mode}, "
                    f"armed {self.armed}, sim {self.time_boot_ms} ms, texts {self.texts[-8:]}"
                )
            self.pump(0.05)

    def wait_message(self, kind: str, timeout: float = 5.0, condition: object = None) -> object:
        """The next ``kind`` message (satisfying ``condition``) to arrive from now."""
        seen: list[object] = []

        def hook(msg: object) -> None:
            if msg.get_type() == kind and (condition is None or condition(msg)):  # type: ignore[attr-defined, operator]
                seen.append(msg)

        self.on_message.append(hook)
        try:
            return self.wait(lambda: seen[0] if seen else None, timeout, kind)
        finally:
            self.on_message.remove(hook)

    def wait_heartbeat(self, timeout: float = 10.0) -> object:
        return self.wait(lambda: self.last.get("HEARTBEAT"), timeout, "a HEARTBEAT")

    # -------------------------------------------------------------- state

    @property
    def mode(self) -> str | None:
        hb = self.last.get("HEARTBEAT")
        return None if hb is None else mavutil.mode_string_v10(hb)

    @property
    def armed(self) -> bool | None:
        hb = self.last.get("HEARTBEAT")
        if hb is None:
            return None
        return bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)  # type: ignore[attr-defined]

    def position(self) -> tuple[float, float, float]:
        lp = self.last["LOCAL_POSITION_NED"]
        return (lp.x, lp.y, lp.z)  # type: ignore[attr-defined]

    def fresh_heartbeat(self, timeout: float = 5.0) -> object:
        """The next HEARTBEAT to arrive (the state now, not the one last seen)."""
        return self.wait_message("HEARTBEAT", timeout)

    def prearm_ok(self) -> bool:
        status = self.last.get("SYS_STATUS")
        bit = mavlink.MAV_SYS_STATUS_PREARM_CHECK
        return status is not None and bool(status.onboard_control_sensors_health & bit)  # type: ignore[attr-defined]

    # -------------------------------------------------------------- sending

    def send_raw(self, data: bytes) -> None:
        """Put bytes on the wire to the vehicle, as they are."""
        self.conn.write(data)

    def command(
        self,
        command: int,
        *params: float,
        timeout: float = 1.0,
        attempts: int = 3,
        target_system: int | None = None,
    ) -> object:
        """COMMAND_LONG with up to 7 params (the rest 0); its COMMAND_ACK, retried with
        confirmation 1, 2, … as MAVLink's command protocol does."""
        values = [float(p) for p in params] + [0.0] * (7 - len(params))
        target = self.sysid if target_system is None else target_system
        for confirmation in range(attempts):
            self.mav.command_long_send(target, 1, command, confirmation, *values)
            try:
                return self.wait_message("COMMAND_ACK", timeout, lambda ack: ack.command == command)
            except AssertionError:
                continue
        raise AssertionError(f"no COMMAND_ACK for command {command} after {attempts} tries")

    def set_mode(self, main: int, sub: int = 0) -> object:
        return self.command(
            mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub
        )

    def set_interval(self, message_id: int, hz: float) -> None:
        ack = self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, 1e6 / hz)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED, ack  # type: ignore[attr-defined]

    # -------------------------------------------------------------- flying

    def wait_armable(self, timeout: float = 20.0) -> None:
        self.wait(
            lambda: self.prearm_ok() and "LOCAL_POSITION_NED" in self.last,
            timeout,
            "pre-arm checks to pass",
        )

    def arm(self, timeout: float = 20.0) -> None:
        self.wait_armable(timeout)
        ack = self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED, (ack, self.texts[-5:])  # type: ignore[attr-defined]
        self.wait(lambda: self.fresh_heartbeat() and self.armed, 5.0, "an armed HEARTBEAT")

    def take_off(self, timeout: float = 30.0) -> tuple[float, float, float]:
        """Arm, take off to MIS_TAKEOFF_ALT and wait for the hover (PX4: LOITER after it)."""
        self.arm()
        ack = self.command(mavlink.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, NAN)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED, (ack, self.texts[-5:])  # type: ignore[attr-defined]
        self.wait(lambda: "Mode HOLD" in self.texts, timeout, "the takeoff to end in HOLD")
        self.wait_settled()
        return self.position()

    def wait_settled(self, speed: float = 0.3, timeout: float = 20.0) -> None:
        """Until the estimated velocity is under ``speed`` [m/s]."""

        def calm() -> bool:
            lp = self.last.get("LOCAL_POSITION_NED")
            return lp is not None and math.hypot(lp.vx, lp.vy, lp.vz) < speed  # type: ignore[attr-defined]

        self.wait(calm, timeout, f"the vehicle to settle below {speed} m/s")


@contextmanager
def peer(port: int, sysid: int, **kwargs: int) -> Iterator[Peer]:
    """A :class:`Peer` that has heard the vehicle's first HEARTBEAT, closed after."""
    p = Peer(port, sysid, **kwargs)
    try:
        p.wait_heartbeat()
        yield p
    finally:
        p.close()


@dataclass(frozen=True)
class ParamInfo:
    """One parameter as the vehicle's registry declares it."""

    kind: type
    value: float | int | bool
    minimum: float | None
    maximum: float | None


def copter_registry() -> dict[str, ParamInfo]:
    """What a copter's ParameterRegistry holds at its defaults, in index order (the
    PARAM protocol's param_index)."""
    from autopilot.modes import VehicleKind
    from sitl.vehicle import SimulatedVehicle, VehicleConfig
    from sitl.world import load_world

    vehicle = SimulatedVehicle(
        VehicleConfig(VehicleKind.COPTER, load_world("aerial-train"), lidar_engine="numpy")
    )
    reg = vehicle.firmware.registry
    return {
        name: ParamInfo(
            reg.kind(name), reg.value(name), reg.spec(name).minimum, reg.spec(name).maximum
        )
        for name in reg.names()
    }


def fetch_params(p: Peer, timeout: float = 10.0) -> dict[int, object]:
    """PARAM_REQUEST_LIST; every PARAM_VALUE by param_index (gaps read by index, as a
    ground station does)."""
    values: dict[int, object] = {}

    def take(msg: object) -> None:
        if msg.get_type() == "PARAM_VALUE" and msg.param_index != 65535:  # type: ignore[attr-defined]
            values.setdefault(msg.param_index, msg)  # type: ignore[attr-defined]

    p.on_message.append(take)
    try:
        p.mav.param_request_list_send(p.sysid, 1)
        first = p.wait(lambda: next(iter(values.values()), None), timeout, "a PARAM_VALUE")
        count = first.param_count  # type: ignore[attr-defined]
        deadline = time.monotonic() + timeout
        last_new = time.monotonic()
        while len(values) < count and time.monotonic() < deadline:
            before = len(values)
            p.pump(0.05)
            if len(values) > before:
                last_new = time.monotonic()
            elif time.monotonic() - last_new > 0.3:
                # The list has stopped coming (telemetry may still flow, so no quiet link
                # tells it): ask for the gaps, as a ground station does.
                for index in sorted(set(range(count)) - set(values)):
                    p.mav.param_request_read_send(p.sysid, 1, b"", index)
                last_new = time.monotonic()
        return values
    finally:
        p.on_message.remove(take)


def bytewise_int(param_value: float) -> int:
    """The int32 a PX4 bytewise-encoded PARAM_VALUE float carries."""
    return int(struct.unpack("<i", struct.pack("<f", param_value))[0])
