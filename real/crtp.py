"""CRTP on the firmware side: packet header, TOC items, log/param types, setpoint decoders.

What a simulated Crazyflie needs to understand cflib 0.1.34 (the wire format is cflib's
and crazyflie-firmware's; this is an independent re-implementation from their docs):

Header byte: ``port << 4 | 0b1100 | channel`` (bits 2-3 are always set by cflib, ignored
on receive). Payload at most 30 bytes.

| port | name          | channels used here                                         |
|------|---------------|------------------------------------------------------------|
| 2    | param         | 0 TOC, 1 read, 2 write, 3 misc                             |
| 3    | commander     | 0 legacy RPYT setpoint (cflib's close_link sends thrust 0)  |
| 4    | memory        | 0 info, 1 read, 2 write                                    |
| 5    | log           | 0 TOC, 1 settings (create/append/start/stop/delete/reset), |
|      |               | 2 data ``[block, ts 24 bit ms, values]``                   |
| 6    | localization  | 1 generic (LPP short packets: anchor positions)            |
| 7    | generic cmdr  | 0 setpoints (stop 0, legacy velocity 1, full state 6,     |
|      |               | position 7, velocity world 8), 1 meta (notify stop 0)      |
| 8    | high level    | 0 commands (group mask 0, stop 3, go_to 4/12, start        |
|      |               | trajectory 5/13, define trajectory 6, takeoff 7, land 8)   |
| 9    | supervisor    | 0 info (state bitfield 0x0C), 1 commands (arm 1, recover  |
|      |               | 2, emergency stop 3)                                       |
| 13   | platform      | 1 version (protocol version)                               |
| 15   | link control  | 0 echo (pings), 1 link source ("Bitcraze Crazyflie")        |

Units on the wire: high-level yaw in radians; position setpoint yaw in degrees;
velocity-world yaw rate in degrees/s, counter-clockwise positive (``velocityWorldType``
8: the firmware integrates ``attitudeDesired.yaw += yawrate * dt``; only the legacy type
1 negates it, and cflib negates before sending that one, so both mean the same); full
state in mm, mm/s, mm/s^2, a compressed quaternion and body rates in milliradians/s.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass

from mapf_envs.commands import (
    FullStateSetpoint,
    GoTo,
    HighLevelStop,
    Land,
    NotifyStop,
    PositionSetpoint,
    StartTrajectory,
    StopSetpoint,
    Takeoff,
    VelocitySetpoint,
)

MAX_DATA = 30
"""bytes: largest CRTP payload"""

PORT_PARAM, PORT_COMMANDER, PORT_MEM, PORT_LOG = 2, 3, 4, 5
PORT_LOCALIZATION, PORT_GENERIC, PORT_HL, PORT_SUPERVISOR = 6, 7, 8, 9
PORT_PLATFORM, PORT_LINK = 13, 15

PROTOCOL_VERSION = 12
"""reported by the simulated firmware: v2 TOCs (>= 4), go_to v2 (>= 8), velocity world
type 8 (>= 9), start_trajectory v2 (>= 10), supervisor port (>= 12)"""

# log variable types (id -> struct code, size)
LOG_TYPES: dict[int, tuple[str, int]] = {
    0x01: ("B", 1),
    0x02: ("H", 2),
    0x03: ("I", 4),
    0x04: ("b", 1),
    0x05: ("h", 2),
    0x06: ("i", 4),
    0x07: ("f", 4),
    0x08: ("e", 2),
}
LOG_UINT8, LOG_UINT16, LOG_INT8, LOG_FLOAT, LOG_FP16 = 0x01, 0x02, 0x04, 0x07, 0x08

# param types (low nibble of the TOC metadata byte); 0x40 read-only
PARAM_TYPES: dict[int, str] = {
    0x08: "B",
    0x09: "H",
    0x0A: "I",
    0x00: "b",
    0x01: "h",
    0x02: "i",
    0x06: "f",
}
PARAM_UINT8, PARAM_UINT16, PARAM_UINT32, PARAM_FLOAT = 0x08, 0x09, 0x0A, 0x06
PARAM_RO = 0x40

# supervisor bits
SUP_CAN_BE_ARMED, SUP_IS_ARMED, SUP_AUTO_ARM, SUP_CAN_FLY, SUP_IS_FLYING = 0, 1, 2, 3, 4
SUP_IS_LOCKED, SUP_IS_CRASHED, SUP_HL_ACTIVE = 6, 7, 8


@dataclass(frozen=True)
class Packet:
    """One CRTP packet: ``port`` 0..15, ``channel`` 0..3, ``data`` at most 30 bytes."""

    port: int
    channel: int
    data: bytes

    def __post_init__(self) -> None:
        if not (0 <= self.port <= 15 and 0 <= self.channel <= 3):
            raise ValueError(f"CRTP port/channel out of range: {self.port}/{self.channel}")
        if len(self.data) > MAX_DATA:
            raise ValueError(f"CRTP payload of {len(self.data)} bytes exceeds {MAX_DATA}")

    @property
    def header(self) -> int:
        """The CRTP header byte of ``port`` and ``channel``."""
        return header(self.port, self.channel)

    def to_bytes(self) -> bytes:
        """The UDP datagram: header byte then payload (cflib's UdpDriver framing)."""
        return bytes((self.header,)) + self.data

    @classmethod
    def from_bytes(cls, raw: bytes) -> Packet:
        """The packet of a UDP datagram (header byte, then payload); ValueError when empty."""
        if not raw:
            raise ValueError("empty CRTP datagram")
        port, channel = split_header(raw[0])
        return cls(port, channel, bytes(raw[1:]))


def header(port: int, channel: int) -> int:
    """The header byte (bits 2-3 set, as cflib sends them)."""
    return (port & 0x0F) << 4 | 0x0C | (channel & 0x03)


def split_header(h: int) -> tuple[int, int]:
    """(port, channel) of a header byte."""
    return (h >> 4) & 0x0F, h & 0x03


# ------------------------------------------------------------------------------ TOCs
def toc_item(ident: int, type_byte: int, complete_name: str) -> bytes:
    """A v2 TOC item reply payload: ``[2, id16, type, group\\0, name\\0]``."""
    group, name = complete_name.split(".")
    body = struct.pack("<BHB", 2, ident, type_byte) + group.encode() + b"\0" + name.encode() + b"\0"
    if len(body) > MAX_DATA:
        raise ValueError(f"TOC name {complete_name!r} too long for one packet")
    return body


def toc_crc(items: list[tuple[str, int]]) -> int:
    """CRC32 of a TOC's (name, type) list: any change invalidates cflib's TOC cache."""
    text = ";".join(f"{n}:{t}" for n, t in items)
    return zlib.crc32(text.encode()) & 0xFFFFFFFF


def encode_value(code: str, value: float) -> bytes:
    """One value in struct ``code`` (integers rounded and clipped to the type)."""
    if code in ("f", "e", "d"):
        v = float(value)
        if code == "e":
            v = max(-65504.0, min(65504.0, v))
        return struct.pack("<" + code, v)
    bits = struct.calcsize(code) * 8
    lo, hi = (0, 2**bits - 1) if code.isupper() else (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1)
    v = int(round(value)) if math.isfinite(value) else 0
    return struct.pack("<" + code, max(lo, min(hi, v)))


# ------------------------------------------------------------------------------ commands
def decompress_quaternion(comp: int) -> tuple[float, float, float, float]:
    """The firmware's ``quatdecompress``: 2 bits index of the largest component, then
    three (sign bit, 9-bit magnitude scaled by 1/sqrt(2)) -> (x, y, z, w)."""
    mask = (1 << 9) - 1
    largest = comp >> 30
    q = [0.0, 0.0, 0.0, 0.0]
    ss = 0.0
    for i in range(3, -1, -1):
        if i != largest:
            mag = comp & mask
            neg = (comp >> 9) & 1
            comp >>= 10
            q[i] = (mag / mask) / math.sqrt(2.0) * (-1.0 if neg else 1.0)
            ss += q[i] * q[i]
    q[largest] = math.sqrt(max(0.0, 1.0 - ss))
    return q[0], q[1], q[2], q[3]


def _yaw_of_quat(q: tuple[float, float, float, float]) -> float:
    x, y, z, w = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


class Unsupported(ValueError):
    """A packet the simulated firmware does not implement (recorded, not raised to cflib)."""


def decode_generic_setpoint(data: bytes):
    """Port 7 channel 0 -> a streaming command of :mod:`mapf_envs.commands` (radians)."""
    if not data:
        raise Unsupported("empty generic setpoint")
    kind, body = data[0], data[1:]
    if kind == 0:
        return StopSetpoint()
    if kind == 7:
        x, y, z, yaw_deg = struct.unpack("<ffff", body[:16])
        return PositionSetpoint(x, y, z, math.radians(yaw_deg))
    if kind in (1, 8):
        vx, vy, vz, rate_deg = struct.unpack("<ffff", body[:16])
        if kind == 1:  # legacy: the firmware negates
            rate_deg = -rate_deg
        return VelocitySetpoint(vx, vy, vz, math.radians(rate_deg))
    if kind == 6:
        v = struct.unpack("<hhhhhhhhhIhhh", body[:28])
        pos = (v[0] / 1000.0, v[1] / 1000.0, v[2] / 1000.0)
        vel = (v[3] / 1000.0, v[4] / 1000.0, v[5] / 1000.0)
        acc = (v[6] / 1000.0, v[7] / 1000.0, v[8] / 1000.0)
        yaw = _yaw_of_quat(decompress_quaternion(v[9]))
        rr, pr, yr = (v[10] / 1000.0, v[11] / 1000.0, v[12] / 1000.0)
        return FullStateSetpoint(pos, vel, acc, yaw, rr, pr, yr)
    raise Unsupported(f"generic setpoint type {kind}")


def decode_meta(data: bytes):
    """Port 7 channel 1 (meta commands) -> NotifyStop."""
    if data and data[0] == 0:
        ms = struct.unpack("<I", data[1:5])[0] if len(data) >= 5 else 0
        return NotifyStop(int(ms))
    raise Unsupported(f"meta command {data[:1].hex()}")


@dataclass(frozen=True)
class SetGroupMask:
    """HL command 0: the drone's group bitmask."""

    mask: int


@dataclass(frozen=True)
class DefineTrajectory:
    """HL command 6: trajectory ``trajectory_id`` is ``n_pieces`` poly4d pieces at byte
    ``offset`` of trajectory memory (``kind`` 0 poly4d, 1 compressed)."""

    trajectory_id: int
    offset: int
    n_pieces: int
    kind: int


def decode_high_level(data: bytes):
    """Port 8 -> Takeoff, Land, GoTo, HighLevelStop, StartTrajectory, SetGroupMask or
    DefineTrajectory (yaw in radians as cflib sends it)."""
    if not data:
        raise Unsupported("empty high-level packet")
    cmd = data[0]
    if cmd == 0:
        return SetGroupMask(data[1])
    if cmd == 3:
        return HighLevelStop(group_mask=data[1])
    if cmd in (7, 8):
        group, height, yaw, use_current, duration = struct.unpack("<Bff?f", data[1:15])
        cls = Takeoff if cmd == 7 else Land
        return cls(height, duration, None if use_current else yaw, group)
    if cmd == 4:
        group, rel, x, y, z, yaw, dur = struct.unpack("<BBfffff", data[1:23])
        return GoTo(x, y, z, yaw, dur, relative=bool(rel), group_mask=group)
    if cmd == 12:
        group, rel, lin, x, y, z, yaw, dur = struct.unpack("<BBBfffff", data[1:24])
        return GoTo(x, y, z, yaw, dur, relative=bool(rel), linear=bool(lin), group_mask=group)
    if cmd == 5:
        group, rel, rev, tid, scale = struct.unpack("<BBBBf", data[1:9])
        return StartTrajectory(tid, scale, bool(rel), bool(rev), group)
    if cmd == 13:
        group, rel, _rel_yaw, rev, tid, scale = struct.unpack("<BBBBBf", data[1:10])
        return StartTrajectory(tid, scale, bool(rel), bool(rev), group)
    if cmd == 6:
        tid, _location, kind, offset, n = struct.unpack("<BBBIB", data[1:9])
        return DefineTrajectory(tid, offset, n, kind)
    raise Unsupported(f"high-level command {cmd}")


POLY4D_BYTES = 132
"""bytes of one poly4d piece in trajectory memory: 4 x 8 float32 coefficients, duration"""


def decode_poly4d(raw: bytes):
    """One poly4d piece (132 bytes) -> :class:`mapf_envs.commands.PolyPiece`."""
    from mapf_envs.commands import PolyPiece

    vals = struct.unpack("<33f", raw[:POLY4D_BYTES])
    coeffs = tuple(tuple(float(c) for c in vals[8 * k : 8 * k + 8]) for k in range(4))
    return PolyPiece(float(vals[32]), coeffs)  # type: ignore[arg-type]
