"""Any input to a loader, validator or decoder gives a valid object or InputError, nothing else."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import MultiArrayDimension, UInt64MultiArray

from conftest import examples
from sample_consensus import protocol
from sample_consensus.cdr import (decode_joint_state, decode_uint64_multi_array,
                                  encode_joint_state)
from sample_consensus.state_layout import MAX_STATE_MAGNITUDE, StateLayout
from sample_consensus.config import load_config
from sample_consensus.design import Region
from sample_consensus.errors import InputError
from sample_consensus.topology import load_topology_file, validate_team_topology, validate_topology

REGION = Region(1.0, 0.3, 6.0)
floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


def _symmetric(n: int, weights) -> st.SearchStrategy:
    """Symmetric n x n matrices with a zero diagonal: they reach the checks past the first."""
    def build(upper):
        matrix = np.zeros((n, n))
        matrix[np.triu_indices(n, 1)] = upper
        return (matrix + matrix.T).tolist()
    return st.lists(weights, min_size=n * (n - 1) // 2, max_size=n * (n - 1) // 2).map(build)


@pytest.mark.filterwarnings("error")     # an overflow is a check that did not see the input
@settings(max_examples=examples(300))
@given(
    st.one_of(
        st.lists(st.lists(floats, min_size=0, max_size=5), min_size=0, max_size=5),
        st.integers(1, 6).flatmap(
            lambda n: st.lists(
                st.lists(st.floats(-1, 5), min_size=n, max_size=n), min_size=n, max_size=n
            )
        ),
        st.integers(2, 6).flatmap(lambda n: _symmetric(n, st.floats(0, allow_infinity=False))),
    )
)
def test_topology_validator(matrix):
    for validate in (validate_topology, validate_team_topology):
        try:
            spectrum = validate(matrix, REGION)
        except InputError:
            continue
        assert np.all(spectrum >= REGION.lambda_min * (1 - 1e-9)) and np.all(
            spectrum <= REGION.lambda_max * (1 + 1e-9)
        )


yaml_text = st.one_of(
    st.text(max_size=200),
    st.builds(lambda body: "/**:\n  ros__parameters:\n" + body, st.text(max_size=200)),
    st.builds(
        lambda k, v: f"/**:\n  ros__parameters:\n    agents: 3\n    dimensions: 1\n    hmax: 1.0\n"
        "    lambda_min: 0.5\n    lambda_max: 4.0\n    switch_every: 2\n    steps: 5\n    seed: "
        "1\n"
        f"    {k}: {v}\n",
        st.sampled_from(["agents", "hmax", "gain", "topology_file", "seed", "x"]),
        st.text(alphabet="[]{}0123456789.-e,: abc\"'", max_size=20),
    ),
)


@settings(max_examples=examples(300))
@given(yaml_text)
def test_config_file_loader(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("fuzz") / "c.yaml"
    path.write_text(text)
    try:
        config = load_config(path)
    except InputError:
        return
    assert config.agents >= 2 and math.isfinite(config.hmax)


@settings(max_examples=examples(200))
@given(st.text(max_size=300))
def test_topology_file_loader(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("fuzz") / "t.yaml"
    path.write_text(text)
    try:
        load_topology_file(path, 3, REGION)
    except InputError:
        pass


@settings(max_examples=examples(300))
@given(st.lists(st.integers(0, 2**64 - 1), max_size=6))
def test_sample_decoder(data):
    msg = UInt64MultiArray(data=data)
    try:
        k, stamp, topology = protocol.decode_sample(msg)
    except InputError:
        return
    assert (k, stamp, topology) == tuple(data)


@settings(max_examples=examples(300))
@given(
    st.text(max_size=12),
    st.integers(0, 8),
    st.integers(0, 8),
    st.sampled_from(["64FC1", "mono8", "", "64FC2"]),
    st.integers(0, 80),
    st.binary(max_size=600),
    st.integers(0, 1),
)
def test_topology_decoder(frame, height, width, encoding, step, data, bigendian):
    msg = Image(
        height=height, width=width, encoding=encoding, step=step, data=data, is_bigendian=bigendian
    )
    msg.header.frame_id = frame
    try:
        topology_id, _, weights = protocol.decode_topology(msg, 3)
    except InputError:
        return
    assert weights.shape == (3, 3) and topology_id >= 0


@settings(max_examples=examples(300))
@given(st.text(max_size=12), st.lists(floats, max_size=4), st.lists(floats, max_size=4),
       st.integers(0, 2**31 - 1), st.integers(0, 999_999_999))
def test_state_decoder(frame, position, velocity, sec, nanosec):
    msg = JointState(position=position, velocity=velocity)
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    try:
        stamp, [(index, values)] = protocol.decode_states(msg, 4, StateLayout(2, 2, 1))
    except InputError:
        return
    assert 0 <= index < 4 and len(values) == 4 and all(map(math.isfinite, values))
    assert values == [position[0], velocity[0], position[1], velocity[1]]
    assert stamp == sec * 10**9 + nanosec


joint_names = st.sampled_from([
    "agent_0/x", "agent_0/y", "agent_1/x", "agent_1/y", "agent_7/x", "x", "y", "agent_1/z",
    "agent_01/x", "/x", ""])


@settings(max_examples=examples(300))
@given(st.sampled_from(["agent_host_0", "agent_2", "", "agent_9"]),
       st.lists(joint_names, max_size=8), st.lists(floats, max_size=8),
       st.lists(floats, max_size=8), st.booleans())
def test_batch_decoder(frame, names, position, velocity, raw):
    """Refused, or one whole agent's finite state per part, each agent once, as sent."""
    msg = JointState(name=names, position=position, velocity=velocity)
    msg.header.frame_id = frame
    try:
        if raw:
            stamp, states = protocol.decode_serialized_states(
                serialize_message(msg), 4, StateLayout(2, 2, 1))
        else:
            stamp, states = protocol.decode_states(msg, 4, StateLayout(2, 2, 1))
    except InputError:
        return
    indices = [index for index, _ in states]
    assert len(set(indices)) == len(indices) and all(0 <= i < 4 for i in indices)
    for place, (index, values) in enumerate(states):
        assert len(values) == 4 and all(abs(v) <= MAX_STATE_MAGNITUDE for v in values)
        if frame != "agent_2":
            assert names[2 * place:2 * place + 2] == [f"agent_{index}/x", f"agent_{index}/y"]
            assert values == [position[2 * place], velocity[2 * place],
                              position[2 * place + 1], velocity[2 * place + 1]]


def test_a_fuzzed_agent_state_example_is_refused_clearly():
    msg = JointState(position=[1.0, float("nan")], velocity=[0.0, 0.0])
    msg.header.frame_id = "agent_1"
    try:
        protocol.decode_states(msg, 4, StateLayout(2, 2, 1))
    except InputError as error:
        assert "must be finite" in str(error)
    else:
        raise AssertionError("a NaN state was accepted")


#: strings a CDR string can hold (no NUL, no lone surrogate)
cdr_text = st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00")
frames = st.text(alphabet=cdr_text, max_size=12)
names = st.lists(st.text(alphabet=cdr_text, max_size=6), max_size=4)
any_floats = st.lists(st.floats(allow_nan=False), max_size=5)


@settings(max_examples=examples(300))
@given(frames, names, any_floats, any_floats, any_floats, st.integers(-(2**31), 2**31 - 1),
       st.integers(0, 2**32 - 1))
def test_cdr_reader_agrees_with_rclpy_on_every_joint_state(
    frame, name, position, velocity, effort, sec, nanosec
):
    """The hand reader against rclpy's own deserialisation, on rclpy's own serialisation."""
    msg = JointState(name=name, position=position, velocity=velocity, effort=effort)
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    data = serialize_message(msg)
    expected = deserialize_message(data, JointState)
    fields = decode_joint_state(data)
    assert (fields.sec, fields.nanosec, fields.frame_id) == (
        expected.header.stamp.sec,
        expected.header.stamp.nanosec,
        expected.header.frame_id,
    )
    assert fields.name == list(expected.name) and fields.position == list(expected.position)
    assert fields.velocity == list(expected.velocity) and fields.effort == list(expected.effort)
    for cut in range(
        len(data)
    ):  # a truncated message is refused or, cut in the padding, read the same
        try:
            assert decode_joint_state(data[:cut]) == fields
        except InputError:
            pass


@settings(max_examples=examples(300))
@given(frames, names, any_floats, any_floats, any_floats,
       st.integers(0, (2**31 - 1) * 10**9 + 999_999_999))
def test_cdr_writer_is_read_by_rclpy_as_the_message_it_encodes(
    frame, name, position, velocity, effort, stamp_ns
):
    """The hand writer against rclpy's deserialisation, and back through the hand reader."""
    data = encode_joint_state(stamp_ns, frame, name, position, velocity, effort)
    got = deserialize_message(data, JointState)
    assert protocol.nanoseconds(got.header.stamp) == stamp_ns and got.header.frame_id == frame
    assert list(got.name) == name
    for expected, array in ((position, got.position), (velocity, got.velocity),
                            (effort, got.effort)):
        assert np.array_equal(np.asarray(array), np.asarray(expected, dtype=float),
                              equal_nan=True)
    fields = decode_joint_state(data)
    assert fields.stamp_ns == stamp_ns and fields.name == name and fields.frame_id == frame


def test_cdr_reader_follows_a_sender_whose_array_lengths_change():
    """One frame and names, the lengths of the arrays changing: each message read as rclpy does."""
    rng = np.random.default_rng(3)
    for _ in range(40):
        lengths = rng.integers(0, 4, size=3)
        msg = JointState(name=["agent_1/x", "agent_1/y"],
                         position=rng.normal(size=lengths[0]).tolist(),
                         velocity=rng.normal(size=lengths[1]).tolist(),
                         effort=rng.normal(size=lengths[2]).tolist())
        msg.header.frame_id = "agent_host_1"
        fields = decode_joint_state(serialize_message(msg))
        assert (fields.position, fields.velocity, fields.effort) == (
            list(msg.position), list(msg.velocity), list(msg.effort))


uint64s = st.lists(st.integers(0, 2**64 - 1), max_size=6)
dimensions = st.lists(st.tuples(st.text(alphabet=cdr_text, max_size=6), st.integers(0, 2**32 - 1),
                                st.integers(0, 2**32 - 1)), max_size=3)


@settings(max_examples=examples(300))
@given(dimensions, st.integers(0, 2**32 - 1), uint64s)
def test_sample_reader_agrees_with_rclpy_on_every_uint64_multi_array(dims, data_offset, data):
    """Any layout a foreign supervisor might send: the data as rclpy reads it, or InputError."""
    msg = UInt64MultiArray(data=data)
    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=stride)
                      for label, size, stride in dims]
    msg.layout.data_offset = data_offset
    serialized = serialize_message(msg)
    assert decode_uint64_multi_array(serialized) == data
    try:
        assert protocol.decode_serialized_sample(serialized) == protocol.decode_sample(msg)
    except InputError as error:
        assert len(data) != 3 and "expected [k,stamp_ns,topology_id]" in str(error)
    for cut in range(len(serialized)):
        try:
            assert decode_uint64_multi_array(serialized[:cut]) == data
        except InputError:
            pass


@settings(max_examples=examples(300))
@given(st.integers(0, 2**64 - 1), st.integers(0, 2**64 - 1), st.integers(0, 2**64 - 1))
def test_sample_writer_is_read_by_rclpy_as_the_sample_it_encodes(k, stamp_ns, topology_id):
    got = deserialize_message(protocol.serialized_sample(k, stamp_ns, topology_id),
                              UInt64MultiArray)
    expected = protocol.sample_message(k, stamp_ns, topology_id)
    assert list(got.data) == [k, stamp_ns, topology_id] == list(expected.data)
    assert got.layout == expected.layout
    assert protocol.decode_serialized_sample(
        protocol.serialized_sample(k, stamp_ns, topology_id)) == (k, stamp_ns, topology_id)


@settings(max_examples=examples(500))
@given(st.binary(max_size=120))
def test_sample_reader_refuses_garbage_with_an_input_error(data):
    for candidate in (b"\x00\x01\x00\x00" + data, b"\x00\x00\x00\x00" + data, data):
        try:
            values = decode_uint64_multi_array(candidate)
        except InputError:
            continue
        assert all(0 <= v < 2**64 for v in values) and 8 * len(values) <= len(candidate)


@settings(max_examples=examples(500))
@given(st.binary(max_size=120))
def test_cdr_reader_refuses_garbage_with_an_input_error(data):
    try:
        decode_joint_state(b"\x00\x01\x00\x00" + data)
        decode_joint_state(data)
    except InputError:
        pass


def test_cdr_reader_reads_a_big_endian_joint_state():
    """Written by hand from the CDR rules: fields aligned from the end of the 4-byte header."""
    import struct

    # stamp, frame id (offset 8..19)
    body = struct.pack(">iI", 7, 9) + struct.pack(">I", 8) + b"agent_1\x00"
    # one name, padded to 32
    body += struct.pack(">I", 1) + struct.pack(">I", 2) + b"x\x00" + b"\x00\x00"
    body += struct.pack(">I", 1) + b"\x00" * 4 + struct.pack(">d", 1.5)  # position, aligned to 40
    # no velocity; effort at 56
    body += struct.pack(">I", 0) + struct.pack(">I", 1) + struct.pack(">d", -2.0)
    fields = decode_joint_state(b"\x00\x00\x00\x00" + body)
    assert fields == (7, 9, "agent_1", ["x"], [1.5], [], [-2.0])
