"""
A sensor_msgs/JointState read straight from its serialized (CDR) bytes. No ROS import.

Every agent process and the supervisor take every state of every sample, N (N + 1) messages a
sample; converting each into a Python message object was measured to cost about a third of the
message pattern's rate (`benchmarks/message_ceiling.py`, with and without CEILING_RAW=1), so the
states are taken as bytes and read here. Plain CDR (XCDR1) as rmw_fastrtps writes it: a 4-byte
encapsulation header (0x0001 little endian, 0x0000 big endian), then the fields, each aligned to
its size from the end of the header; sequences of doubles are aligned to 8 only when not empty,
and the writer may leave padding after the last field.
"""

from __future__ import annotations

import functools
import struct
from typing import NamedTuple

from .dynamics import NANOSECONDS_PER_SECOND
from .errors import InputError

_HEADER = 4
_LITTLE, _BIG = b"\x00\x01", b"\x00\x00"
#: The joint names of the messages last read, as their bytes and decoded, by (frame, count,
#: offset): a process's names are the same every sample (a host of 10 agents sends 20), so they
#: are compared as bytes instead of decoded string by string. Bounded against senders that vary.
_NAMES_SEEN: dict[tuple, tuple[bytes, tuple]] = {}
MAX_NAMES_SEEN = 256


class JointStateFields(NamedTuple):
    sec: int
    nanosec: int
    frame_id: str
    name: list[str]
    position: list[float]
    velocity: list[float]
    effort: list[float]

    @property
    def stamp_ns(self) -> int:
        return self.sec * NANOSECONDS_PER_SECOND + self.nanosec


_UINT32 = {"<": struct.Struct("<I"), ">": struct.Struct(">I")}
_STAMP = {"<": struct.Struct("<iI"), ">": struct.Struct(">iI")}


def decode_joint_state(data: bytes) -> JointStateFields:
    """
    Return the fields of a serialized JointState, or InputError (truncated, not CDR, bad string).

    Written out field by field with few calls: it runs for every state every process takes.
    """
    data = bytes(data)
    end = len(data)
    if end < _HEADER + 12 or data[:2] not in (_LITTLE, _BIG):
        raise InputError("state: not a plain CDR message, or shorter than a header")
    order = "<" if data[:2] == _LITTLE else ">"
    uint32 = _UINT32[order].unpack_from
    sec, nanosec = _STAMP[order].unpack_from(data, _HEADER)
    offset = _HEADER + 8

    def read_string(offset: int) -> tuple[str, int]:
        offset += -(offset - _HEADER) % 4
        (length,) = uint32(data, offset)
        offset += 4
        if length == 0 or offset + length > end:
            raise InputError("state: a string without its terminating NUL, or past the end")
        return data[offset:offset + length - 1].decode("utf-8"), offset + length

    try:
        frame_id, offset = read_string(offset)
        offset += -(offset - _HEADER) % 4
        (count,) = uint32(data, offset)
        offset += 4
        if count > end:
            raise InputError("state: a sequence longer than the message")
        key = (frame_id, count, offset)
        seen = _NAMES_SEEN.get(key)
        if seen is not None and data.startswith(seen[0], offset):
            names, offset = list(seen[1]), offset + len(seen[0])
        else:
            start, names = offset, []
            for _ in range(count):
                name, offset = read_string(offset)
                names.append(name)
            if len(_NAMES_SEEN) >= MAX_NAMES_SEEN:
                _NAMES_SEEN.clear()
            _NAMES_SEEN[key] = (data[start:offset], tuple(names))
        arrays = []
        for _ in range(3):  # position, velocity, effort
            offset += -(offset - _HEADER) % 4
            (count,) = uint32(data, offset)
            offset += 4
            if count:
                offset += -(offset - _HEADER) % 8
                if offset + 8 * count > end:
                    raise InputError("state: the message ends inside an array")
                arrays.append(list(struct.unpack_from(f"{order}{count}d", data, offset)))
                offset += 8 * count
            else:
                arrays.append([])
    except struct.error:
        raise InputError("state: the message ends inside a field") from None
    except UnicodeDecodeError:
        raise InputError("state: a string that is not UTF-8") from None
    return JointStateFields(sec, nanosec, frame_id, names, *arrays)


def encode_joint_state(stamp_ns: int, frame_id: str, names, position, velocity,
                       effort) -> bytes:
    """
    Serialize a JointState as rmw_fastrtps does (little endian), bytes a publisher sends as is.

    A process publishes one state message a sample: writing its bytes here skips building a
    message object and rclpy's conversion of it. The frame and the names, the same every sample,
    are encoded once.
    """
    sec, nanosec = divmod(stamp_ns, NANOSECONDS_PER_SECOND)
    out = bytearray(_LITTLE)
    out += b"\x00\x00"
    out += _STAMP["<"].pack(sec, nanosec)
    out += _names_block(frame_id, tuple(names))
    for values in (position, velocity, effort):
        out += bytes(-(len(out) - _HEADER) % 4)
        out += _UINT32["<"].pack(len(values))
        if values:
            out += bytes(-(len(out) - _HEADER) % 8)
            out += struct.pack(f"<{len(values)}d", *values)
    out += bytes(-(len(out) - _HEADER) % 4)
    return bytes(out)


@functools.lru_cache(maxsize=MAX_NAMES_SEEN)
def _names_block(frame_id: str, names: tuple) -> bytes:
    """Encode the frame and the names, from just after the stamp (4-aligned there)."""
    out = bytearray()
    for index, text in enumerate((frame_id, None, *names)):
        out += bytes(-len(out) % 4)
        if text is None:   # the names' count, between the frame and the names
            out += _UINT32["<"].pack(len(names))
            continue
        encoded = text.encode("utf-8") + b"\x00"
        out += _UINT32["<"].pack(len(encoded)) + encoded
    return bytes(out)
