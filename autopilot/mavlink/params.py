"""The MAVLink parameter protocol, vehicle side, PX4 flavour.

Serves a :class:`~autopilot.params.ParameterRegistry` (https://mavlink.io/en/services/parameter.html)
the way PX4's ``MavlinkParametersManager`` does:

- PARAM_REQUEST_LIST starts streaming every parameter as PARAM_VALUE with its
  param_index and param_count; :meth:`ParamProtocol.poll` releases a few per call (PX4
  sends up to 5 per cycle on UDP), so a long list does not flood the link. A new request
  restarts the stream.
- PARAM_REQUEST_READ by name (param_index −1) or by index answers one PARAM_VALUE. An
  unknown name is ignored (PX4 sends nothing); an unknown index gets an INFO STATUSTEXT
  ("[pm] unknown param ID"), as PX4 does.
- PARAM_SET is always answered with PARAM_VALUE: the new value when accepted, the
  unchanged current value when refused, plus a STATUSTEXT with the refusal reason. An
  unknown name gets only the STATUSTEXT ("[pm] unknown param"), as in PX4.
- Integer and boolean parameters travel as MAV_PARAM_TYPE_INT32 with PX4's bytewise
  encoding: the int32's four bytes reinterpreted as the float field
  (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE); floats as REAL32. A PARAM_SET whose
  param_type is not the parameter's type is refused (PX4 would reinterpret the bytes).
  pymavlink carries the field as a Python float, which quiets signalling NaNs: the int32
  values 0x7F800001–0x7FBFFFFF and 0xFF800001–0xFFBFFFFF do not survive it, far outside
  any limit declared here.
- Messages addressed to another system or component are ignored; component 0 is
  broadcast. PX4's ``_HASH_CHECK`` cache shortcut is not implemented: ground stations fall
  back to the full list.
"""

from __future__ import annotations

import struct

from autopilot.mavlink import Address, Message, Severity, mavlink, statustext
from autopilot.params import ParamError, ParameterRegistry

PARAMS_PER_POLL = 5
"""PARAM_VALUEs a :meth:`ParamProtocol.poll` releases while a list is streaming (PX4: 5)."""


def encode_value(kind: type, value: float | int | bool) -> tuple[float, int]:
    """The PARAM_VALUE ``param_value`` float and MAV_PARAM_TYPE of a parameter value."""
    if kind is float:
        return float(value), mavlink.MAV_PARAM_TYPE_REAL32
    as_float: float = struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return as_float, mavlink.MAV_PARAM_TYPE_INT32


def decode_value(kind: type, param_value: float) -> float:
    """The number a PARAM_SET ``param_value`` carries for a parameter of ``kind``."""
    if kind is float:
        return float(param_value)
    as_int: int = struct.unpack("<i", struct.pack("<f", param_value))[0]
    return float(as_int)


def _param_id(raw: str | bytes) -> str:
    return raw.decode(errors="replace") if isinstance(raw, bytes) else raw


class ParamProtocol:
    """PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET for one vehicle.

    The runner passes every received message to :meth:`handle` and sends what it
    returns, and each tick sends what :meth:`poll` returns; :attr:`pending` says how many
    PARAM_VALUEs of a list are still to go.
    """

    def __init__(
        self,
        registry: ParameterRegistry,
        address: Address | None = None,
        per_poll: int = PARAMS_PER_POLL,
    ) -> None:
        if per_poll < 1:
            raise ValueError("per_poll must be at least 1")
        self.registry = registry
        self.address = address or Address()
        self.per_poll = per_poll
        self._queue: list[int] = []

    @property
    def pending(self) -> int:
        """PARAM_VALUEs of the requested list not sent yet."""
        return len(self._queue)

    def handle(self, msg: Message) -> list[Message]:
        """Answer one PARAM_* message (any other message: nothing)."""
        kind = msg.get_type()
        if kind not in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            return []
        if not self.address.accepts(msg.target_system, msg.target_component):
            return []
        if kind == "PARAM_REQUEST_LIST":
            self._queue = list(range(len(self.registry)))
            return []
        if kind == "PARAM_REQUEST_READ":
            return self._read(msg)
        return self._set(msg)

    def poll(self) -> list[Message]:
        """The next PARAM_VALUEs of a requested list, at most ``per_poll`` of them."""
        if not self._queue:
            return []  # no list requested: the common case, every service tick
        names = self.registry.names()
        batch, self._queue = self._queue[: self.per_poll], self._queue[self.per_poll :]
        return [self.value_message(names[index]) for index in batch]

    def value_message(self, name: str) -> Message:
        """PARAM_VALUE of one parameter, with its index and the parameter count."""
        names = self.registry.names()
        value, param_type = encode_value(self.registry.kind(name), self.registry.value(name))
        return mavlink.MAVLink_param_value_message(
            name.encode(), value, param_type, len(names), names.index(name)
        )

    def _read(self, msg: Message) -> list[Message]:
        names = self.registry.names()
        if msg.param_index < 0:
            name = _param_id(msg.param_id)
            return [self.value_message(name)] if name in names else []
        if msg.param_index >= len(names):
            return statustext(Severity.INFO, f"[pm] unknown param ID: {msg.param_index}")
        return [self.value_message(names[msg.param_index])]

    def _set(self, msg: Message) -> list[Message]:
        name = _param_id(msg.param_id)
        if name not in self.registry.names():
            return statustext(Severity.INFO, f"[pm] unknown param: {name}")
        kind = self.registry.kind(name)
        expected = encode_value(kind, self.registry.value(name))[1]
        try:
            if msg.param_type != expected:
                raise ParamError(
                    f"{name}: sent as MAV_PARAM_TYPE {msg.param_type}, "
                    f"the parameter is type {expected}"
                )
            self.registry.set(name, decode_value(kind, msg.param_value))
        except ParamError as exc:
            return [self.value_message(name), *statustext(Severity.WARNING, f"Param: {exc}")]
        return [self.value_message(name)]
