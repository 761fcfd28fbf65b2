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
#: The joint names of the messages last read, as their bytes and decoded, and the layout of
#: their arrays, by (byte order, frame, count, offset): a process's names are the same every
#: sample (a host of 10 agents sends 20), so they are compared as bytes instead of decoded string
#: by string. Bounded against senders that vary.
_NAMES_SEEN: dict[tuple, list] = {}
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


def _plain_cdr(data, what: str) -> tuple[bytes, str]:
    """Return the message as bytes and its byte order ("<" or ">"), or InputError."""
    data = bytes(data)
    magic = data[:2]
    if len(data) < _HEADER + 12 or magic not in (_LITTLE, _BIG):
        raise InputError(f"{what}: not a plain CDR message, or shorter than a header")
    return data, "<" if magic == _LITTLE else ">"


def decode_joint_state(data: bytes) -> JointStateFields:
    """
    Return the fields of a serialized JointState, or InputError (truncated, not CDR, bad string).

    It runs for every state every process takes: a sender's names and the lengths of its arrays,
    the same every sample, are compared as bytes and read in one unpack (``_NAMES_SEEN``).
    """
    data, order = _plain_cdr(data, "state")
    end = len(data)
    uint32 = _UINT32[order].unpack_from
    sec, nanosec = _STAMP[order].unpack_from(data, _HEADER)
    offset = _HEADER + 8

    try:
        frame_id, offset = _read_string(data, offset, uint32)
        offset += -(offset - _HEADER) % 4
        (count,) = uint32(data, offset)
        offset += 4
        if count > end:
            raise InputError("state: a sequence longer than the message")
        key = (order, frame_id, count, offset)
        seen = _NAMES_SEEN.get(key)
        if seen is not None and data.startswith(seen[0], offset):
            names, offset = list(seen[1]), offset + len(seen[0])
            arrays = _known_arrays(data, offset, seen[2])
            if arrays is not None:
                return JointStateFields(sec, nanosec, frame_id, names, *arrays)
        else:
            start, names = offset, []
            for _ in range(count):
                name, offset = _read_string(data, offset, uint32)
                names.append(name)
            if len(_NAMES_SEEN) >= MAX_NAMES_SEEN:
                _NAMES_SEEN.clear()
            seen = _NAMES_SEEN[key] = [data[start:offset], tuple(names), None]
        arrays, counts, start = [], [], offset
        for _ in range(3):  # position, velocity, effort
            values, offset = _read_sequence(data, offset, order, "d", "state")
            arrays.append(values)
            counts.append(len(values))
        seen[2] = (_arrays_struct(order, start, counts), tuple(counts))
    except struct.error:
        raise InputError("state: the message ends inside a field") from None
    except UnicodeDecodeError:
        raise InputError("state: a string that is not UTF-8") from None
    return JointStateFields(sec, nanosec, frame_id, names, *arrays)


def _read_string(data: bytes, offset: int, uint32, what: str = "state") -> tuple[str, int]:
    """Read the string that begins at ``offset`` (4-aligned first): (text, offset after it)."""
    offset += -(offset - _HEADER) % 4
    (length,) = uint32(data, offset)
    offset += 4
    if length == 0 or offset + length > len(data):
        raise InputError(f"{what}: a string without its terminating NUL, or past the end")
    return data[offset:offset + length - 1].decode("utf-8"), offset + length


def _read_sequence(data: bytes, offset: int, order: str, code: str,
                   what: str) -> tuple[list, int]:
    """
    Read a sequence of 8-byte numbers (struct ``code``) at ``offset``: (values, offset after).

    Its length is 4-aligned, its values 8-aligned only when there are any.
    """
    offset += -(offset - _HEADER) % 4
    (count,) = _UINT32[order].unpack_from(data, offset)
    offset += 4
    if not count:
        return [], offset
    offset += -(offset - _HEADER) % 8
    if offset + 8 * count > len(data):
        raise InputError(f"{what}: the message ends inside an array")
    return list(struct.unpack_from(f"{order}{count}{code}", data, offset)), offset + 8 * count


def decode_uint64_multi_array(data: bytes) -> list[int]:
    """
    Return the data of a serialized std_msgs/UInt64MultiArray, or InputError.

    Its layout (the dimensions' labels, sizes and strides, the data offset) is read past, not
    kept: the sample that every agent process takes each t_k needs only its three numbers, and
    reading them here skips building the message and layout objects.
    """
    data, order = _plain_cdr(data, "sample")
    uint32 = _UINT32[order].unpack_from
    try:
        (dimensions,) = uint32(data, _HEADER)
        offset = _HEADER + 4
        if dimensions > len(data):
            raise InputError("sample: a sequence longer than the message")
        for _ in range(dimensions):
            _, offset = _read_string(data, offset, uint32, "sample")    # the label
            offset += -(offset - _HEADER) % 4 + 8                       # size, stride
        offset += -(offset - _HEADER) % 4 + 4                           # data_offset
        return _read_sequence(data, offset, order, "Q", "sample")[0]
    except struct.error:
        raise InputError("sample: the message ends inside a field") from None
    except UnicodeDecodeError:
        raise InputError("sample: a label that is not UTF-8") from None


def encode_uint64_multi_array(label: str, values) -> bytes:
    """
    Serialize a UInt64MultiArray of one dimension ``label`` as rmw_fastrtps does (little endian).

    The supervisor's sample, written here as bytes a publisher sends as is.
    """
    out = bytearray(_LITTLE)
    out += b"\x00\x00"
    out += _UINT32["<"].pack(1) + _string(label)
    out += bytes(-(len(out) - _HEADER) % 4)
    out += struct.pack("<III", len(values), len(values), 0)    # size, stride, data_offset
    _write_sequence(out, "Q", values)
    return bytes(out)


def _write_sequence(out: bytearray, code: str, values) -> None:
    """Append a sequence of 8-byte numbers (struct ``code``) as ``_read_sequence`` reads it."""
    out += bytes(-(len(out) - _HEADER) % 4)
    out += _UINT32["<"].pack(len(values))
    if values:
        out += bytes(-(len(out) - _HEADER) % 8)
        out += struct.pack(f"<{len(values)}{code}", *values)


def _known_arrays(data: bytes, offset: int, shape) -> list | None:
    """
    Read position, velocity and effort in one unpack if they have the lengths of ``shape``.

    ``shape`` = (struct, lengths) of the last message of the same frame and names: a process
    sends the same lengths every sample. None if there is no shape yet, or it does not fit.
    """
    if shape is None or len(data) - offset < shape[0].size:
        return None
    values = shape[0].unpack_from(data, offset)
    p, v, e = shape[1]
    if values[0] != p or values[1 + p] != v or values[2 + p + v] != e:
        return None
    return [list(values[1:1 + p]), list(values[2 + p:2 + p + v]), list(values[3 + p + v:])]


def _arrays_struct(order: str, offset: int, counts) -> struct.Struct:
    """Return the layout of the three sequences of ``counts`` doubles that begin at ``offset``."""
    layout = order
    for count in counts:
        pad = -(offset - _HEADER) % 4
        layout += f"{pad}xI"
        offset += pad + 4
        if count:
            pad = -(offset - _HEADER) % 8
            layout += f"{pad}x{count}d"
            offset += pad + 8 * count
    return struct.Struct(layout)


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
        _write_sequence(out, "d", values)
    out += bytes(-(len(out) - _HEADER) % 4)
    return bytes(out)


@functools.lru_cache(maxsize=MAX_NAMES_SEEN)
def _names_block(frame_id: str, names: tuple) -> bytes:
    """Encode the frame and the names, from just after the stamp (4-aligned there)."""
    out = bytearray(_string(frame_id))
    out += bytes(-len(out) % 4) + _UINT32["<"].pack(len(names))
    for name in names:
        out += bytes(-len(out) % 4) + _string(name)
    return bytes(out)


def _string(text: str) -> bytes:
    """Encode a CDR string: its length with the NUL, its UTF-8 bytes, the NUL."""
    encoded = text.encode("utf-8") + b"\x00"
    return _UINT32["<"].pack(len(encoded)) + encoded
