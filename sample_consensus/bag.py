"""
A rosbag2 bag in the MCAP storage format, written from serialized CDR messages.

The layout is what `ros2 bag record -s mcap` writes: a folder with ``metadata.yaml`` and
``<folder>_0.mcap`` (profile ros2, ros2msg schemas, cdr channels with their offered QoS, and the
bag metadata in an MCAP metadata record named rosbag2). For crash safety the chunk in progress
is finished and flushed, and metadata.yaml rewritten with the counts so far, every time
``flush`` is called: a killed writer loses at most what came after its last flush.
No ROS import: the recorder node feeds it bytes from raw subscriptions.
"""

from __future__ import annotations

import os
from pathlib import Path

import yaml

from . import __version__
from .errors import InputError, optional

#: At most this much message data is buffered before a chunk is written.
CHUNK_BYTES = 256 * 1024


def _typestore():
    typesys = optional("rosbags.typesys", "bags")
    return typesys.get_typestore(typesys.Stores.ROS2_JAZZY)


def qos_dict(qos) -> dict:
    """Write an rclpy QoSProfile in the form rosbag2 (metadata version 9) writes."""
    def duration(d):
        return {"sec": d.nanoseconds // 1_000_000_000, "nsec": d.nanoseconds % 1_000_000_000}

    return {
        "history": qos.history.name.lower(), "depth": qos.depth,
        "reliability": qos.reliability.name.lower(), "durability": qos.durability.name.lower(),
        "deadline": duration(qos.deadline), "lifespan": duration(qos.lifespan),
        "liveliness": qos.liveliness.name.lower(),
        "liveliness_lease_duration": duration(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": qos.avoid_ros_namespace_conventions,
    }


class BagWriter:
    """Append-only writer of one bag folder; ``close`` (or the last ``flush``) makes it whole."""

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        if self.folder.exists() and any(self.folder.iterdir()):
            raise InputError(f"bag: {self.folder} exists and is not empty; choose a new folder")
        mcap_writer = optional("mcap.writer", "bags")   # before anything is made on disk
        typestore = _typestore()
        self.folder.mkdir(parents=True, exist_ok=True)
        self.file = self.folder / f"{self.folder.name}_0.mcap"
        self._stream = open(self.file, "wb")
        self._writer = mcap_writer.Writer(
            self._stream, chunk_size=CHUNK_BYTES, compression=mcap_writer.CompressionType.NONE
        )
        self._writer.start(profile="ros2", library=f"sample_consensus {__version__}")
        self._typestore = typestore
        self.topics: dict[str, dict] = {}
        self.custom_data: dict[str, str] = {}
        self.first_ns: int | None = None
        self.last_ns = 0
        self.closed = False
        self._write_metadata()

    def add_topic(self, topic: str, msgtype: str, offered_qos: list[dict]) -> None:
        msgdef, _ = self._typestore.generate_msgdef(msgtype, ros_version=2)
        schema = self._writer.register_schema(
            name=msgtype, encoding="ros2msg", data=msgdef.encode()
        )
        channel = self._writer.register_channel(
            topic=topic, message_encoding="cdr", schema_id=schema,
            metadata={"offered_qos_profiles": yaml.safe_dump(offered_qos, sort_keys=False)})
        self.topics[topic] = {"type": msgtype, "channel": channel, "qos": offered_qos, "count": 0,
                              "hash": self._typestore.hash_rihs01(msgtype)}

    def write(self, topic: str, receive_ns: int, data: bytes) -> None:
        entry = self.topics[topic]
        self._writer.add_message(
            channel_id=entry["channel"],
            log_time=receive_ns,
            publish_time=receive_ns,
            data=data,
            sequence=entry["count"],
        )
        entry["count"] += 1
        self.first_ns = receive_ns if self.first_ns is None else min(self.first_ns, receive_ns)
        self.last_ns = max(self.last_ns, receive_ns)

    def flush(self) -> None:
        """Finish the chunk in progress and bring metadata.yaml up to date."""
        self._writer.flush()
        self._write_metadata()

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._writer.add_metadata(
            "rosbag2",
            {
                "serialized_metadata": yaml.safe_dump(
                    self.metadata()["rosbag2_bagfile_information"]
                )
            },
        )
        self._writer.finish()
        self._stream.close()
        self._write_metadata()

    def metadata(self) -> dict:
        start = self.first_ns or 0
        duration = max(0, self.last_ns - start)
        count = sum(t["count"] for t in self.topics.values())
        return {
            "rosbag2_bagfile_information": {
                "version": 9,
                "storage_identifier": "mcap",
                "duration": {"nanoseconds": duration},
                "starting_time": {"nanoseconds_since_epoch": start},
                "message_count": count,
                "topics_with_message_count": [
                    {
                        "topic_metadata": {
                            "name": topic,
                            "type": t["type"],
                            "serialization_format": "cdr",
                            "offered_qos_profiles": t["qos"],
                            "type_description_hash": t["hash"],
                        },
                        "message_count": t["count"],
                    }
                    for topic, t in self.topics.items()
                ],
                "compression_format": "",
                "compression_mode": "",
                "relative_file_paths": [self.file.name],
                "files": [
                    {
                        "path": self.file.name,
                        "starting_time": {"nanoseconds_since_epoch": start},
                        "duration": {"nanoseconds": duration},
                        "message_count": count,
                    }
                ],
                "custom_data": dict(self.custom_data),
                "ros_distro": "jazzy",
            }
        }

    def _write_metadata(self) -> None:
        temporary = self.folder / "metadata.yaml.tmp"
        temporary.write_text(yaml.safe_dump(self.metadata(), sort_keys=False))
        os.replace(temporary, self.folder / "metadata.yaml")
