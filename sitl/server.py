"""`navstack sitl`: one simulated vehicle on the wire, speaking MAVLink 2 like PX4 SITL.

The server owns the sockets and the pacing; the vehicle side of every MAVLink service
(parameters, missions, commands, telemetry, offboard) lives in ``autopilot.mavlink`` and
is wired here. Links, per PX4 SITL for instance ``i``:

- ground station: UDP from 127.0.0.1:18570+i to 127.0.0.1:14550;
- offboard API: UDP from 127.0.0.1:14580+i to 127.0.0.1:14540+i;
- optionally a TCP server on 127.0.0.1:5760+i (``--master tcp:…`` peers).

A UDP link sends to its default remote until a peer writes to it, then answers the
address it last heard a valid frame from (as PX4 does): a datagram moves the link only if
it holds a frame that passes the CRC check (and the signature check, when the link
signs); junk from anywhere changes nothing. Each datagram is decoded on its own and each
TCP connection as a stream that resynchronises after a bad frame
(:mod:`autopilot.mavlink.framing`). Every link carries all telemetry.

Pacing: the simulation is stepped in lockstep with the services, its clock held to
``speedup`` × wall time (``None``: as fast as the machine allows). Between bursts of
physics steps the server reads every socket, hands each message to the services and
sends what is due; no step is ever skipped, so a run is as deterministic as its inputs.
"""

from __future__ import annotations

import math
import select
import socket
import struct
import sys
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from autopilot.commander import CommandResult
from autopilot.mavlink import Address, Message, mavlink, statustext
from autopilot.mavlink.commands import CommandProtocol, EpisodeReset
from autopilot.mavlink.framing import StreamDecoder, decode_datagram, is_trusted
from autopilot.mavlink.missions import MissionProtocol
from autopilot.mavlink.offboard import OffboardReceiver
from autopilot.mavlink.params import ParamProtocol
from autopilot.mavlink.sending import send_on_all
from autopilot.mavlink.signing import LinkSigning, load_key
from autopilot.mavlink.streams import StreamScheduler
from autopilot.mavlink.telemetry import OBSTACLE_LAYOUTS, Telemetry, answer_timesync
from autopilot.modes import VehicleKind
from autopilot.params import ParamError, read_param_file
from navstack import checks
from sitl.lidar import LAYOUTS, all_round
from sitl.vehicle import SimulatedVehicle, default_body_radius_m
from sitl.world import TRAINING_WORLD, VEHICLE_ROBOT, World, WorldError, load_world

STEPS_PER_TICK = 5
"""Physics steps between two service ticks: 10 ms of sim time."""
CATCH_UP_LIMIT_S = 0.02
"""The most wall-clock time a paced SITL makes up after falling behind [s]. Beyond it the
pace starts again from now: a sim racing to catch up would run faster than ``speedup``,
and a peer that paused meanwhile would miss more than ``speedup`` × its pause of vehicle
time (an offboard stream keyed to the vehicle's clock then looks lost to the vehicle)."""
MAX_DATAGRAM = 65_535


PORT_TAKEN_HINT = "another SITL of the same --instance?"
"""Ends the message of a SITL whose ports are taken (those who start SITLs look for it)."""


@dataclass(frozen=True)
class UdpEndpoint:
    """One UDP link: the local address the vehicle binds and where it sends by default."""

    name: str
    local: tuple[str, int]
    remote: tuple[str, int]


def px4_endpoints(instance: int, host: str = "127.0.0.1") -> list[UdpEndpoint]:
    """PX4 SITL's two UDP links for vehicle ``instance``."""
    return [
        UdpEndpoint("ground station", (host, 18570 + instance), (host, 14550)),
        UdpEndpoint("offboard API", (host, 14580 + instance), (host, 14540 + instance)),
    ]


class Tlog:
    """A telemetry log: each frame behind its 8-byte big-endian UNIX time in µs, the
    format pymavlink's ``mavlogdump.py`` and ground stations read."""

    def __init__(self, path: Path) -> None:
        self._file: BinaryIO = path.open("wb")

    def write(self, frame: bytes) -> None:
        self._file.write(struct.pack(">Q", int(time.time() * 1e6)) + frame)

    def close(self) -> None:
        self._file.close()


class _Link(ABC):
    """A pymavlink codec on one transport; subclasses say how bytes travel."""

    def __init__(self, name: str, sysid: int, tlog: Tlog | None) -> None:
        self.name = name
        self.mav = mavlink.MAVLink(self, srcSystem=sysid, srcComponent=1)
        self.tlog = tlog

    # pymavlink writes packed frames to its "file"; this object is that file.
    def write(self, frame: bytes) -> None:
        if self.tlog is not None:
            self.tlog.write(frame)
        self.transmit(frame)

    @abstractmethod
    def transmit(self, frame: bytes) -> None:
        """Put one packed frame on the wire."""

    @abstractmethod
    def receive(self) -> list[Message]:
        """Every message that has arrived, without waiting."""

    def send(self, message: Message) -> None:
        self.mav.send(message)

    def logged(self, messages: list[Message]) -> list[Message]:
        """``messages``, written to the tlog first."""
        if self.tlog is not None:
            for message in messages:
                self.tlog.write(bytes(message.get_msgbuf()))
        return messages


class UdpLink(_Link):
    def __init__(self, endpoint: UdpEndpoint, sysid: int, tlog: Tlog | None) -> None:
        super().__init__(endpoint.name, sysid, tlog)
        self.endpoint = endpoint
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # No SO_REUSEADDR: on UDP it lets a second SITL of the same instance share the
        # port, and the two vehicles then answer each other's peers.
        try:
            self.sock.bind(endpoint.local)
        except OSError as exc:
            self.sock.close()
            host, port = endpoint.local
            raise OSError(
                exc.errno,
                f"cannot bind the {endpoint.name} link to UDP {host}:{port}: {exc.strerror}"
                f" ({PORT_TAKEN_HINT})",
            ) from exc
        self.sock.setblocking(False)
        self.remote = endpoint.remote

    def transmit(self, frame: bytes) -> None:
        # Nobody listening (ECONNREFUSED on loopback) is normal: UDP is fire and forget.
        # (try/except, not contextlib.suppress: this runs for every frame on every link.)
        try:  # noqa: SIM105
            self.sock.sendto(frame, self.remote)
        except OSError:
            pass

    def receive(self) -> list[Message]:
        messages: list[Message] = []
        while True:
            try:
                data, sender = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, ConnectionRefusedError):
                return messages
            received = decode_datagram(self.mav, data)
            if any(is_trusted(self.mav, message) for message in received):
                self.remote = sender
            messages.extend(self.logged(received))

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()


class TcpLink(_Link):
    """A TCP server; every connected client gets all traffic."""

    def __init__(self, local: tuple[str, int], sysid: int, tlog: Tlog | None) -> None:
        super().__init__("TCP", sysid, tlog)
        self.local = local
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind(local)
        self.server.listen(4)
        self.server.setblocking(False)
        self.clients: dict[socket.socket, StreamDecoder] = {}

    def transmit(self, frame: bytes) -> None:
        for client in list(self.clients):
            try:
                client.sendall(frame)
            except OSError:
                self._drop(client)

    def _drop(self, client: socket.socket) -> None:
        del self.clients[client]
        client.close()

    def receive(self) -> list[Message]:
        while True:
            try:
                client, _ = self.server.accept()
            except BlockingIOError:
                break
            client.setblocking(False)
            self.clients[client] = StreamDecoder(self.mav)
        messages: list[Message] = []
        for client, stream in list(self.clients.items()):
            try:
                data = client.recv(MAX_DATAGRAM)
            except BlockingIOError:
                continue
            except OSError:
                data = b""
            if not data:
                self._drop(client)
                continue
            messages.extend(self.logged(stream.feed(data)))
        return messages

    def fileno(self) -> int:
        return self.server.fileno()

    def close(self) -> None:
        for client in self.clients:
            client.close()
        self.server.close()


class SitlServer:
    """A :class:`SimulatedVehicle` behind MAVLink links.

    Args:
        vehicle: the vehicle to serve.
        instance: PX4 instance number; the system id is ``instance + 1``.
        endpoints: the UDP links (default: PX4's for the instance).
        tcp_port: also serve TCP on this port (``None``: no TCP).
        speedup: sim seconds per wall second; ``None`` for as fast as possible.
        signing_key: 32-byte MAVLink 2 signing key; ``None`` leaves links unsigned.
        tlog: write every frame in and out to this file.
        ground_truth: stream SIM_STATE (the simulator's truth) for evaluation.
        obstacle_layout: how telemetry reports the LIDAR
            (:data:`autopilot.mavlink.telemetry.OBSTACLE_LAYOUTS`).
    """

    def __init__(
        self,
        vehicle: SimulatedVehicle,
        *,
        instance: int = 0,
        endpoints: list[UdpEndpoint] | None = None,
        tcp_port: int | None = None,
        speedup: float | None = 1.0,
        signing_key: bytes | None = None,
        tlog: Path | None = None,
        ground_truth: bool = False,
        obstacle_layout: str = "task",
    ) -> None:
        if speedup is not None and not speedup > 0:
            raise ValueError(f"speedup must be positive, got {speedup}")
        self.vehicle = vehicle
        self.sysid = instance + 1
        self.speedup = speedup
        self.address = Address(system=self.sysid)
        self._tlog = Tlog(tlog) if tlog is not None else None
        self.links: list[UdpLink | TcpLink] = [
            UdpLink(e, self.sysid, self._tlog) for e in (endpoints or px4_endpoints(instance))
        ]
        if tcp_port is not None:
            self.links.append(TcpLink(("127.0.0.1", tcp_port), self.sysid, self._tlog))
        # The links a tick asks select() about; TCP links read their clients themselves.
        self._udp_links = [link for link in self.links if isinstance(link, UdpLink)]
        self._tcp_links = [link for link in self.links if isinstance(link, TcpLink)]
        self._codecs = [link.mav for link in self.links]  # what a broadcast sends on
        self.signing: list[LinkSigning] = []
        if signing_key is not None:
            for link_id, link in enumerate(self.links):
                signing = LinkSigning(signing_key, link_id=link_id)
                signing.configure(link.mav)
                self.signing.append(signing)
        commander, geo = vehicle.firmware.commander, vehicle.firmware.geo
        self.streams = StreamScheduler()
        self.params = ParamProtocol(vehicle.firmware.registry, self.address)
        self.missions = MissionProtocol(commander, geo, time.monotonic, self.address)
        self.commands = CommandProtocol(
            commander, self.streams, self.missions, geo, self._reset, self.address
        )
        self.offboard = OffboardReceiver(commander, self.address)
        self.telemetry = Telemetry(vehicle, self.address, obstacle_layout=obstacle_layout)
        for name, factory in self.telemetry.factories().items():
            self.streams.register(name, factory)
        if ground_truth:
            self.streams.register("SIM_STATE", self.telemetry.sim_state)
        self.streams.register("MISSION_CURRENT", self.missions.mission_current_message)
        self.received = 0
        self.refused_setpoints = 0

    # ------------------------------------------------------------------ services

    def _reset(self, request: EpisodeReset) -> CommandResult:
        north, east, _ = request.start_ned
        start = None if math.isnan(north) or math.isnan(east) else np.array([north, east, 0.0])
        try:
            self.vehicle.reset_episode(start, request.yaw, request.seed)
        except ValueError as exc:
            return CommandResult.refuse(str(exc))
        return CommandResult.ok()

    def handle(self, message: Message) -> list[Message]:
        """Everything the services answer to one received message."""
        self.received += 1
        kind = message.get_type()
        if kind == "TIMESYNC":
            reply = answer_timesync(message, self.vehicle.clock.now_us)
            return [] if reply is None else [reply]
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            verdict = self.offboard.handle(message, self.vehicle.clock.now_us)
            if verdict is not None and not verdict.accepted:
                self.refused_setpoints += 1
            return []
        return (
            self.params.handle(message)
            + self.missions.handle(message)
            + (self.commands.handle(message))
        )

    def _tick(self) -> None:
        """Read every link, answer, then send what is due."""
        # One select() for the UDP links instead of a failing recvfrom() on each: at
        # --speedup max nobody sends most ticks, and those calls were 6 % of the rover's.
        readable, _, _ = select.select(self._udp_links, [], [], 0.0)
        for link in [*readable, *self._tcp_links]:
            for message in link.receive():
                for answer in self.handle(message):
                    link.send(answer)
        outgoing = self.params.poll() + self.missions.poll() + self.missions.progress()
        for event in self.vehicle.firmware.commander.take_events():
            outgoing += statustext(int(event.severity), event.text)
        outgoing += self.streams.poll(self.vehicle.clock.now_us)
        if outgoing:
            self._broadcast(outgoing)

    def _broadcast(self, messages: Iterable[Message]) -> None:
        for message in messages:
            send_on_all(message, self._codecs)

    # ------------------------------------------------------------------ the loop

    def describe(self) -> list[str]:
        """One line per endpoint, for the console."""
        lines = []
        for link in self.links:
            if isinstance(link, UdpLink):
                local, remote = link.endpoint.local, link.endpoint.remote
                lines.append(f"{link.name}: udp {local[0]}:{local[1]} -> {remote[0]}:{remote[1]}")
            else:
                lines.append(f"{link.name}: tcp server {link.local[0]}:{link.local[1]}")
        return lines

    def run(
        self,
        duration_s: float | None = None,
        should_stop: Callable[[], bool] = lambda: False,
    ) -> None:
        """Serve until ``duration_s`` of sim time has passed or ``should_stop()``."""
        vehicle = self.vehicle
        start_sim = vehicle.clock.now_s
        # The pace: sim time `pace_sim` at wall time `pace_wall`, then `speedup` × wall.
        pace_sim, pace_wall = start_sim, time.monotonic()
        sockets: list[Any] = list(self.links)
        while not should_stop():
            if duration_s is not None and vehicle.clock.now_s - start_sim >= duration_s:
                return
            if self.speedup is None:
                allowed = math.inf
            else:
                now_wall = time.monotonic()
                allowed = pace_sim + (now_wall - pace_wall) * self.speedup
                limit = CATCH_UP_LIMIT_S * self.speedup
                if allowed - vehicle.clock.now_s > limit:
                    pace_sim, pace_wall = vehicle.clock.now_s + limit, now_wall
                    allowed = pace_sim
            steps = 0
            while steps < STEPS_PER_TICK and vehicle.clock.now_s < allowed:
                vehicle.step()
                steps += 1
            self._tick()
            if steps < STEPS_PER_TICK and self.speedup is not None:
                ahead_s = (vehicle.clock.now_s - allowed) / self.speedup
                select.select(sockets, [], [], max(ahead_s, 0.0) + 0.001)

    def close(self) -> None:
        for link in self.links:
            link.close()
        if self._tlog is not None:
            self._tlog.close()


MAX_INSTANCE = 254
"""The highest PX4 instance: its system id, instance + 1, is at most 255 (0 is MAVLink's
broadcast id)."""


@dataclass(frozen=True)
class SitlSettings:
    """One ``navstack sitl``: the vehicle, its world, its links and its pace.

    Every value is checked on construction (:mod:`navstack.checks`): a bad one raises
    ValueError naming its option and what it accepts, before anything runs.

    Attributes:
        vehicle: the vehicle kind.
        world: world name or file; ``None``: the training world of the vehicle's robot
            (:data:`sitl.world.VEHICLE_ROBOT`). It must be a world of that robot.
        instance: PX4 instance i, 0 to :data:`MAX_INSTANCE`: system id i + 1, and PX4's
            ports for it (:func:`px4_endpoints`).
        speedup: sim seconds per wall second, positive; ``None``: as fast as possible.
        home: latitude [deg], longitude [deg] and altitude AMSL [m] of the local origin;
            ``None``: :class:`~autopilot.geodesy.GeoReference`'s.
        seed: seeds the vehicle's sensors, at least 0.
        start_ne_m: start position in the world, (north, east) [m], inside the arena and
            outside every obstacle; ``None``: the vehicle's default.
        signing_key: file of the MAVLink 2 signing key (32 raw bytes or 64 hex
            characters); ``None``: unsigned links.
        tlog: log every frame in and out to this ``.tlog``.
        tcp_port: also serve TCP on this port.
        gcs_port: the ground station's UDP port; ``None``: PX4's 14550.
        offboard_port: the offboard API's UDP port; ``None``: PX4's 14540 + i.
        host: the IPv4 address to bind and send to.
        params: the parameter file; ``None``: ``~/.navstack/instance-<i>/params.json``.
        ground_truth: stream SIM_STATE (the simulator's truth).
        duration_s: stop after this much sim time [s], at least 0; ``None``: when stopped.
        protocol: whose LIDAR the vehicle carries (:data:`sitl.lidar.LAYOUTS`): the
            ``navstack`` protocol's (the paper's text) or the ``authors``'.
        obstacle_layout: how the vehicle reports obstacles
            (:data:`autopilot.mavlink.telemetry.OBSTACLE_LAYOUTS`): ``task``, the
            protocol's LIDAR beams in OBSTACLE_DISTANCE; ``px4-72`` and
            ``distance-sensors``, an all-round scanner of the protocol LIDAR's span
            (:func:`sitl.lidar.all_round`) in PX4's 72 sectors or a ring of rangefinders.
    """

    vehicle: VehicleKind = VehicleKind.COPTER
    world: str | None = None
    instance: int = 0
    speedup: float | None = 1.0
    home: tuple[float, float, float] | None = None
    seed: int = 0
    start_ne_m: tuple[float, float] | None = None
    signing_key: Path | None = None
    tlog: Path | None = None
    tcp_port: int | None = None
    gcs_port: int | None = None
    offboard_port: int | None = None
    host: str = "127.0.0.1"
    params: Path | None = None
    ground_truth: bool = False
    duration_s: float | None = None
    protocol: str = "navstack"
    obstacle_layout: str = "task"

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "vehicle", VehicleKind(self.vehicle))
        except ValueError:
            kinds = " or ".join(kind.value for kind in VehicleKind)
            raise checks.refuse("--vehicle", kinds, self.vehicle) from None
        if self.obstacle_layout not in OBSTACLE_LAYOUTS:
            raise checks.refuse(
                "--obstacle-layout", " or ".join(OBSTACLE_LAYOUTS), self.obstacle_layout
            )
        if self.protocol not in LAYOUTS:
            raise checks.refuse("--protocol", " or ".join(LAYOUTS), self.protocol)
        checks.within("--instance", self.instance, 0, MAX_INSTANCE, "0-254 (system id 1-255)")
        if self.speedup is not None:
            checks.positive("--speedup", self.speedup)
        if self.home is not None:
            lat, lon, alt = self.home
            checks.within("--home latitude", lat, -90, 90)
            checks.within("--home longitude", lon, -180, 180)
            checks.finite("--home altitude", alt)
        checks.at_least("--seed", self.seed, 0)
        for option, port in (("--tcp-port", self.tcp_port), ("--gcs-port", self.gcs_port),
                             ("--offboard-port", self.offboard_port)):  # fmt: skip
            if port is not None:
                checks.port(option, port)
        if self.duration_s is not None:
            checks.at_least("--duration", self.duration_s, 0)
        try:
            socket.inet_aton(self.host)
        except OSError:
            raise checks.refuse("--host", "an IPv4 address such as 127.0.0.1", self.host) from None
        self._check_files()
        self._check_world_and_start()

    def _check_files(self) -> None:
        if self.signing_key is not None:
            checks.readable_file("--signing-key", self.signing_key)
            try:
                load_key(self.signing_key)
            except ValueError as exc:
                raise checks.OptionError(f"--signing-key {exc}") from None
        if self.tlog is not None:
            checks.writable_file("--tlog", self.tlog)
        path = self.params_path
        if path.exists():
            checks.readable_file("--params", path)
            try:
                read_param_file(path)
            except ParamError as exc:
                raise checks.OptionError(f"--params {exc}") from None

    def _check_world_and_start(self) -> None:
        try:
            world = self.loaded_world
        except WorldError as exc:
            raise checks.OptionError(f"--world: {exc}") from None
        robot = VEHICLE_ROBOT[self.vehicle]
        if world.robot != robot:
            raise checks.OptionError(
                f"--world {world.name} is a world of the {world.robot} robot, not of the "
                f"{self.vehicle.value}'s ({robot})"
            )
        if self.start_ne_m is None:
            return
        north, east = self.start_ne_m
        problem = world.point_problem(north, east)
        radius = default_body_radius_m(self.vehicle)
        if problem is None and not world.is_clear(north, east, radius):
            problem = (
                f"the {self.vehicle.value}'s body (radius {radius:g} m) touches an obstacle or wall"
            )
        if problem is not None:
            raise checks.OptionError(f"--start {north:g},{east:g}: {problem} of {world.name}")

    @cached_property
    def loaded_world(self) -> World:
        """The world the vehicle is simulated in."""
        return load_world(self.world or TRAINING_WORLD[VEHICLE_ROBOT[self.vehicle]])

    @property
    def params_path(self) -> Path:
        """The parameter file, given or per instance."""
        default = Path.home() / ".navstack" / f"instance-{self.instance}" / "params.json"
        return self.params or default

    def endpoints(self) -> list[UdpEndpoint]:
        """PX4's UDP links of the instance on ``host``, with the ports given."""
        endpoints = px4_endpoints(self.instance, self.host)
        if self.gcs_port is not None:
            gcs = endpoints[0]
            endpoints[0] = UdpEndpoint(gcs.name, gcs.local, (gcs.remote[0], self.gcs_port))
        if self.offboard_port is not None:
            api = endpoints[1]
            endpoints[1] = UdpEndpoint(api.name, api.local, (api.remote[0], self.offboard_port))
        return endpoints


def run_sitl(settings: SitlSettings) -> int:
    """The ``navstack sitl`` command: build the vehicle and serve it until stopped."""
    import signal

    from autopilot.geodesy import GeoReference
    from sitl.vehicle import VehicleConfig

    kind, world = settings.vehicle, settings.loaded_world
    geo = GeoReference(*settings.home) if settings.home else GeoReference()
    params = settings.params_path
    lidar = LAYOUTS[settings.protocol][VEHICLE_ROBOT[kind]]
    if settings.obstacle_layout != "task":
        lidar = all_round(lidar)
    try:
        vehicle = SimulatedVehicle(
            VehicleConfig(kind, world, seed=settings.seed, start_ned=settings.start_ne_m,
                          geo=geo, params_path=params, lidar=lidar)
        )  # fmt: skip
    except ParamError as exc:  # a stored value the parameter's limits refuse
        print(f"navstack sitl: --params {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:  # the start: the vehicle's body would touch something there
        print(f"navstack sitl: --start: {exc}", file=sys.stderr)
        return 2
    key = load_key(settings.signing_key) if settings.signing_key else None
    try:
        server = SitlServer(
            vehicle,
            instance=settings.instance,
            endpoints=settings.endpoints(),
            tcp_port=settings.tcp_port,
            speedup=settings.speedup,
            signing_key=key,
            tlog=settings.tlog,
            ground_truth=settings.ground_truth,
            obstacle_layout=settings.obstacle_layout,
        )
    except OSError as exc:
        raise SystemExit(f"navstack sitl: {exc.strerror or exc}") from None
    stop = False

    def request_stop(*_: object) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    pace = "max" if settings.speedup is None else f"{settings.speedup:g}x"
    print(f"navstack sitl: {kind.value} in {world.name}, sysid {server.sysid}, speed {pace}")
    for line in server.describe():
        print(f"  {line}")
    print(f"  parameters: {params}", flush=True)
    try:
        server.run(settings.duration_s, should_stop=lambda: stop)
    finally:
        server.close()
    return 0
