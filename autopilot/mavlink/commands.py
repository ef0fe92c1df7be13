"""COMMAND_LONG and COMMAND_INT, vehicle side (https://mavlink.io/en/services/command.html).

Every command addressed to this vehicle is answered by one COMMAND_ACK; a refusal also
goes out as STATUSTEXT with its reason, and ``result_param2`` names the offending
parameter (1–7) when there is one. Commands for another system or component are ignored.

Results: an unknown command is MAV_RESULT_UNSUPPORTED; a parameter value navstack cannot
honour (reserved, out of range, or asking for something it does not do) is
MAV_RESULT_DENIED, never silently ignored; NaN is accepted wherever MAVLink gives it a
meaning ("use the default" / "keep the current value"). A refusal by the commander is
MAV_RESULT_DENIED, except arming, which PX4 answers MAV_RESULT_TEMPORARILY_REJECTED (MAVLink's
own example of that result is arming without GPS lock).

A COMMAND_LONG repeated with confirmation > 0 is the sender retrying an ACK it did not
get: when it repeats the last command from that sender, its ACK is sent again without
executing it twice (requests for telemetry, which change nothing, are served again).

Dispatch, after PX4's commander and navigator:

- MAV_CMD_COMPONENT_ARM_DISARM: param1 1 arm / 0 disarm (other values DENIED); param2
  21196 forces (arm past the pre-arm checks, disarm in the air).
- MAV_CMD_NAV_TAKEOFF: param7 is the target altitude AMSL for COMMAND_LONG (PX4's
  FlightTaskTakeoff: "for command long without frame the takeoff altitude is currently
  AMSL"), or in COMMAND_INT's frame; NaN, or an altitude below MIS_TAKEOFF_ALT above
  home, climbs to MIS_TAKEOFF_ALT, as PX4 raises a too-low takeoff altitude. Param4 (yaw) is
  ignored as current PX4 ignores it for a takeoff; a latitude/longitude is DENIED (the
  copter climbs where it is).
- MAV_CMD_NAV_LAND (land here: a position or yaw is DENIED), MAV_CMD_NAV_RETURN_TO_LAUNCH.
- MAV_CMD_DO_SET_MODE: param1 with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 PX4 main
  mode, param3 sub mode; the mode already flown is accepted without re-entering it.
- MAV_CMD_MISSION_START: MISSION mode, from item param1 when given.
- MAV_CMD_DO_SET_MISSION_CURRENT: param1 the item (−1 keeps it), MAV_RESULT_FAILED when
  out of range (as MAVLink specifies); MISSION_CURRENT follows the ACK.
- MAV_CMD_DO_REPOSITION: COMMAND_INT (latitude/longitude 1e7, altitude in the frame) or
  COMMAND_LONG (degrees, altitude AMSL); param1 the ground speed of this go-to (−1 or NaN:
  the cruise speed if already in HOLD, else the default, as PX4); param4 yaw in radians
  as PX4 reads it (MAVSDK sends radians); needs MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
  unless already in HOLD.
- MAV_CMD_DO_CHANGE_SPEED: param1 air (0) or ground (1) speed, both flown as ground
  speed (climb and descent speeds are DENIED); param2 the cruise speed of the automatic
  modes from now on, the leg being flown included (not a reposition at a speed of its
  own or, as in PX4, begun from another mode), in (0, 20] m/s, −1 keeps it and −2
  returns to MPC_XY_CRUISE (a rover's RD_MISS_SPD_DEF); param3 (throttle, fixed wing)
  −1, −2, 0 or NaN. A takeoff, landing, return or mission start resets the speed, as PX4's
  navigator does.
- MAV_CMD_REQUEST_MESSAGE, MAV_CMD_SET_MESSAGE_INTERVAL: see
  :mod:`autopilot.mavlink.streams`; MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES sends
  AUTOPILOT_VERSION (param1 must be 1).
- :data:`NAVSTACK_CMD_EPISODE_RESET` (MAV_CMD_USER_1 = 31010, COMMAND_LONG only): start a
  new episode; param1–3 the start north/east/down [m], param4 the start yaw [rad], param5
  the seed (an integer up to 2^24, exact in a float32); NaN samples the start or keeps
  the seed. Its effect is the runner's callback.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from autopilot.commander import Commander, CommandResult
from autopilot.flight_tasks import MAX_CRUISE_SPEED_MPS
from autopilot.geodesy import GeoReference
from autopilot.mavlink import Address, Message, Severity, Verdict, home_z, mavlink, statustext
from autopilot.mavlink.missions import INT32_MAX, MissionProtocol
from autopilot.mavlink.streams import StreamScheduler
from autopilot.mission import SPEED_DEFAULT, SPEED_NO_CHANGE, SpeedChange
from autopilot.modes import FlightMode

NAVSTACK_CMD_EPISODE_RESET = mavlink.MAV_CMD_USER_1
"""navstack's vendor command: start a new episode (see the module docstring)."""
FORCE_MAGIC = 21196
"""MAV_CMD_COMPONENT_ARM_DISARM param2 that forces arming or disarming."""
MAX_SEED = 2**24
"""Largest seed a float32 param5 carries exactly."""

_AMSL_FRAMES = (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT)
_RELATIVE_FRAMES = (
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
)
_NAN_AS_INT = 0x7FF80000  # a NaN cast to int by a confused sender (PX4 denies these)
_REPEATABLE = frozenset(
    {
        mavlink.MAV_CMD_REQUEST_MESSAGE,
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
        mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    }
)
"""Commands whose retries are executed again: they only (re)send telemetry."""


def _name(command: int) -> str:
    entry = mavlink.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else f"command {command}"


@dataclass(frozen=True, slots=True)
class EpisodeReset:
    """The request of a NAVSTACK_CMD_EPISODE_RESET.

    Attributes:
        start_ned: start position [m]; NaN components are for the runner to sample.
        yaw: start heading [rad]; NaN to sample.
        seed: the new seed; ``None`` keeps the current one.
    """

    start_ned: tuple[float, float, float]
    yaw: float
    seed: int | None


ResetCallback = Callable[[EpisodeReset], CommandResult]


@dataclass(frozen=True, slots=True)
class Command:
    """One COMMAND_LONG or COMMAND_INT, decoded.

    ``params`` are param1–7; for COMMAND_INT param5 and param6 are its integer x and y
    and param7 its z, and ``frame`` is its frame (``None`` for COMMAND_LONG).
    """

    command: int
    params: tuple[float, float, float, float, float, float, float]
    frame: int | None
    confirmation: int

    @classmethod
    def from_message(cls, msg: Message) -> Command:
        if msg.get_type() == "COMMAND_INT":
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
            return cls(msg.command, params, msg.frame, 0)
        params = (
            msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7
        )  # fmt: skip
        return cls(msg.command, params, None, msg.confirmation)

    def p(self, index: int) -> float:
        """Parameter ``index`` (1–7)."""
        return float(self.params[index - 1])


class _DeniedError(Exception):
    def __init__(self, verdict: Verdict) -> None:
        super().__init__(verdict.reason)
        self.verdict = verdict


def _deny(reason: str, param: int = 0) -> _DeniedError:
    return _DeniedError(Verdict(mavlink.MAV_RESULT_DENIED, reason, param))


def _unset(value: float) -> bool:
    return math.isnan(value) or value == 0


def _is_index(value: float) -> bool:
    return math.isfinite(value) and value == int(value)


def _require_unset(cmd: Command, *indices: int) -> None:
    for index in indices:
        if not _unset(cmd.p(index)):
            raise _deny(f"param{index} = {cmd.p(index)} is not supported", index)


def _verdict(result: CommandResult, refused: int = mavlink.MAV_RESULT_DENIED) -> Verdict:
    if result.accepted:
        return Verdict(mavlink.MAV_RESULT_ACCEPTED)
    return Verdict(refused, result.reason)


class CommandProtocol:
    """COMMAND_LONG / COMMAND_INT dispatch for one vehicle.

    The runner passes every received message to :meth:`handle` and sends what it returns.

    Args:
        commander: executes the commands.
        streams: serves REQUEST_MESSAGE, SET_MESSAGE_INTERVAL and AUTOPILOT_VERSION.
        missions: sends MISSION_CURRENT after DO_SET_MISSION_CURRENT.
        geo: the geodetic origin of the local NED frame.
        reset: the runner's episode reset; without one the vendor command is unsupported.
    """

    def __init__(
        self,
        commander: Commander,
        streams: StreamScheduler,
        missions: MissionProtocol,
        geo: GeoReference,
        reset: ResetCallback | None = None,
        address: Address | None = None,
    ) -> None:
        self.commander = commander
        self.streams = streams
        self.missions = missions
        self.geo = geo
        self.reset = reset
        self.address = address or Address()
        self._last: dict[tuple[int, int], tuple[Command, Message]] = {}

    def handle(self, msg: Message) -> list[Message]:
        """Answer one COMMAND_LONG or COMMAND_INT (any other message: nothing)."""
        if msg.get_type() not in ("COMMAND_LONG", "COMMAND_INT"):
            return []
        if not self.address.accepts(msg.target_system, msg.target_component):
            return []
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        cmd = Command.from_message(msg)
        last = self._last.get(sender)
        retry = cmd.confirmation > 0 and last is not None and self._same(last[0], cmd)
        if retry and cmd.command not in _REPEATABLE:
            assert last is not None
            return [last[1]]
        extra: list[Message] = []
        verdict = self._dispatch(cmd, extra)
        ack = mavlink.MAVLink_command_ack_message(
            cmd.command, verdict.result, 0, verdict.param, sender[0], sender[1]
        )
        self._last[sender] = (cmd, ack)
        out = [ack]
        refused = not verdict.accepted and verdict.result != mavlink.MAV_RESULT_UNSUPPORTED
        if refused and verdict.reason:
            text = f"{_name(cmd.command)} refused: {verdict.reason}"
            out += statustext(Severity.WARNING, text)
        return out + extra

    @staticmethod
    def _same(a: Command, b: Command) -> bool:
        pairs = zip(a.params, b.params, strict=True)
        same_params = all(x == y or (math.isnan(x) and math.isnan(y)) for x, y in pairs)
        return a.command == b.command and a.frame == b.frame and same_params

    def _dispatch(self, cmd: Command, extra: list[Message]) -> Verdict:
        handler = self._handlers.get(cmd.command)
        if handler is None:
            return Verdict(mavlink.MAV_RESULT_UNSUPPORTED, f"command {cmd.command} unsupported")
        try:
            return handler(self, cmd, extra)
        except _DeniedError as denied:
            return denied.verdict

    # ------------------------------------------------------------------ location

    def _location(self, cmd: Command) -> tuple[float, float, float]:
        """Latitude, longitude [deg] (NaN: not given) and altitude AMSL [m] (NaN: keep)."""
        if cmd.frame is None:
            return cmd.p(5), cmd.p(6), cmd.p(7)
        x, y = int(cmd.p(5)), int(cmd.p(6))
        if x == _NAN_AS_INT and y == _NAN_AS_INT:
            raise _deny("x/y hold a NaN sent as an integer", 5)
        if cmd.frame in _AMSL_FRAMES:
            alt = cmd.p(7)
        elif cmd.frame in _RELATIVE_FRAMES:
            alt = self.geo.alt_m - home_z(self.commander) + cmd.p(7)
        else:
            raise _deny(f"frame {cmd.frame} is not supported")
        if x == INT32_MAX and y == INT32_MAX:
            return math.nan, math.nan, alt
        return x * 1e-7, y * 1e-7, alt

    # ------------------------------------------------------------------ handlers

    def _arm_disarm(self, cmd: Command, extra: list[Message]) -> Verdict:
        arm = cmd.p(1)
        if arm not in (0.0, 1.0):
            raise _deny(f"param1 = {arm}: 1 arms, 0 disarms", 1)
        force = not math.isnan(cmd.p(2)) and round(cmd.p(2)) == FORCE_MAGIC
        if arm == 1.0:
            return _verdict(self.commander.arm(force), mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
        return _verdict(self.commander.disarm(force))

    def _takeoff(self, cmd: Command, extra: list[Message]) -> Verdict:
        lat, lon, alt = self._location(cmd)
        if not (_unset(lat) and _unset(lon)):
            raise _deny("takeoff to a horizontal position is not supported", 5)
        altitude = math.nan
        home = self.commander.home_ned
        if not math.isnan(alt) and home is not None:
            altitude = alt - (self.geo.alt_m - float(home[2]))
            # PX4 raises a takeoff altitude below the minimum (as a ground station that
            # sends a relative height where AMSL is meant asks for) to MIS_TAKEOFF_ALT.
            if altitude < self.commander.navigator.takeoff_altitude_m:
                altitude = math.nan
        return _verdict(self.commander.takeoff(altitude))

    def _land(self, cmd: Command, extra: list[Message]) -> Verdict:
        _require_unset(cmd, 2, 4)
        lat, lon, _ = self._location(cmd)
        if not (_unset(lat) and _unset(lon)):
            raise _deny("landing at a position is not supported: reposition first", 5)
        return self._set_mode(FlightMode.LAND)

    def _return_to_launch(self, cmd: Command, extra: list[Message]) -> Verdict:
        return self._set_mode(FlightMode.RTL)

    def _do_set_mode(self, cmd: Command, extra: list[Message]) -> Verdict:
        base, main, sub = cmd.p(1), cmd.p(2), cmd.p(3)
        if not _is_index(base) or not int(base) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            raise _deny("param1 must set MAV_MODE_FLAG_CUSTOM_MODE_ENABLED", 1)
        if not _is_index(main):
            raise _deny(f"param2 = {main} is not a PX4 main mode", 2)
        if math.isnan(sub):
            sub = 0.0
        if not _is_index(sub):
            raise _deny(f"param3 = {sub} is not a PX4 sub mode", 3)
        mode = FlightMode.from_main_sub(int(main), int(sub))
        if mode is None:
            raise _deny(f"PX4 mode {int(main)}.{int(sub)} is not flown by navstack", 2)
        return self._set_mode(mode)

    def _set_mode(self, mode: FlightMode) -> Verdict:
        if self.commander.mode is mode:
            return Verdict(mavlink.MAV_RESULT_ACCEPTED)
        return _verdict(self.commander.set_mode(mode))

    def _mission_start(self, cmd: Command, extra: list[Message]) -> Verdict:
        first, last = cmd.p(1), cmd.p(2)
        count = len(self.commander.mission)
        if not (_unset(last) or last == count - 1):
            raise _deny("stopping before the last item is not supported", 2)
        if not math.isnan(first):
            if not _is_index(first) or first < 0:
                raise _deny(f"param1 = {first} is not an item index", 1)
            started = self.commander.set_mission_current(int(first))
            if not started.accepted:
                return _verdict(started)
        if self.commander.mode is FlightMode.MISSION:
            return Verdict(mavlink.MAV_RESULT_ACCEPTED)
        return _verdict(self.commander.set_mode(FlightMode.MISSION))

    def _set_mission_current(self, cmd: Command, extra: list[Message]) -> Verdict:
        seq, reset = cmd.p(1), cmd.p(2)
        if not (math.isnan(reset) or reset in (0.0, 1.0)):
            raise _deny(f"param2 = {reset}: must be 0 or 1", 2)
        if not _is_index(seq):
            raise _deny(f"param1 = {seq} is not an item index", 1)
        if seq != -1:
            moved = self.commander.set_mission_current(int(seq))
            if not moved.accepted:
                return Verdict(mavlink.MAV_RESULT_FAILED, moved.reason, 1)
        extra.append(self.missions.mission_current_message())
        return Verdict(mavlink.MAV_RESULT_ACCEPTED)

    def _reposition(self, cmd: Command, extra: list[Message]) -> Verdict:
        speed, flags, yaw = cmd.p(1), cmd.p(2), cmd.p(4)
        if speed == 0 or speed > MAX_CRUISE_SPEED_MPS:
            raise _deny(f"ground speed {speed}: up to {MAX_CRUISE_SPEED_MPS:g} m/s, -1 or NaN", 1)
        if not (math.isnan(flags) or _is_index(flags)):
            raise _deny(f"param2 = {flags} is not a bitmask", 2)
        bits = 0 if math.isnan(flags) else int(flags)
        if bits & ~mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
            raise _deny(f"reposition flags {bits} are not supported", 2)
        change_mode = bool(bits & mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE)
        if not change_mode and self.commander.mode is not FlightMode.HOLD:
            raise _deny(
                f"in {self.commander.mode.name}: set MAV_DO_REPOSITION_FLAGS_CHANGE_MODE", 2
            )
        if math.isinf(yaw):
            raise _deny("yaw must be finite or NaN", 4)
        lat, lon, alt = self._location(cmd)
        if math.isnan(lat) or math.isnan(lon):
            raise _deny("a reposition needs latitude and longitude", 5)
        target = self.geo.to_ned(lat, lon, alt)
        ground_speed = speed if speed > 0 else None  # NaN or negative: the default
        return _verdict(self.commander.reposition(np.asarray(target), yaw, ground_speed))

    def _change_speed(self, cmd: Command, extra: list[Message]) -> Verdict:
        _require_unset(cmd, 4, 5, 6, 7)
        speed = SpeedChange(cmd.p(1), cmd.p(2), cmd.p(3))
        if (problem := speed.problem()) is not None:
            raise _deny(problem[1], problem[0])
        if speed.speed_mps == SPEED_NO_CHANGE:
            return Verdict(mavlink.MAV_RESULT_ACCEPTED)
        new = None if speed.speed_mps == SPEED_DEFAULT else speed.speed_mps
        return _verdict(self.commander.change_speed(new))

    def _request_message(self, cmd: Command, extra: list[Message]) -> Verdict:
        _require_unset(cmd, 2, 3, 4, 5, 6, 7)
        return self.streams.request(cmd.p(1))

    def _set_message_interval(self, cmd: Command, extra: list[Message]) -> Verdict:
        _require_unset(cmd, 3, 4, 7)
        return self.streams.set_interval(cmd.p(1), cmd.p(2))

    def _request_capabilities(self, cmd: Command, extra: list[Message]) -> Verdict:
        version = cmd.p(1)
        if version not in (0.0, 1.0):
            raise _deny(f"param1 = {version}: must be 0 or 1", 1)
        if version == 0.0:
            return Verdict(mavlink.MAV_RESULT_ACCEPTED)
        return self.streams.request(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)

    def _episode_reset(self, cmd: Command, extra: list[Message]) -> Verdict:
        if self.reset is None:
            return Verdict(mavlink.MAV_RESULT_UNSUPPORTED, "no episode reset here")
        if cmd.frame is not None:
            return Verdict(mavlink.MAV_RESULT_COMMAND_LONG_ONLY, "send it as COMMAND_LONG")
        for index in (1, 2, 3, 4):
            if math.isinf(cmd.p(index)):
                raise _deny(f"param{index} must be finite or NaN", index)
        seed = cmd.p(5)
        if not math.isnan(seed) and not (_is_index(seed) and 0 <= seed <= MAX_SEED):
            raise _deny(f"seed {seed} is not an integer in [0, 2^24]", 5)
        _require_unset(cmd, 6, 7)
        request = EpisodeReset(
            (cmd.p(1), cmd.p(2), cmd.p(3)), cmd.p(4), None if math.isnan(seed) else int(seed)
        )
        return _verdict(self.reset(request))

    _handlers: ClassVar[dict[int, Callable[[CommandProtocol, Command, list[Message]], Verdict]]] = {
        mavlink.MAV_CMD_COMPONENT_ARM_DISARM: _arm_disarm,
        mavlink.MAV_CMD_NAV_TAKEOFF: _takeoff,
        mavlink.MAV_CMD_NAV_LAND: _land,
        mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: _return_to_launch,
        mavlink.MAV_CMD_DO_SET_MODE: _do_set_mode,
        mavlink.MAV_CMD_MISSION_START: _mission_start,
        mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: _set_mission_current,
        mavlink.MAV_CMD_DO_REPOSITION: _reposition,
        mavlink.MAV_CMD_DO_CHANGE_SPEED: _change_speed,
        mavlink.MAV_CMD_REQUEST_MESSAGE: _request_message,
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: _set_message_interval,
        mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _request_capabilities,
        NAVSTACK_CMD_EPISODE_RESET: _episode_reset,
    }
