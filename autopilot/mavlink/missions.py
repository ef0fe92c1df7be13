"""The MAVLink mission protocol, vehicle side (https://mavlink.io/en/services/mission.html).

After PX4's ``MavlinkMissionManager``:

- Upload: MISSION_COUNT → MISSION_REQUEST_INT(seq) for 0…n−1, each answered by
  MISSION_ITEM_INT → MISSION_ACK. Items arrive in a scratch list, as PX4 writes them to
  the inactive dataman slot; only after the last item is valid is the mission handed to
  :meth:`Commander.set_mission`, whose refusal becomes a MAV_MISSION_ERROR ACK. An upload
  that is interrupted, times out or carries an invalid item never replaces the stored
  mission. MISSION_COUNT 0 clears it. No item needs current=1 (PX4 takes the last one so
  flagged, if any, as the item to start from). A MISSION_COUNT repeated by the same
  partner restarts its upload (PX4 re-requests item 0 if no item has arrived yet, and
  refuses it later); one from another partner during an upload is MAV_MISSION_ERROR.
  The last item sent again after the final ACK is acknowledged again, as in PX4 (that
  ACK was lost).
- Link timers run on an injected monotonic *wall* clock, since the peer lives in wall
  time however fast the simulation runs: an unanswered MISSION_REQUEST_INT is repeated
  after 0.25 s (PX4's retry timeout) and the upload is given up with
  MAV_MISSION_OPERATION_CANCELLED after 20 repeats (PX4 gives up after 5 s). An item out
  of sequence is ignored, as in PX4; one ahead of the expected item also brings an
  immediate re-request.
- Download: MISSION_REQUEST_LIST → MISSION_COUNT, then each MISSION_REQUEST_INT(seq) is
  answered by MISSION_ITEM_INT until the peer's MISSION_ACK. A download without requests
  for 5 s is dropped (PX4's protocol timeout).
- MISSION_CLEAR_ALL → MISSION_ACK.
- MISSION_REQUEST and MISSION_ITEM (float forms, deprecated since 2020) are refused with
  MISSION_ACK MAV_MISSION_UNSUPPORTED, as MAVSDK's vehicle-side mission server does; the
  transfer goes on, so the peer can switch to the _INT forms (PX4's own mission client
  reacts to that NACK by switching). PX4 as a vehicle instead answers MISSION_ITEM in
  float form; AUTOPILOT_VERSION advertises MISSION_INT and not MISSION_FLOAT.
- mission_type FENCE or RALLY: navstack stores neither, so MISSION_COUNT,
  MISSION_REQUEST_LIST and MISSION_CLEAR_ALL for them are answered MISSION_ACK
  MAV_MISSION_UNSUPPORTED (as ArduPilot does for a plan type it lacks), and
  AUTOPILOT_VERSION does not claim MISSION_FENCE or MISSION_RALLY.

Items: MAV_FRAME_GLOBAL_RELATIVE_ALT(_INT) (latitude/longitude 1e7, altitude above
home), MAV_FRAME_GLOBAL(_INT) (altitude AMSL) and MAV_FRAME_LOCAL_NED (x, y in 1e-4 m,
z down) for the position commands, MAV_FRAME_MISSION for RETURN_TO_LAUNCH, either for
DO_CHANGE_SPEED (x, y and z unused, downloaded as 0; its parameters read as the command's,
:mod:`autopilot.mavlink.commands`, and the speed applies when the item is reached, the
mission going straight on); any other frame is MAV_MISSION_UNSUPPORTED_FRAME, any command
navstack does not fly MAV_MISSION_UNSUPPORTED. Parameters follow PX4's reading (WAYPOINT:
hold time, acceptance radius, yaw in param4; LOITER_TIME: time, yaw in param4;
LOITER_UNLIM, LAND and TAKEOFF: yaw in param4).
Values navstack cannot honour are refused with MAV_MISSION_INVALID_PARAMn; parameters
that only fixed-wing vehicles use (pass radius, loiter radius, takeoff pitch, …) are
ignored as PX4 ignores them on a multicopter or rover, and download as 0. A TAKEOFF or LAND
with latitude and longitude 0 (or INT32_MAX) has no horizontal position ("here").
Download converts back with the frame each item was uploaded in, so a download equals the
upload to the integer.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from autopilot.commander import Commander
from autopilot.geodesy import GeoReference
from autopilot.mavlink import Address, Message, Severity, home_z, mavlink, statustext
from autopilot.mission import POSITION_COMMANDS, MissionCommand, MissionItem, SpeedChange
from autopilot.modes import FlightMode

MAX_ITEMS = 500
"""Largest mission accepted (MISSION_COUNT above it: MAV_MISSION_NO_SPACE)."""
RETRY_TIMEOUT_S = 0.25
"""Wall time before an unanswered MISSION_REQUEST_INT is sent again (PX4)."""
MAX_RETRIES = 20
"""Repeats of one MISSION_REQUEST_INT before the upload is given up."""
PROTOCOL_TIMEOUT_S = 5.0
"""Wall time without a request after which a download is dropped (PX4)."""

INT32_MAX = 2**31 - 1
_AMSL_FRAMES = (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT)
_RELATIVE_FRAMES = (
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
)
_GLOBAL_FRAMES = _AMSL_FRAMES + _RELATIVE_FRAMES
_POSITION_FRAMES = (*_GLOBAL_FRAMES, mavlink.MAV_FRAME_LOCAL_NED)
DEFAULT_FRAME = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
"""Download frame of position items that were not uploaded over MAVLink (MAVSDK's)."""
_UNSUPPORTED_TYPES = (mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY)


class ItemError(ValueError):
    """A mission item navstack cannot fly, with the MAV_MISSION_RESULT that says why."""

    def __init__(self, code: int, reason: str) -> None:
        super().__init__(reason)
        self.code = code
        self.reason = reason


@dataclass(frozen=True, slots=True)
class WireItem:
    """The fields of a MISSION_ITEM_INT that define a mission item."""

    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float

    @classmethod
    def from_message(cls, msg: Message) -> WireItem:
        return cls(
            msg.frame,
            msg.command,
            msg.current,
            msg.autocontinue,
            msg.param1,
            msg.param2,
            msg.param3,
            msg.param4,
            msg.x,
            msg.y,
            msg.z,
        )

    def message(self, target_system: int, target_component: int, seq: int) -> Message:
        """This item as MISSION_ITEM_INT number ``seq`` of a MAV_MISSION_TYPE_MISSION."""
        return mavlink.MAVLink_mission_item_int_message(
            target_system,
            target_component,
            seq,
            self.frame,
            self.command,
            self.current,
            self.autocontinue,
            self.param1,
            self.param2,
            self.param3,
            self.param4,
            self.x,
            self.y,
            self.z,
            mavlink.MAV_MISSION_TYPE_MISSION,
        )


def _unset(value: float) -> bool:
    return math.isnan(value) or value == 0


def _yaw(degrees: float) -> float:
    if math.isinf(degrees):
        raise ItemError(mavlink.MAV_MISSION_INVALID_PARAM4, "yaw must be finite or NaN")
    return math.radians(degrees)


def _position(wire: WireItem, geo: GeoReference, home: float) -> np.ndarray:
    if math.isinf(wire.z):
        raise ItemError(mavlink.MAV_MISSION_INVALID_PARAM7, "altitude must be finite or NaN")
    if wire.frame == mavlink.MAV_FRAME_LOCAL_NED:
        return np.array([wire.x * 1e-4, wire.y * 1e-4, wire.z])
    down = (home if wire.frame in _RELATIVE_FRAMES else geo.alt_m) - wire.z
    if (wire.x, wire.y) in ((0, 0), (INT32_MAX, INT32_MAX)):
        return np.array([math.nan, math.nan, down])
    lat, lon = wire.x * 1e-7, wire.y * 1e-7
    if not -90 <= lat <= 90:
        raise ItemError(mavlink.MAV_MISSION_INVALID_PARAM5_X, f"latitude {lat} out of range")
    if not -180 <= lon <= 180:
        raise ItemError(mavlink.MAV_MISSION_INVALID_PARAM6_Y, f"longitude {lon} out of range")
    north, east, _ = geo.to_ned(lat, lon, geo.alt_m)
    return np.array([north, east, down])


def item_from_wire(wire: WireItem, geo: GeoReference, home: float) -> MissionItem:
    """The local-NED mission item of a MISSION_ITEM_INT; raises :class:`ItemError`.

    ``home`` is the NED z that relative altitudes are relative to.
    """
    try:
        command = MissionCommand(wire.command)
    except ValueError:
        raise ItemError(
            mavlink.MAV_MISSION_UNSUPPORTED, f"command {wire.command} is not supported"
        ) from None
    if wire.autocontinue == 0:
        raise ItemError(mavlink.MAV_MISSION_INVALID, "autocontinue 0 is not supported")
    if command is MissionCommand.NAV_RETURN_TO_LAUNCH:
        if wire.frame != mavlink.MAV_FRAME_MISSION:
            raise ItemError(
                mavlink.MAV_MISSION_UNSUPPORTED_FRAME, "RETURN_TO_LAUNCH needs MAV_FRAME_MISSION"
            )
        return MissionItem(command)
    if command is MissionCommand.DO_CHANGE_SPEED:
        return _speed_item(wire)
    if wire.frame not in _POSITION_FRAMES:
        raise ItemError(
            mavlink.MAV_MISSION_UNSUPPORTED_FRAME, f"frame {wire.frame} is not supported"
        )
    hold_time, acceptance = 0.0, math.nan
    if command is MissionCommand.NAV_WAYPOINT:
        hold_time = 0.0 if math.isnan(wire.param1) else wire.param1
        if not 0 <= hold_time < math.inf:
            raise ItemError(mavlink.MAV_MISSION_INVALID_PARAM1, "hold time must be >= 0")
        if not (_unset(wire.param2) or 0 < wire.param2 < math.inf):
            raise ItemError(
                mavlink.MAV_MISSION_INVALID_PARAM2, "acceptance radius must be positive"
            )
        acceptance = math.nan if _unset(wire.param2) else wire.param2
    elif command is MissionCommand.NAV_LOITER_TIME:
        hold_time = wire.param1
        if not 0 <= hold_time < math.inf:
            raise ItemError(mavlink.MAV_MISSION_INVALID_PARAM1, "loiter time must be >= 0")
    elif command is MissionCommand.NAV_LAND and not _unset(wire.param2):
        raise ItemError(mavlink.MAV_MISSION_INVALID_PARAM2, "precision landing is not supported")
    position = _position(wire, geo, home)
    if command in POSITION_COMMANDS and np.any(np.isnan(position[:2])):
        raise ItemError(
            mavlink.MAV_MISSION_INVALID_PARAM5_X, f"{command.name} needs latitude and longitude"
        )
    item = MissionItem(command, position, hold_time, acceptance, _yaw(wire.param4))
    try:
        item.check()
    except ValueError as exc:
        raise ItemError(mavlink.MAV_MISSION_INVALID, str(exc)) from None
    return item


_INVALID_PARAM = (
    mavlink.MAV_MISSION_INVALID_PARAM1,
    mavlink.MAV_MISSION_INVALID_PARAM2,
    mavlink.MAV_MISSION_INVALID_PARAM3,
    mavlink.MAV_MISSION_INVALID_PARAM4,
)


def _speed_item(wire: WireItem) -> MissionItem:
    if wire.frame not in (mavlink.MAV_FRAME_MISSION, *_POSITION_FRAMES):
        raise ItemError(
            mavlink.MAV_MISSION_UNSUPPORTED_FRAME, f"frame {wire.frame} is not supported"
        )
    if not _unset(wire.param4):
        raise ItemError(
            mavlink.MAV_MISSION_INVALID_PARAM4, "a relative speed change is not supported"
        )
    speed = SpeedChange(wire.param1, wire.param2, wire.param3)
    if (problem := speed.problem()) is not None:
        index, reason = problem
        raise ItemError(_INVALID_PARAM[index - 1], reason)
    return MissionItem(MissionCommand.DO_CHANGE_SPEED, speed=speed)


def item_to_wire(
    item: MissionItem, frame: int, geo: GeoReference, home: float, current: bool
) -> WireItem:
    """The MISSION_ITEM_INT fields of a local-NED item, in ``frame``."""
    flag = int(current)
    if item.command is MissionCommand.NAV_RETURN_TO_LAUNCH:
        return WireItem(mavlink.MAV_FRAME_MISSION, item.command, flag, 1, 0, 0, 0, 0, 0, 0, 0)
    if item.speed is not None:
        s = item.speed
        return WireItem(
            frame, item.command, flag, 1, s.speed_type, s.speed_mps, s.throttle, 0, 0, 0, 0
        )
    yaw = math.degrees(item.yaw)
    params = (0.0, 0.0, 0.0, yaw)
    if item.command is MissionCommand.NAV_WAYPOINT:
        acceptance = 0.0 if math.isnan(item.acceptance_radius_m) else item.acceptance_radius_m
        params = (item.hold_time_s, acceptance, 0.0, yaw)
    elif item.command is MissionCommand.NAV_LOITER_TIME:
        params = (item.hold_time_s, 0.0, 0.0, yaw)
    north, east, down = (float(v) for v in item.position_ned)
    if frame == mavlink.MAV_FRAME_LOCAL_NED:
        x, y = (0 if math.isnan(v) else round(v * 1e4) for v in (north, east))
        return WireItem(frame, item.command, flag, 1, *params, x, y, down)
    if math.isnan(north) or math.isnan(east):
        x = y = 0
    else:
        lat, lon, _ = geo.to_geodetic(np.array([north, east, 0.0]))
        x, y = round(lat * 1e7), round(lon * 1e7)
    z = (home if frame in _RELATIVE_FRAMES else geo.alt_m) - down
    return WireItem(frame, item.command, flag, 1, *params, x, y, z)


@dataclass(slots=True)
class _Upload:
    partner: tuple[int, int]
    count: int
    sent_at: float
    items: list[MissionItem] = field(default_factory=list)
    frames: list[int] = field(default_factory=list)
    current: int = 0
    retries: int = 0


@dataclass(slots=True)
class _Download:
    partner: tuple[int, int]
    items: list[WireItem]
    heard_at: float


class MissionProtocol:
    """Mission upload, download and clear for one vehicle, plus mission progress.

    The runner passes every received message to :meth:`handle` and, each tick, sends
    what :meth:`poll` (the link timers) and :meth:`progress` (MISSION_ITEM_REACHED and
    MISSION_CURRENT on change) return; :meth:`mission_current_message` is the factory of
    the periodic MISSION_CURRENT stream.

    Args:
        commander: holds the mission and flies it.
        geo: the geodetic origin of the local NED frame.
        clock: monotonic wall time [s] for the link timers (e.g. ``time.monotonic``).
    """

    def __init__(
        self,
        commander: Commander,
        geo: GeoReference,
        clock: Callable[[], float],
        address: Address | None = None,
        retry_timeout_s: float = RETRY_TIMEOUT_S,
        max_retries: int = MAX_RETRIES,
        protocol_timeout_s: float = PROTOCOL_TIMEOUT_S,
    ) -> None:
        self.commander = commander
        self.geo = geo
        self.clock = clock
        self.address = address or Address()
        self.retry_timeout_s = retry_timeout_s
        self.max_retries = max_retries
        self.protocol_timeout_s = protocol_timeout_s
        self._upload: _Upload | None = None
        self._download: _Download | None = None
        self._uploaded: tuple[list[MissionItem], list[int]] = ([], [])
        self._last_upload: tuple[tuple[int, int], int] | None = None
        self._reported: tuple[int, int] | None = None

    @property
    def uploading(self) -> bool:
        """An upload is in progress."""
        return self._upload is not None

    # ------------------------------------------------------------------ messages in

    def handle(self, msg: Message) -> list[Message]:
        """Answer one MISSION_* message (any other message: nothing)."""
        handler = self._handlers.get(msg.get_type())
        if handler is None:
            return []
        if not self.address.accepts(
            msg.target_system, msg.target_component, mavlink.MAV_COMP_ID_MISSIONPLANNER
        ):
            return []
        return handler(self, msg, (msg.get_srcSystem(), msg.get_srcComponent()))

    def _on_count(self, msg: Message, partner: tuple[int, int]) -> list[Message]:
        if msg.mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
            return [self._ack(partner, mavlink.MAV_MISSION_UNSUPPORTED, msg.mission_type)]
        if self._upload is not None and self._upload.partner != partner:
            return [
                self._ack(partner, mavlink.MAV_MISSION_ERROR),
                *statustext(Severity.ERROR, "Mission upload busy with another partner"),
            ]
        self._upload = None
        self._last_upload = None
        if msg.count > MAX_ITEMS:
            return [self._ack(partner, mavlink.MAV_MISSION_NO_SPACE)]
        if msg.count == 0:
            return self._commit(partner, [], [], 0)
        self._upload = _Upload(partner, msg.count, self.clock())
        return [self._request(partner, 0)]

    def _on_item(self, msg: Message, partner: tuple[int, int]) -> list[Message]:
        upload = self._upload
        if upload is None or upload.partner != partner:
            if self._last_upload == (partner, msg.seq):
                # Our final ACK was lost and the peer sent its last item again (PX4).
                return [self._ack(partner, mavlink.MAV_MISSION_ACCEPTED)]
            return [
                self._ack(partner, mavlink.MAV_MISSION_ERROR),
                *statustext(Severity.ERROR, "Mission item ignored: no upload in progress"),
            ]
        if msg.mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
            self._upload = None
            return [self._ack(partner, mavlink.MAV_MISSION_ERROR)]
        expected = len(upload.items)
        if msg.seq != expected:
            if msg.seq < expected:
                return []
            return self._re_request(upload)
        try:
            item = item_from_wire(WireItem.from_message(msg), self.geo, home_z(self.commander))
        except ItemError as exc:
            self._upload = None
            text = f"Mission item {msg.seq} rejected: {exc.reason}"
            return [self._ack(partner, exc.code), *statustext(Severity.ERROR, text)]
        upload.items.append(item)
        upload.frames.append(msg.frame)
        if msg.current:
            upload.current = msg.seq
        upload.retries = 0
        upload.sent_at = self.clock()
        if len(upload.items) < upload.count:
            return [self._request(partner, len(upload.items))]
        self._upload = None
        return self._commit(partner, upload.items, upload.frames, upload.current)

    def _on_float_form(self, msg: Message, partner: tuple[int, int]) -> list[Message]:
        return [self._ack(partner, mavlink.MAV_MISSION_UNSUPPORTED, msg.mission_type)]

    def _on_request_list(self, msg: Message, partner: tuple[int, int]) -> list[Message]:
        if msg.mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
            return [self._ack(partner, mavlink.MAV_MISSION_UNSUPPORTED, msg.mission_type)]
        items = self.wire_items()
        self._download = _Download(partner, items, self.clock()) if items else None
        return [
            mavlink.MAVLink_mission_count_message(
                partner[0], partner[1], len(items), mavlink.MAV_MISSION_TYPE_MISSION
            )
        ]

    def _on_request(self, msg: Message, partner: tuple[int, int]) -> list[Message]:
        download = self._download
        if download is None or download.partner != partner:
            return []  # PX4 ignores requests outside a download silently
        if msg.mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
            return []
        if msg.seq >= len(download.items):
            self._download = None
            text = f"Mission download: no item {msg.seq}"
            return [
                self._ack(partner, mavlink.MAV_MISSION_ERROR),
                *statustext(Severity.ERROR, text),
            ]
        download.heard_at = self.clock()
        return [download.items[msg.seq].message(partner[0], partner[1], msg.seq)]

    def _on_ack(self, msg: Message, partner: tuple[int, int]) -> list[Message]:
        if self._download is not None and self._download.partner == partner:
            self._download = None
        upload = self._upload
        cancelled = msg.type == mavlink.MAV_MISSION_OPERATION_CANCELLED
        if upload is not None and upload.partner == partner and cancelled:
            self._upload = None
        return []

    def _on_clear(self, msg: Message, partner: tuple[int, int]) -> list[Message]:
        if msg.mission_type in _UNSUPPORTED_TYPES:
            return [self._ack(partner, mavlink.MAV_MISSION_UNSUPPORTED, msg.mission_type)]
        result = self.commander.set_mission([])
        if not result.accepted:
            return [
                self._ack(partner, mavlink.MAV_MISSION_ERROR, msg.mission_type),
                *statustext(Severity.ERROR, f"Mission not cleared: {result.reason}"),
            ]
        self._uploaded = ([], [])
        return [self._ack(partner, mavlink.MAV_MISSION_ACCEPTED, msg.mission_type)]

    _handlers: ClassVar[
        dict[str, Callable[[MissionProtocol, Message, tuple[int, int]], list[Message]]]
    ] = {
        "MISSION_COUNT": _on_count,
        "MISSION_ITEM_INT": _on_item,
        "MISSION_ITEM": _on_float_form,
        "MISSION_REQUEST_LIST": _on_request_list,
        "MISSION_REQUEST_INT": _on_request,
        "MISSION_REQUEST": _on_float_form,
        "MISSION_ACK": _on_ack,
        "MISSION_CLEAR_ALL": _on_clear,
    }

    # ------------------------------------------------------------------ timers, progress

    def poll(self) -> list[Message]:
        """The link timers: repeat an unanswered request, give up uploads and downloads."""
        now = self.clock()
        out: list[Message] = []
        upload = self._upload
        if upload is not None and now - upload.sent_at >= self.retry_timeout_s:
            out += self._re_request(upload)
        download = self._download
        if download is not None and now - download.heard_at >= self.protocol_timeout_s:
            self._download = None
        return out

    def progress(self) -> list[Message]:
        """MISSION_ITEM_REACHED for items just completed; MISSION_CURRENT when it changed."""
        out = [
            mavlink.MAVLink_mission_item_reached_message(seq)
            for seq in self.commander.take_reached()
        ]
        state = (self.commander.mission_current, len(self.commander.mission))
        if state != self._reported:
            out.append(self.mission_current_message())
        return out

    def mission_current_message(self) -> Message:
        """MISSION_CURRENT now: current item, total (UINT16_MAX: no mission), state, mode."""
        commander = self.commander
        total = len(commander.mission)
        in_mission = commander.mode is FlightMode.MISSION
        if total == 0:
            state = mavlink.MISSION_STATE_NO_MISSION
        elif commander.mission_finished:
            state = mavlink.MISSION_STATE_COMPLETE
        elif in_mission and commander.armed:
            state = mavlink.MISSION_STATE_ACTIVE
        elif commander.mission_current > 0:
            state = mavlink.MISSION_STATE_PAUSED
        else:
            state = mavlink.MISSION_STATE_NOT_STARTED
        self._reported = (commander.mission_current, total)
        return mavlink.MAVLink_mission_current_message(
            commander.mission_current, total or 0xFFFF, state, 1 if in_mission else 2
        )

    def wire_items(self) -> list[WireItem]:
        """The stored mission as MISSION_ITEM_INT fields, in the frames it was uploaded in."""
        mission = self.commander.mission
        uploaded, frames = self._uploaded
        same = len(uploaded) == len(mission) and all(
            a is b for a, b in zip(uploaded, mission, strict=True)
        )
        home = home_z(self.commander)
        return [
            item_to_wire(
                item,
                frames[i] if same else DEFAULT_FRAME,
                self.geo,
                home,
                current=i == self.commander.mission_current,
            )
            for i, item in enumerate(mission)
        ]

    # ------------------------------------------------------------------ helpers

    def _commit(
        self, partner: tuple[int, int], items: list[MissionItem], frames: list[int], current: int
    ) -> list[Message]:
        result = self.commander.set_mission(items)
        if not result.accepted:
            return [
                self._ack(partner, mavlink.MAV_MISSION_ERROR),
                *statustext(Severity.ERROR, f"Mission rejected: {result.reason}"),
            ]
        if current > 0:
            self.commander.set_mission_current(current)
        self._uploaded = (list(items), list(frames))
        self._last_upload = (partner, len(items) - 1) if items else None
        return [self._ack(partner, mavlink.MAV_MISSION_ACCEPTED)]

    def _re_request(self, upload: _Upload) -> list[Message]:
        if upload.retries >= self.max_retries:
            self._upload = None
            text = f"Mission upload timed out at item {len(upload.items)}"
            return [
                self._ack(upload.partner, mavlink.MAV_MISSION_OPERATION_CANCELLED),
                *statustext(Severity.ERROR, text),
            ]
        upload.retries += 1
        upload.sent_at = self.clock()
        return [self._request(upload.partner, len(upload.items))]

    @staticmethod
    def _request(partner: tuple[int, int], seq: int) -> Message:
        return mavlink.MAVLink_mission_request_int_message(
            partner[0], partner[1], seq, mavlink.MAV_MISSION_TYPE_MISSION
        )

    @staticmethod
    def _ack(
        partner: tuple[int, int], result: int, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION
    ) -> Message:
        return mavlink.MAVLink_mission_ack_message(partner[0], partner[1], result, mission_type)
