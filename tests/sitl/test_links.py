"""The SITL's links under bad input, over loopback: stray datagrams from other ports,
partial and corrupt frames and junk between frames, on UDP and TCP. After each, the
ground station still gets the vehicle's heartbeats and the answer to a request.

The server runs in process (a rover, as fast as the machine allows), its sim time moved
by the test; the peers are real sockets on 127.0.0.1.
"""

from __future__ import annotations

import random
import socket
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from autopilot.mavlink import mavlink
from autopilot.mavlink.signing import LinkSigning
from autopilot.modes import VehicleKind
from sitl.server import SitlServer, TcpLink, UdpEndpoint, UdpLink
from sitl.vehicle import SimulatedVehicle, VehicleConfig
from sitl.world import load_world

INSTANCE = 41
SYSID = INSTANCE + 1
KEY = bytes(range(32))
HEARTBEAT_WAIT_S = 1.5
"""Sim time within which a heartbeat (1 Hz) must have come [s]."""
UNANSWERABLE = 32
"""The parameter index a corrupt frame asks for (the rover has 33): never answered."""


def frame(msg: object, mav: object | None = None) -> bytes:
    """One peer frame (system 255, component 190)."""
    mav = mav or mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    return bytes(msg.pack(mav))  # type: ignore[attr-defined]


def heartbeat() -> object:
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
    )


def request(index: int) -> object:
    """PARAM_REQUEST_READ of parameter ``index``: answered by its PARAM_VALUE."""
    return mavlink.MAVLink_param_request_read_message(SYSID, 1, b"", index)


def corrupt_crc(data: bytes) -> bytes:
    return data[:-1] + bytes([data[-1] ^ 0x5A])


def flipped_bit(data: bytes, bit: int) -> bytes:
    out = bytearray(data)
    out[bit // 8] ^= 1 << (bit % 8)
    return bytes(out)


PARTIAL_255 = bytes([0xFD, 255, 0, 0, 7, 255, 190, 0, 0, 0]) + bytes(20)
"""A MAVLink 2 header announcing a 255-byte payload, and only 20 of them."""


def stray_datagrams() -> list[tuple[str, bytes]]:
    """What a stray sender on another port sends: nothing of it may move the link."""
    rng = random.Random(20)
    hb = frame(heartbeat())
    unknown_id = bytearray(hb)
    unknown_id[7:10] = (0xFFFFF0).to_bytes(3, "little")  # an id no dialect has
    return [
        ("one byte", b"\x00"),
        ("a start marker alone", b"\xfd"),
        ("a partial frame announcing 255 bytes", PARTIAL_255),
        ("a heartbeat with a wrong CRC", corrupt_crc(hb)),
        ("a heartbeat with a flipped payload bit", flipped_bit(hb, 8 * 12 + 3)),
        ("a heartbeat cut short", hb[:-3]),
        ("a frame of an unknown message id", bytes(unknown_id)),
        ("MAVLink 1 header announcing 255 bytes", bytes([0xFE, 255, 0, 255, 190, 0]) + bytes(9)),
        ("random bytes", rng.randbytes(300)),
        ("random bytes full of start markers", bytes(rng.choice((0xFD, 0xFE, 0x00, 255))
                                                     for _ in range(400))),
    ]  # fmt: skip


@dataclass
class Peer:
    """A UDP socket on 127.0.0.1 and what it heard, datagram by datagram."""

    sock: socket.socket
    heard: list[object] = field(default_factory=list)

    @classmethod
    def bound(cls) -> Peer:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)
        return cls(sock)

    @property
    def address(self) -> tuple[str, int]:
        address: tuple[str, int] = self.sock.getsockname()
        return address

    def drain(self) -> list[object]:
        """Read every datagram that has arrived; the messages of this drain."""
        fresh: list[object] = []
        while True:
            try:
                data = self.sock.recv(65_535)
            except BlockingIOError:
                break
            # A fresh parser per datagram: the vehicle sends whole frames.
            fresh += mavlink.MAVLink(None).parse_buffer(data) or []
        self.heard += fresh
        return fresh

    def all_answered(self, indices: range) -> Callable[[], bool]:
        def done() -> bool:
            self.drain()
            return all(answered(self.heard, i) for i in indices)

        return done


class Served:
    """A rover's SITL server with a UDP ground-station link (to ``gcs``) and a TCP link."""

    def __init__(self, tmp_path: Path, signing_key: bytes | None = None) -> None:
        self.gcs, self.stray = Peer.bound(), Peer.bound()
        vehicle = SimulatedVehicle(
            VehicleConfig(VehicleKind.ROVER, load_world("terrestrial-train"), seed=0,
                          params_path=tmp_path / "params.json")
        )  # fmt: skip
        endpoints = [UdpEndpoint("ground station", ("127.0.0.1", 0), self.gcs.address)]
        self.server = SitlServer(
            vehicle, instance=INSTANCE, endpoints=endpoints, tcp_port=0, speedup=None,
            signing_key=signing_key,
        )  # fmt: skip
        udp, tcp = self.server.links
        assert isinstance(udp, UdpLink) and isinstance(tcp, TcpLink)
        self.udp, self.tcp = udp, tcp
        self.vehicle_udp: tuple[str, int] = udp.sock.getsockname()
        self.vehicle_tcp: tuple[str, int] = tcp.server.getsockname()

    def serve(self, sim_s: float) -> None:
        self.server.run(duration_s=sim_s)

    def serve_until(self, done: Callable[[], bool], sim_s: float = 0.1) -> None:
        """Serve at least ``sim_s``, then on until ``done()`` or for 3 s of wall time
        (the kernel may hold a peer's bytes a moment: TCP's delayed ACKs)."""
        self.serve(sim_s)
        deadline = time.monotonic() + 3.0
        while not done() and time.monotonic() < deadline:
            self.serve(0.02)

    def close(self) -> None:
        self.server.close()
        for peer in (self.gcs, self.stray):
            peer.sock.close()


@pytest.fixture()
def served(tmp_path: Path) -> Iterator[Served]:
    served = Served(tmp_path)
    yield served
    served.close()


def answered(messages: list[object], index: int) -> bool:
    return any(
        m.get_type() == "PARAM_VALUE" and m.param_index == index  # type: ignore[attr-defined]
        for m in messages
    )


def heartbeats(messages: list[object]) -> int:
    return sum(m.get_type() == "HEARTBEAT" for m in messages)  # type: ignore[attr-defined]


def gcs_still_served(served: Served, index: int) -> None:
    """The ground station gets a heartbeat and the answer to a request sent now."""
    served.gcs.drain()
    served.gcs.sock.sendto(frame(request(index)), served.vehicle_udp)
    fresh: list[object] = []

    def done() -> bool:
        fresh.extend(served.gcs.drain())
        return answered(fresh, index)

    served.serve_until(done, HEARTBEAT_WAIT_S)
    assert heartbeats(fresh) >= 1, "no heartbeat reached the ground station"
    assert answered(fresh, index), f"request {index} went unanswered"


STRAY = stray_datagrams()


@pytest.mark.parametrize("index", range(len(STRAY)), ids=[name for name, _ in STRAY])
def test_a_stray_udp_sender_changes_nothing(served: Served, index: int) -> None:
    _, datagram = STRAY[index]
    served.gcs.sock.sendto(frame(heartbeat()), served.vehicle_udp)
    served.serve(0.05)
    served.stray.sock.sendto(datagram, served.vehicle_udp)
    served.serve(0.05)
    assert served.udp.remote == served.gcs.address
    gcs_still_served(served, index)
    assert served.stray.drain() == []


def test_a_datagram_ending_in_a_partial_frame_does_not_eat_the_next(served: Served) -> None:
    """From the ground station itself: a request behind a partial frame in one datagram,
    then requests in datagrams of their own; every one is answered."""
    gcs, vehicle = served.gcs.sock, served.vehicle_udp
    gcs.sendto(PARTIAL_255[:12] + frame(request(1)), vehicle)  # a false start, then a frame
    gcs.sendto(frame(request(2)) + PARTIAL_255, vehicle)  # a frame, then a partial one
    for index in (3, 4, 5):
        gcs.sendto(frame(request(index)), vehicle)
    served.serve_until(served.gcs.all_answered(range(1, 6)))
    assert [i for i in range(1, 6) if not answered(served.gcs.heard, i)] == []


def test_junk_between_frames_in_one_datagram_costs_only_the_junk(served: Served) -> None:
    rng = random.Random(3)
    junk = [b"\x00\x01\x02", b"\xfd", b"\xfd\xff\x00", b"\xfe\x20", rng.randbytes(64),
            corrupt_crc(frame(request(UNANSWERABLE)))]  # fmt: skip
    datagram = b"".join(frame(request(10 + i)) + j for i, j in enumerate(junk))
    served.gcs.sock.sendto(datagram + frame(request(10 + len(junk))), served.vehicle_udp)
    indices = range(10, 11 + len(junk))
    served.serve_until(served.gcs.all_answered(indices))
    assert [i for i in indices if not answered(served.gcs.heard, i)] == []
    assert not answered(served.gcs.heard, UNANSWERABLE)


def test_a_valid_frame_from_another_port_takes_the_link_as_px4_does(served: Served) -> None:
    served.stray.sock.sendto(frame(heartbeat()), served.vehicle_udp)
    served.serve(HEARTBEAT_WAIT_S)
    assert served.udp.remote == served.stray.address
    assert heartbeats(served.stray.drain()) >= 1
    served.gcs.sock.sendto(frame(heartbeat()), served.vehicle_udp)  # and back
    served.serve(0.05)
    assert served.udp.remote == served.gcs.address
    gcs_still_served(served, 7)


def test_on_a_signing_link_only_a_signed_frame_moves_it(tmp_path: Path) -> None:
    served = Served(tmp_path, signing_key=KEY)
    try:
        signed = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        LinkSigning(KEY, link_id=1).configure(signed)
        other_key = mavlink.MAVLink(None, srcSystem=254, srcComponent=190)
        LinkSigning(bytes(32), link_id=1).configure(other_key)
        served.gcs.sock.sendto(frame(heartbeat(), signed), served.vehicle_udp)
        served.serve(0.05)
        for unsigned in (frame(heartbeat()), frame(heartbeat(), other_key)):
            served.stray.sock.sendto(unsigned, served.vehicle_udp)  # a heartbeat is let
            served.serve(0.05)  # through unsigned, but it does not move the link
            assert served.udp.remote == served.gcs.address
        gcs_still_served(served, 3)
        served.stray.sock.sendto(frame(heartbeat(), signed), served.vehicle_udp)
        served.serve(0.05)
        assert served.udp.remote == served.stray.address
    finally:
        served.close()


# ---------------------------------------------------------------------------- TCP


class TcpPeer:
    """A TCP client of the vehicle's TCP link; what it heard, parsed as a stream."""

    def __init__(self, address: tuple[str, int]) -> None:
        self.sock = socket.create_connection(address, timeout=5.0)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.setblocking(False)
        self.heard: list[object] = []
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True

    def drain(self) -> list[object]:
        """Read what has arrived; everything heard so far."""
        while True:
            try:
                data = self.sock.recv(65_535)
            except BlockingIOError:
                return self.heard
            if not data:
                return self.heard
            self.heard += self.parser.parse_buffer(data) or []

    def all_answered(self, indices: range) -> Callable[[], bool]:
        return lambda: all(answered(self.drain(), i) for i in indices)


FILL = 20
"""Requests (16 bytes each) that fill the 280 bytes a false start may announce."""


def tcp_cases() -> list[tuple[str, bytes, int]]:
    """Bad bytes on the TCP stream, then that many requests (parameters 10 on)."""
    rng = random.Random(21)
    bad = frame(request(UNANSWERABLE))
    return [
        ("junk without a start marker", b"\x00\x01\x02\x03" * 10, 1),
        ("a frame with a wrong CRC", corrupt_crc(bad), 1),
        ("a flipped bit in a frame", flipped_bit(bad, 8 * 12 + 1), 1),
        # The announced 267 bytes hold the requests behind them; once they have arrived
        # the false frame fails its CRC and the stream is searched again one byte on.
        ("a false start announcing 255 bytes", PARTIAL_255[:3], FILL),
        ("random bytes full of start markers", bytes(rng.choice((0xFD, 0xFE, 0x00, 255))
                                                     for _ in range(200)), FILL),
        ("an unknown message id", bytes([0xFD, 9, 0, 0, 0, 255, 190, 0xF0, 0xFF, 0xFF])
         + bytes(11), 1),
    ]  # fmt: skip


TCP_CASES = tcp_cases()


@pytest.mark.parametrize("case", TCP_CASES, ids=[name for name, _, _ in TCP_CASES])
def test_tcp_resynchronises_after_bad_bytes(served: Served, case: tuple[str, bytes, int]) -> None:
    _, junk, count = case
    client = TcpPeer(served.vehicle_tcp)
    try:
        served.serve(0.05)  # accept the connection
        indices = range(10, 10 + count)
        client.sock.sendall(junk + b"".join(frame(request(i)) for i in indices))
        served.serve_until(client.all_answered(indices), HEARTBEAT_WAIT_S)
        heard = client.drain()
        assert [i for i in indices if not answered(heard, i)] == []
        assert not answered(heard, UNANSWERABLE)
        assert heartbeats(heard) >= 1
        gcs_still_served(served, 0)  # the UDP link is untouched
    finally:
        client.sock.close()


def test_tcp_frames_split_anywhere_are_reassembled(served: Served) -> None:
    client = TcpPeer(served.vehicle_tcp)
    try:
        served.serve(0.05)
        stream = b"".join(frame(request(i)) + b"\xfd" for i in range(20, 26))
        for cut in range(0, len(stream), 7):  # 7-byte pieces, each read on its own tick
            client.sock.sendall(stream[cut : cut + 7])
            served.serve(0.01)
        served.serve_until(client.all_answered(range(20, 26)))
        heard = client.drain()
        assert [i for i in range(20, 26) if not answered(heard, i)] == []
    finally:
        client.sock.close()


def test_two_tcp_clients_partial_frames_do_not_mix(served: Served) -> None:
    first, second = TcpPeer(served.vehicle_tcp), TcpPeer(served.vehicle_tcp)
    try:
        served.serve(0.05)
        mine, theirs = frame(request(5)), frame(request(6))
        first.sock.sendall(mine[:6])
        served.serve(0.02)
        second.sock.sendall(theirs)
        served.serve(0.02)
        first.sock.sendall(mine[6:])
        served.serve_until(first.all_answered(range(5, 7)))
        # Every TCP client hears every answer; each request was decoded whole.
        heard = first.drain()
        assert answered(heard, 5) and answered(heard, 6)
    finally:
        first.sock.close()
        second.sock.close()
