"""A sensor_msgs/JointState read straight from its serialized (CDR) bytes. No ROS import.

Every agent process and the supervisor take every state of every sample, N (N + 1) messages a
sample; converting each into a Python message object was measured to cost about a third of the
message pattern's rate (`benchmarks/message_ceiling.py`, with and without CEILING_RAW=1), so the
states are taken as bytes and read here. Plain CDR (XCDR1) as rmw_fastrtps writes it: a 4-byte
encapsulation header (0x0001 little endian, 0x0000 big endian), then the fields, each aligned to
its size from the end of the header; sequences of doubles are aligned to 8 only when not empty,
and the writer may leave padding after the last field.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

from .errors import InputError

_HEADER = 4
_LITTLE, _BIG = b"\x00\x01", b"\x00\x00"


class JointStateFields(NamedTuple):
    sec: int
    nanosec: int
    frame_id: str
    name: list[str]
    position: list[float]
    velocity: list[float]
    effort: list[float]


class _Reader:
    __slots__ = ("data", "offset", "order")

    def __init__(self, data: bytes):
        if len(data) < _HEADER or data[:2] not in (_LITTLE, _BIG):
            raise InputError("state: not a plain CDR message")
        self.data = data
        self.offset = _HEADER
        self.order = "<" if data[:2] == _LITTLE else ">"

    def _align(self, size: int) -> None:
        self.offset += -(self.offset - _HEADER) % size

    def _take(self, size: int) -> int:
        start = self.offset
        if start + size > len(self.data):
            raise InputError("state: the message ends inside a field")
        self.offset = start + size
        return start

    def uint32(self) -> int:
        self._align(4)
        return struct.unpack_from(self.order + "I", self.data, self._take(4))[0]

    def int32(self) -> int:
        self._align(4)
        return struct.unpack_from(self.order + "i", self.data, self._take(4))[0]

    def string(self) -> str:
        length = self.uint32()
        if length == 0:
            raise InputError("state: a string without its terminating NUL")
        start = self._take(length)
        raw = self.data[start:start + length - 1]
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            raise InputError("state: a string that is not UTF-8") from None

    def strings(self) -> list[str]:
        count = self.uint32()
        if count > len(self.data):  # every string takes at least 5 bytes: refuse absurd counts early
            raise InputError("state: a sequence longer than the message")
        return [self.string() for _ in range(count)]

    def doubles(self) -> list[float]:
        count = self.uint32()
        if count == 0:
            return []
        self._align(8)
        start = self._take(8 * count)
        return list(struct.unpack_from(f"{self.order}{count}d", self.data, start))


def decode_joint_state(data: bytes) -> JointStateFields:
    """The fields of a serialized JointState, or InputError (truncated, not CDR, bad string)."""
    reader = _Reader(bytes(data))
    sec, nanosec = reader.int32(), reader.uint32()
    frame_id = reader.string()
    name = reader.strings()
    return JointStateFields(sec, nanosec, frame_id, name, reader.doubles(), reader.doubles(), reader.doubles())
