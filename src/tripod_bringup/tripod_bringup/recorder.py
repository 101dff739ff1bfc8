"""Writing a rosbag2-compatible MCAP recording (DESIGN.md section 7, issue 6).

Pure (no rclpy): `McapRecordingWriter` takes CDR bytes (serialized in the node by rclpy) and
writes them as rosbag2_storage_mcap does: profile ``ros2``; one schema per type, named
``pkg/msg/Name``, encoding ``ros2msg``, data the full concatenated definition; one channel per
topic, message encoding ``cdr``, metadata ``offered_qos_profiles`` (rosbag2 YAML, version 9)
and ``topic_type_hash``; chunked, with chunk and message indexes, statistics and summary
offsets; at close the ``rosbag2`` metadata record (``serialized_metadata``: BagMetadata YAML,
version 9, no wrapping key). Log time is the receive time, publish time the message stamp.

Flush policy (robust to SIGKILL): a chunk is closed, its message indexes written and the stream
flushed whenever it exceeds ``chunk_size_bytes`` or ``flush_period_s`` has passed since the last
flush (checked on each write and by `flush_if_due`, which the node calls from a timer); so a
SIGKILL loses at most the last ``flush_period_s`` of data. The ``tripod_run`` metadata record is
written first, so a cut-off file still says what ran.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping, Sequence

import yaml
from mcap.writer import CompressionType, IndexType, Writer

from tripod_bringup.recording import (
    PROFILE, ROSBAG2_METADATA, ROSBAG2_METADATA_KEY, RUN_INFO_METADATA, Recording,
    open_recording)
from tripod_msgs_py.mcap_schema import MESSAGE_ENCODING, SCHEMA_ENCODING
from tripod_msgs_py.topics import ALL_TOPICS

ROSBAG2_METADATA_VERSION = 9  # Jazzy
ROS_DISTRO = "jazzy"
LIBRARY = "tripod_bringup.recorder (python mcap)"
COMPRESSIONS = {"none": CompressionType.NONE, "zstd": CompressionType.ZSTD,
                "lz4": CompressionType.LZ4}
@dataclass(frozen=True)
class RecorderConfig:
    """Parameters of recorder_node (STYLE.md convention 4)."""

    output: str = "recording.mcap"    # path of the MCAP file (parent directories are made)
    topics: tuple[str, ...] = ALL_TOPICS  # topics to record (DESIGN.md section 6)
    # topics whose publishers must have matched the recorder before it subscribes to
    # /ground_truth/state (tripod-launch --record: the simulator holds t = 0 until that
    # subscription, so the whole run of every stream is recorded); at most matched_first_s
    matched_first: tuple[str, ...] = ()
    matched_first_s: float = 10.0
    run_info: tuple[str, ...] = ()    # "key=value" strings for the tripod_run record
    flush_period_s: float = 0.5       # close the chunk and flush at least this often
    chunk_size_bytes: int = 256 * 1024
    compression: str = "zstd"         # none | zstd | lz4 (chunk compression)

    def __post_init__(self):
        if not isinstance(self.output, str) or not self.output:
            raise ValueError(f"output must be a file path, got {self.output!r}")
        unknown = [t for t in self.topics + self.matched_first if t not in ALL_TOPICS]
        if not self.topics or unknown:
            raise ValueError(f"topics must be a non-empty list of contract topics "
                             f"{list(ALL_TOPICS)}, got unknown {unknown or 'none (empty list)'}")
        parse_run_info(self.run_info)
        if not (math.isfinite(self.flush_period_s) and self.flush_period_s > 0):
            raise ValueError(f"flush_period_s must be a finite number > 0, got "
                             f"{self.flush_period_s!r}")
        if self.chunk_size_bytes < 1024:
            raise ValueError(f"chunk_size_bytes must be >= 1024, got {self.chunk_size_bytes}")
        if self.compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {sorted(COMPRESSIONS)}, got "
                             f"{self.compression!r}")


def parse_run_info(items: Sequence[str]) -> dict[str, str]:
    """["key=value", ...] -> {key: value}; ValueError naming the bad item."""
    out = {}
    for item in items:
        key, sep, value = str(item).partition("=")
        if not sep or not key.strip():
            raise ValueError(f"run_info items must look like 'key=value', got {item!r}")
        out[key.strip()] = value
    return out


class SequenceGaps:
    """Messages a subscriber never got, from the publishers' sequence numbers (rmw's
    ``publication_sequence_number``: 1, 2, 3 ... per publisher): the recorder's own drops.

    The message info names no publisher, so a gap is counted only while the topic has one
    (``single_publisher()`` is asked when a number does not follow the last one); numbers
    from several publishers interleave and are not judged. Numbers before the first one seen
    were published before the subscription matched: not a drop."""

    def __init__(self):
        self.received: dict[str, int] = {}
        self.dropped: dict[str, int] = {}
        self._last: dict[str, int] = {}

    def seen(self, topic: str, seq: int, single_publisher: Callable[[], bool]) -> int:
        """Record message ``seq`` of ``topic``; the number of messages found missing."""
        self.received[topic] = self.received.get(topic, 0) + 1
        last = self._last.get(topic)
        self._last[topic] = seq
        if last is None or seq <= 0 or seq == last + 1 or seq <= last or \
                not single_publisher():
            return 0
        gap = seq - last - 1
        self.dropped[topic] = self.dropped.get(topic, 0) + gap
        return gap

    def as_metadata(self) -> dict[str, str]:
        """The ``tripod_recorder`` metadata record: received and dropped per topic."""
        return {**{f"received {t}": str(n) for t, n in sorted(self.received.items())},
                **{f"dropped {t}": str(self.dropped.get(t, 0)) for t in sorted(self.received)}}


@dataclass(frozen=True)
class ChannelSpec:
    """What the file needs to know of a topic: its type ``pkg/msg/Name``, the full ros2msg
    definition, the offered QoS as rosbag2 YAML and the type hash ``RIHS01_<sha256>`` (as
    rmw gives it for the type: what rosbag2 writes in ``topic_type_hash``)."""

    topic: str
    schema_name: str
    schema_data: bytes
    offered_qos_yaml: str
    type_hash: str = ""


@dataclass(frozen=True)
class RecordingSummary:
    """What `McapRecordingWriter.close` wrote: path, messages per topic, log-time range (ns)."""

    path: Path
    counts: Mapping[str, int]
    start_ns: int
    end_ns: int

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())


class McapRecordingWriter:
    """Append-only rosbag2-compatible MCAP writer; channels are registered on first use.

    ``channels`` gives every topic that may be written; ``run_info`` ({str: str}) becomes the
    ``tripod_run`` metadata record. ``clock`` (monotonic seconds) drives the flush policy.
    """

    def __init__(self, path: str | Path, channels: Sequence[ChannelSpec], *,
                 run_info: Mapping[str, str] | None = None, flush_period_s: float = 0.5,
                 chunk_size_bytes: int = 256 * 1024, compression: str = "zstd",
                 clock: Callable[[], float] = time.monotonic):
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {sorted(COMPRESSIONS)}, got "
                             f"{compression!r}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._specs = {c.topic: c for c in channels}
        self._clock = clock
        self._flush_period_s = float(flush_period_s)
        self._stream = self.path.open("wb")
        self._writer = Writer(self._stream, chunk_size=int(chunk_size_bytes),
                              compression=COMPRESSIONS[compression], index_types=IndexType.ALL,
                              use_chunking=True, use_statistics=True, use_summary_offsets=True)
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[str, int] = {}
        self._counts: dict[str, int] = {}
        self._start_ns, self._end_ns = None, None
        self._run_info = {str(k): str(v) for k, v in (run_info or {}).items()}
        self._writer.add_metadata(RUN_INFO_METADATA, self._run_info)
        self._last_flush_s = clock()
        self._writer.flush()
        self.closed = False

    def _channel_id(self, topic: str) -> int:
        cid = self._channel_ids.get(topic)
        if cid is not None:
            return cid
        spec = self._specs.get(topic)
        if spec is None:
            raise KeyError(f"topic {topic!r} was not given to the writer; known: "
                           f"{sorted(self._specs)}")
        sid = self._schema_ids.get(spec.schema_name)
        if sid is None:
            sid = self._writer.register_schema(spec.schema_name, SCHEMA_ENCODING,
                                               spec.schema_data)
            self._schema_ids[spec.schema_name] = sid
        cid = self._writer.register_channel(
            topic, MESSAGE_ENCODING, sid,
            {"offered_qos_profiles": spec.offered_qos_yaml, "topic_type_hash": spec.type_hash})
        self._channel_ids[topic] = cid
        self._counts[topic] = 0
        return cid

    def write(self, topic: str, data: bytes, *, log_time_ns: int, publish_time_ns: int,
              sequence: int = 0) -> None:
        """Append one message (CDR ``data``); times are integer ns >= 0."""
        if self.closed:
            raise RuntimeError(f"{self.path}: write after close")
        if log_time_ns < 0 or publish_time_ns < 0:
            raise ValueError(f"times must be >= 0 ns, got log {log_time_ns}, publish "
                             f"{publish_time_ns}")
        cid = self._channel_id(topic)
        self._writer.add_message(cid, log_time=int(log_time_ns), data=bytes(data),
                                 publish_time=int(publish_time_ns), sequence=int(sequence))
        self._counts[topic] += 1
        self._start_ns = log_time_ns if self._start_ns is None else min(self._start_ns,
                                                                         log_time_ns)
        self._end_ns = log_time_ns if self._end_ns is None else max(self._end_ns, log_time_ns)
        self.flush_if_due()

    def add_metadata(self, name: str, values: Mapping[str, str]) -> None:
        """A metadata record (``{str: str}``), written where the file stands."""
        self._writer.add_metadata(name, {str(k): str(v) for k, v in values.items()})

    def flush_if_due(self) -> bool:
        """Close the open chunk and flush the file if ``flush_period_s`` has passed."""
        now = self._clock()
        if self.closed or now - self._last_flush_s < self._flush_period_s:
            return False
        self._writer.flush()
        self._last_flush_s = now
        return True

    def rosbag2_metadata(self) -> dict:
        """rosbag2 BagMetadata (version 9) of what was written so far, as a plain dict."""
        start = self._start_ns or 0
        duration = (self._end_ns - start) if self._end_ns is not None else 0
        total = sum(self._counts.values())
        topics = []
        for topic in self._channel_ids:
            spec = self._specs[topic]
            topics.append({
                "topic_metadata": {
                    "name": topic, "type": spec.schema_name,
                    "serialization_format": MESSAGE_ENCODING,
                    "offered_qos_profiles": yaml.safe_load(spec.offered_qos_yaml) or [],
                    "type_description_hash": spec.type_hash,
                },
                "message_count": self._counts[topic],
            })
        return {
            "version": ROSBAG2_METADATA_VERSION, "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total, "topics_with_message_count": topics,
            "compression_format": "", "compression_mode": "",
            "relative_file_paths": [self.path.name],
            "files": [{"path": self.path.name,
                       "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": total}],
            "custom_data": dict(self._run_info), "ros_distro": ROS_DISTRO,
        }

    def close(self) -> RecordingSummary:
        """Write the rosbag2 metadata record and the summary; idempotent."""
        if not self.closed:
            self._writer.add_metadata(ROSBAG2_METADATA, {
                ROSBAG2_METADATA_KEY: yaml.safe_dump(self.rosbag2_metadata(), sort_keys=False)})
            self._writer.finish()
            self._stream.close()
            self.closed = True
        return RecordingSummary(path=self.path, counts=dict(self._counts),
                                start_ns=self._start_ns or 0, end_ns=self._end_ns or 0)

    def __enter__(self) -> "McapRecordingWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def recover(src: str | Path, dst: str | Path, *, compression: str = "zstd") -> RecordingSummary:
    """Rewrite the readable messages of a (possibly cut-off) recording ``src`` as a complete
    file ``dst`` with the same schemas, channel metadata and run information."""
    rec: Recording = open_recording(src, allow_truncated=True)
    specs = []
    for ch in rec.channels.values():
        schema = rec.schemas[ch.schema_id]
        specs.append(ChannelSpec(topic=ch.topic, schema_name=schema.name,
                                 schema_data=bytes(schema.data),
                                 offered_qos_yaml=ch.metadata.get("offered_qos_profiles", ""),
                                 type_hash=ch.metadata.get("topic_type_hash", "")))
    with McapRecordingWriter(dst, specs, run_info=rec.run_info, compression=compression,
                             flush_period_s=math.inf) as w:
        for m in rec.messages:
            w.write(m.topic, m.data, log_time_ns=m.log_time_ns,
                    publish_time_ns=m.publish_time_ns, sequence=m.sequence)
    return w.close()
