"""Recording: two independent readers, crash safety, analysis from the bag alone, inspection."""

import io
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from conftest import CONFIG_DIR
from sample_consensus.analysis import analyze, iter_messages, read_run
from sample_consensus.config import from_mapping
from sample_consensus.design import controller
from sample_consensus.launch import run_in_process
from sample_consensus.simulate import simulate
from processes import end, processes_mentioning

pytestmark = pytest.mark.processes


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """
    Record a short in-process run, 2-D, switching every 3 samples.

    Agent 0 alone in its process, 1 to 3 in another: both kinds of state message are recorded.
    """
    config = from_mapping(dict(agents=4, dimensions=2, hmax=1.0, lambda_min=0.5, lambda_max=8.0,
                               switch_every=3, steps=40, seed=13))
    bag = tmp_path_factory.mktemp("bags") / "run"
    supervisor = run_in_process(config, timeout=60, record=bag, groups=[[0], [1, 2, 3]])
    return config, bag, supervisor.trajectories()


def _by_agent(states, t, msg):
    """
    Add a message's states by (t ns, agent name), by the documented joint names alone.

    A lone agent's joints are x, y in its frame agent_<i>; a process's, agent_<i>/x, agent_<i>/y.
    """
    names = list(msg.name)
    owners = [name.split("/")[0] if "/" in name else msg.header.frame_id for name in names]
    for owner in dict.fromkeys(owners):
        places = [j for j, o in enumerate(owners) if o == owner]
        states[(t, owner)] = ([msg.position[j] for j in places],
                              [msg.velocity[j] for j in places])


def _states_mcap(bag):
    """Every state as published, read with mcap + mcap-ros2-support only."""
    states = {}
    file = next(bag.glob("*.mcap"))
    with open(file, "rb") as stream:
        for _, channel, _, msg in make_reader(
            stream, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages():
            if channel.topic == "/consensus/states":
                _by_agent(states, msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec, msg)
    return states


def _states_rosbags(bag):
    """Read the same with rosbags' reader and CDR decoder."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    states = {}
    with Reader(bag) as reader:
        connections = [c for c in reader.connections if c.topic == "/consensus/states"]
        for connection, _, raw in reader.messages(connections=connections):
            msg = store.deserialize_cdr(raw, connection.msgtype)
            _by_agent(states, msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec, msg)
        # and every other topic decodes too
        for connection, _, raw in reader.messages(
            connections=[c for c in reader.connections if c not in connections]
        ):
            store.deserialize_cdr(raw, connection.msgtype)
    return states


def _expected(trajectories):
    h = trajectories["h"][0]
    stamps = np.concatenate([[0], np.cumsum(np.round(h * 1e9).astype(np.int64))])
    return stamps, trajectories["position"][0], trajectories["velocity"][0]


@pytest.mark.parametrize("reader", [_states_mcap, _states_rosbags])
def test_every_sample_of_every_agent_is_in_the_bag_bit_for_bit(recorded, reader):
    config, bag, trajectories = recorded
    states = reader(bag)
    stamps, position, velocity = _expected(trajectories)
    assert len(states) == len(stamps) * config.agents
    for k, t in enumerate(stamps):
        for i in range(config.agents):
            p, v = states[(int(t), f"agent_{i}")]
            assert p == position[k, i].tolist() and v == velocity[k, i].tolist()


def test_metadata_counts_types_and_provenance(recorded):
    config, bag, _ = recorded
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["storage_identifier"] == "mcap" and info["version"] == 9
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert topics["/consensus/states"]["message_count"] == (config.steps + 1) * 2   # processes
    assert topics["/consensus/states"]["topic_metadata"]["type"] == "sensor_msgs/msg/JointState"
    assert topics["/consensus/sample"]["message_count"] == config.steps + 1
    assert info["message_count"] == sum(t["message_count"] for t in topics.values())
    provenance = info["custom_data"]
    assert json.loads(provenance["sample_consensus.config"])["seed"] == config.seed
    gain, transform = controller(config.region)
    assert json.loads(provenance["sample_consensus.K"]) == gain.tolist()
    assert json.loads(provenance["sample_consensus.T"]) == transform.tolist()
    assert provenance["sample_consensus.version"]


def test_analysis_from_the_bag_agrees_with_the_simulator(recorded):
    config, bag, _ = recorded
    report = analyze(bag)
    assert report["outcome"] == "finished" and report["samples"] == config.steps + 1
    assert report["lyapunov_decreased_every_sample"] is True
    assert report["samples_with_missing_states"] == {} and report["missing_sample_indices"] == []
    assert report["simulator_agrees"] is True
    gain, transform = controller(config.region)
    expected = simulate(config, gain, transform, runs=1)
    np.testing.assert_allclose(report["disagreement"], expected.disagreement[0], rtol=1e-9)
    np.testing.assert_allclose(report["lyapunov"], expected.lyapunov[0], rtol=1e-9)


def _copy_to_change(bag, tmp_path):
    """Return a copy of ``bag``'s folder, its MCAP file in it and the original file's bytes."""
    copy = tmp_path / bag.name
    copy.mkdir()
    (copy / "metadata.yaml").write_bytes((bag / "metadata.yaml").read_bytes())
    original = next(bag.glob("*.mcap"))
    return copy, copy / original.name, original.read_bytes()


def test_a_bag_cut_at_any_byte_is_read_to_its_last_whole_record_or_refused(recorded, tmp_path):
    """
    A writer killed mid-write leaves the file cut anywhere: analysis reads it or says why.

    Seen: cut at 90 % of its size, inside a record, the reader raised struct.error.
    """
    from sample_consensus.errors import InputError

    cut, file, whole = _copy_to_change(recorded[1], tmp_path)
    for size in range(0, len(whole), max(1, len(whole) // 300)):
        file.write_bytes(whole[:size])
        try:
            read_run(cut)
        except InputError as error:   # too little left, never "corrupt"
            assert "holds no run status" in str(error)


def test_a_bag_with_bytes_changed_is_analyzed_or_refused_with_the_reason(recorded, tmp_path):
    """
    Seen: a changed byte in a schema made the decoder raise its own errors (NameError...).

    A changed length made the reader's read overflow (OverflowError).
    """
    from sample_consensus.errors import InputError

    changed, file, whole = _copy_to_change(recorded[1], tmp_path)
    refused = 0
    for seed in range(80):
        rng = np.random.default_rng(seed)
        data = bytearray(whole)
        for place in rng.integers(0, len(data), size=1 + seed % 3):
            data[place] ^= int(rng.integers(1, 256))
        file.write_bytes(bytes(data))
        try:
            analyze(changed)
        except InputError as error:
            refused += 1
            assert str(error).startswith("bag: ")
    assert refused > 0   # the chunks' CRCs are checked: most changes are found


def test_analysis_reports_missing_states(recorded, tmp_path):
    """A bag with one agent's states cut out (rewritten without them) is reported, not hidden."""
    from sample_consensus.bag import BagWriter

    config, bag, _ = recorded
    cut = tmp_path / "cut"
    writer = BagWriter(cut)
    with open(next(bag.glob("*.mcap")), "rb") as stream:
        reader = make_reader(stream)
        for schema, channel, message in reader.iter_messages():
            if channel.topic not in writer.topics:
                writer.add_topic(channel.topic, schema.name, [])
            if (
                channel.topic == "/consensus/states"
                and b"agent_0" in message.data   # the lone agent's own messages
                and message.log_time % 3 == 0
            ):
                continue
            writer.write(channel.topic, message.log_time, message.data)
    writer.close()
    report = analyze(cut)
    assert report["samples_with_missing_states"]
    assert all(missing == [0] for missing in report["samples_with_missing_states"].values())


def _launch(config_path, out, bag, *extra):
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sample_consensus.cli",
            "run",
            str(config_path),
            "--out",
            str(out),
            "--record",
            str(bag),
            "--paced",
            "--time-scale",
            "0.02",
            *extra,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )


def _wait_for_messages(bag, count, timeout=60):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            info = yaml.safe_load((bag / "metadata.yaml").read_text())[
                "rosbag2_bagfile_information"
            ]
            if info["message_count"] >= count:
                return info
        except (OSError, TypeError, KeyError, yaml.YAMLError):
            pass
        time.sleep(0.1)
    raise AssertionError(f"the recorder did not reach {count} messages in {timeout} s")


def test_sigint_midway_leaves_a_valid_bag(tmp_path):
    out, bag = tmp_path / "out", tmp_path / "bag"
    # 20,000 samples (10 min paced): the signal comes midway however slowly a loaded machine runs
    launcher = _launch(CONFIG_DIR / "example1.yaml", out, bag, "--steps", "20000")
    try:
        # about 7 messages a sample and 32 heartbeats a second: 500 messages hold some 50 samples
        _wait_for_messages(bag, 500)
        launcher.send_signal(signal.SIGINT)
        launcher.communicate(timeout=60)
        assert launcher.returncode == 130
        assert processes_mentioning(str(tmp_path)) == []
        info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        with open(next(bag.glob("*.mcap")), "rb") as stream:
            summary = make_reader(stream).get_summary()  # a closed file has its summary and index
        assert summary is not None and summary.statistics.message_count == info["message_count"]
        assert len(_states_rosbags(bag)) == sum(
            t["message_count"]
            for t in info["topics_with_message_count"]
            if t["topic_metadata"]["name"] == "/consensus/states"
        )
        run = read_run(bag)
        assert len(run.samples) >= 30
    finally:
        end(launcher, str(tmp_path), interrupt=False)


def test_sigterm_to_the_recorder_closes_its_bag(tmp_path):
    out, bag = tmp_path / "out", tmp_path / "bag"
    launcher = _launch(CONFIG_DIR / "example1.yaml", out, bag)
    try:
        _wait_for_messages(bag, 200)
        (recorder,) = processes_mentioning(f"bag:={bag}")
        os.kill(recorder, signal.SIGTERM)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and processes_mentioning(f"bag:={bag}"):
            time.sleep(0.05)
        assert processes_mentioning(f"bag:={bag}") == []
        info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        with open(next(bag.glob("*.mcap")), "rb") as stream:
            summary = make_reader(
                stream
            ).get_summary()  # closed properly: summary and index are there
        assert (
            summary is not None
            and summary.statistics.message_count == info["message_count"] >= 200
        )
    finally:
        end(launcher, str(tmp_path))


def test_sigkilled_recorder_loses_at_most_its_last_flush_interval(tmp_path):
    """The recorder flushes every 0.5 s: what it flushed survives SIGKILL, readable as a stream."""
    out, bag = tmp_path / "out", tmp_path / "bag"
    launcher = _launch(CONFIG_DIR / "example1.yaml", out, bag)
    try:
        _wait_for_messages(bag, 300)
        (recorder,) = [pid for pid in processes_mentioning(f"bag:={bag}")]
        os.kill(recorder, signal.SIGKILL)
        killed_at = time.time_ns()
        flushed = yaml.safe_load((bag / "metadata.yaml").read_text())[
            "rosbag2_bagfile_information"
        ]
        launcher.send_signal(signal.SIGINT)
        launcher.communicate(timeout=60)
        # streams the truncated file up to its last complete record
        messages = list(iter_messages(bag))
        assert len(messages) >= flushed["message_count"]
        last_log_time = max(t for _, t, _ in messages)
        # flush interval 0.5 s, plus the timer's and our delay
        assert killed_at - last_log_time < 1.5e9
        stamps = {
            t
            for topic, _, msg in messages
            if topic == "/consensus/sample"
            for t in [int(msg.data[1])]
        }
        assert len(stamps) > 30
    finally:
        end(launcher, str(tmp_path), interrupt=False)


def test_topics_echo_and_watch_see_a_system_in_another_process(tmp_path):
    from sample_consensus.inspect_tools import echo, list_topics, watch

    domain = os.environ["ROS_DOMAIN_ID"]
    launcher = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sample_consensus.cli",
            "run",
            str(CONFIG_DIR / "example1.yaml"),
            "--out",
            str(tmp_path),
            "--paced",
            "--time-scale",
            "0.05",
            "--domain-id",
            domain,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 60
        rows = {}

        def discovered():
            return rows.get("/consensus/states", [0, 0, "0"])[2] == "6" and \
                rows.get("/consensus/sample", [0, 0, "0"])[2] == "1"

        while time.monotonic() < deadline and not discovered():
            # the nodes start within seconds; list until all seven are discovered
            listing = io.StringIO()
            assert list_topics(3.0, listing) == 0 or time.monotonic() < deadline
            rows = {line.split()[0]: line.split() for line in listing.getvalue().splitlines()[1:]}
        assert rows["/consensus/states"][1] == "sensor_msgs/msg/JointState"
        assert int(rows["/consensus/states"][2]) == 6       # six agents publish
        assert int(rows["/consensus/sample"][2]) == 1       # one supervisor
        printed = io.StringIO()
        assert echo("consensus/states", 3, 10.0, 32, printed) == 0
        documents = [yaml.safe_load(d) for d in printed.getvalue().split("---") if d.strip()]
        assert len(documents) == 3 and all(
            d["header"]["frame_id"].startswith("agent_") for d in documents
        )
        frames = io.StringIO()
        assert watch(6.0, 0.5, True, frames) == 0
        assert "run: running" in frames.getvalue() and "disagreement" in frames.getvalue()
    finally:
        end(launcher, str(tmp_path))
    assert processes_mentioning(str(tmp_path)) == []
