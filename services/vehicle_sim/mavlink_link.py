"""A MAVLink 2 endpoint over UDP on loopback, and the NED <-> ENU conversions of the MAVLink edge.

Both sides of the vehicle link use it: the internal autopilot binds PX4 SITL's
port (14580) and sends to the offboard port (14540); the offboard client binds
14540 and answers whoever spoke to it last. Garbage and truncated packets are
skipped (pymavlink's robust parsing) and counted.
"""

from __future__ import annotations

import select
import socket

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

PX4_OFFBOARD_PORT = 14540  # where PX4 SITL sends its onboard-link telemetry
PX4_LOCAL_PORT = 14580  # where PX4 SITL listens for that link
PX4_GCS_LOCAL_PORT = 18570  # where PX4 SITL instance 0 listens for its ground-station link (18570 + instance)

# PX4's main modes (custom_mode bits 16-23) and AUTO sub-modes (bits 24-31)
PX4_MAIN = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6, "STABILIZED": 7}
PX4_AUTO = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6}
PX4_POSCTL = {"POSCTL": 0, "ORBIT": 1}  # POSCTL's sub-modes (px4_custom_mode.h)
_SUBS = {"AUTO": PX4_AUTO, "POSCTL": PX4_POSCTL}


def px4_custom_mode(main: str, sub: str | None = None) -> int:
    return (PX4_MAIN[main] << 16) | ((_SUBS[main][sub] << 24) if sub else 0)


def px4_mode_name(custom_mode: int) -> str:
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    name = next((k for k, v in PX4_MAIN.items() if v == main), f"MAIN{main}")
    if name == "AUTO":
        name += "." + next((k for k, v in PX4_AUTO.items() if v == sub), f"SUB{sub}")
    elif name == "POSCTL" and sub == PX4_POSCTL["ORBIT"]:
        name += ".ORBIT"
    return name


def ned_to_enu(v) -> np.ndarray:
    """(north, east, down) -> (east, north, up)."""
    return np.array([v[1], v[0], -v[2]], dtype=float)


def enu_to_ned(v) -> np.ndarray:
    """(east, north, up) -> (north, east, down)."""
    return np.array([v[1], v[0], -v[2]], dtype=float)


def yaw_enu_to_ned(yaw_enu_rad: float) -> float:
    """ENU yaw (from east, counter-clockwise) -> NED yaw (from north, clockwise)."""
    return float(np.pi / 2 - yaw_enu_rad)


yaw_ned_to_enu = yaw_enu_to_ned  # the same reflection both ways


class UdpMavlink:
    """Send and receive MAVLink 2 messages on one UDP socket bound to 127.0.0.1:`local_port`."""

    def __init__(self, local_port: int, remote_port: int | None = None, system_id: int = 1, component_id: int = 1,
                 host: str = "127.0.0.1"):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, local_port))
        self.sock.setblocking(False)
        self.local_port = self.sock.getsockname()[1]
        self.remote = (host, remote_port) if remote_port else None
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self._expected0 = self.mav.expected_length
        self.bad_packets = 0

    def send(self, msg) -> None:
        if self.remote is None:
            return  # nobody has spoken to us yet
        try:
            self.sock.sendto(msg.pack(self.mav), self.remote)
        except OSError:
            pass  # the peer is gone; the link-loss logic of each side deals with it

    def receive(self) -> list:
        """Every message waiting on the socket (non-blocking); learns the peer's address when it has none."""
        out = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:
                return out
            # a datagram holds whole packets: drop any partial frame the last one left in the parser
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            self.mav.expected_length = self._expected0
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_type() == "BAD_DATA":
                    self.bad_packets += 1
                    continue
                if self.remote is None:
                    self.remote = addr
                out.append(msg)

    def wait(self, timeout_s: float) -> bool:
        """Block until a datagram is waiting or timeout_s passes; True if one is waiting."""
        ready, _, _ = select.select([self.sock], [], [], max(timeout_s, 0.0))
        return bool(ready)

    def close(self) -> None:
        self.sock.close()


class MemoryMavlink:
    """UdpMavlink's interface without a socket: MAVLink 2 packets (packed as on the wire, decoded with their
    checksums checked) handed to a peer in the same process. `agpf sim` links the companion and the internal
    autopilot with a pair."""

    def __init__(self, system_id: int = 1, component_id: int = 1):
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.peer: "MemoryMavlink | None" = None
        self.inbox: list[bytes] = []
        self.local_port = 0
        self.bad_packets = 0

    @classmethod
    def pair(cls, a_ids: tuple[int, int], b_ids: tuple[int, int]) -> tuple["MemoryMavlink", "MemoryMavlink"]:
        a, b = cls(*a_ids), cls(*b_ids)
        a.peer, b.peer = b, a
        return a, b

    def send(self, msg) -> None:
        if self.peer is not None:
            self.peer.inbox.append(msg.pack(self.mav))

    def receive(self) -> list:
        data, self.inbox = self.inbox, []
        out = []
        for packet in data:  # each a whole packet, as send packed it: decoded without the byte parser's framing
            try:
                out.append(self.mav.decode(bytearray(packet)))
            except mavlink.MAVError:
                self.bad_packets += 1
        return out

    def wait(self, timeout_s: float) -> bool:
        return bool(self.inbox)

    def close(self) -> None:
        self.peer = None


class LinkSet:
    """Several MAVLink links of one autopilot as one (PX4 runs a MAVLink instance per link: the onboard one of
    the companion, the ground station's). A message with a target (MISSION_*, COMMAND_ACK) goes to the links
    its target was heard on; everything else (telemetry, heartbeats, PARAM_VALUE) to all."""

    def __init__(self, links: list):
        self.links = list(links)
        self.mav = self.links[0].mav  # for encoding only: each link packs with its own sequence
        self._heard: list[set] = [set() for _ in self.links]

    @property
    def local_port(self) -> int:
        return self.links[0].local_port

    @property
    def bad_packets(self) -> int:
        return sum(link.bad_packets for link in self.links)

    def send(self, msg) -> None:
        target = (getattr(msg, "target_system", 0), getattr(msg, "target_component", 0))
        chosen = [link for link, heard in zip(self.links, self._heard) if target[0] and
                  any(s == target[0] and (target[1] in (0, c)) for s, c in heard)]
        for link in chosen or self.links:
            link.send(msg)

    def receive(self) -> list:
        out = []
        for link, heard in zip(self.links, self._heard):
            for msg in link.receive():
                heard.add((msg.get_srcSystem(), msg.get_srcComponent()))
                out.append(msg)
        return out

    def wait(self, timeout_s: float) -> bool:
        socks = [getattr(link, "sock", None) for link in self.links]
        if all(s is not None for s in socks):
            ready, _, _ = select.select(socks, [], [], max(timeout_s, 0.0))
            return bool(ready)
        return any(link.wait(timeout_s if k == 0 else 0.0) for k, link in enumerate(self.links))

    def close(self) -> None:
        for link in self.links:
            link.close()
