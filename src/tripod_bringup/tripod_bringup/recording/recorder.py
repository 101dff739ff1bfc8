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

The recorder is a sink (issue 24): its node only takes the bytes from the middleware and hands
them to a `RecordingSink`, whose thread does everything else (the stamp, the loss accounting,
the MCAP writing: chunking, compression, indexes). `SequenceGaps` counts what never arrived
from the publishers' sequence numbers; what arrived but could not be written (the sink's
queue full) is counted with it: the ``tripod_recorder`` record says, per topic, what was
received and what was lost.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import math
import os
import struct
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Callable, Mapping, Sequence

import yaml
from mcap.writer import CompressionType, IndexType, Writer

from tripod_bringup.recording.mcap_file import (
    PROFILE,
    ROSBAG2_METADATA,
    ROSBAG2_METADATA_KEY,
    RUN_INFO_METADATA,
    Recording,
    open_recording,
)
from tripod_msgs_py.mcap_schema import MESSAGE_ENCODING, SCHEMA_ENCODING
from tripod_msgs_py.topics import ALL_TOPICS, GROUND_TRUTH_STATE

ROSBAG2_METADATA_VERSION = 9  # Jazzy
ROS_DISTRO = "jazzy"
LIBRARY = "tripod_bringup.recording.recorder (python mcap)"
CHUNK_SIZE_BYTES = 4 * 1024 * 1024  # (RecorderConfig.chunk_size_bytes says why)
SOURCE_HEAD_BYTES = 256  # of a message the sink could not keep: enough for `publisher_source`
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
    # a chunk's upper size; at 1x the flush period closes chunks first (the loop writes ~3 MB/s
    # uncompressed). The MCAP writer keeps each chunk's index in memory until the file ends
    # (~1.1 kB a chunk): 256 kB chunks grew a 10-minute 1x recording's writer by 8.2 MB,
    # 4 MB ones by 0.9 MB (issue 25: memory flat; bench/recording_memory.py)
    chunk_size_bytes: int = CHUNK_SIZE_BYTES
    compression: str = "zstd"         # none | zstd | lz4 (chunk compression)
    # the recorder's reader queue per topic (KEEP_LAST): what the middleware holds for it
    # while its receive thread waits for the CPU (1000: 2 s at 500 Hz)
    queue_depth: int = 1000
    # bytes received but not yet written that the sink may hold (a writer that fell behind,
    # e.g. at low priority on a loaded core); past it a message is counted lost, not queued
    max_queued_mb: float = 512.0
    # a receive thread that did not run this long and took nothing more of a topic after it
    # may have missed that topic's last messages uncounted (a recorder starved until the end
    # of a run): said in the tripod_recorder record (its ``error``)
    stall_s: float = 1.0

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
        if self.queue_depth < 1:
            raise ValueError(f"queue_depth must be >= 1 message, got {self.queue_depth}")
        if not (math.isfinite(self.stall_s) and self.stall_s >= 0):
            raise ValueError(f"stall_s must be a finite number >= 0, got {self.stall_s!r}")
        if not (math.isfinite(self.max_queued_mb) and self.max_queued_mb > 0):
            raise ValueError(f"max_queued_mb must be a finite number > 0, got "
                             f"{self.max_queued_mb!r}")


def parse_run_info(items: Sequence[str]) -> dict[str, str]:
    """["key=value", ...] -> {key: value}; ValueError naming the bad item."""
    out = {}
    for item in items:
        key, sep, value = str(item).partition("=")
        if not sep or not key.strip():
            raise ValueError(f"run_info items must look like 'key=value', got {item!r}")
        out[key.strip()] = value
    return out


def _cdr_string(data: bytes, pos: int, order: str) -> tuple[str, int]:
    """The CDR string at ``pos`` (aligned to 4 from the body, which starts at byte 4) and the
    position after it."""
    pos = 4 + ((pos - 4 + 3) & ~3)
    (n,) = struct.unpack_from(order + "I", data, pos)
    if n < 1 or pos + 4 + n > len(data):
        raise ValueError(f"a CDR string of {n} bytes at {pos} does not fit {len(data)} bytes")
    return data[pos + 4:pos + 3 + n].decode("utf-8", "replace"), pos + 4 + n


def _markers_source(data: bytes, order: str) -> str:
    # MarkerArray: its length at 4, markers[0] = Header (stamp at 8, frame_id at 16), then ns
    if not struct.unpack_from(order + "I", data, 4)[0]:
        return ""
    _, pos = _cdr_string(data, 16, order)
    return _cdr_string(data, pos, order)[0].split("/", 1)[0]


def _diagnostics_source(data: bytes, order: str) -> str:
    # DiagnosticArray: Header (stamp at 4, frame_id at 12), status length, status[0].level
    # (one byte), then status[0].name
    _, pos = _cdr_string(data, 12, order)
    pos = 4 + ((pos - 4 + 3) & ~3)
    if not struct.unpack_from(order + "I", data, pos)[0]:
        return ""
    return _cdr_string(data, pos + 5, order)[0]


def diagnostics_published(data: bytes) -> dict[str, dict[str, int]]:
    """{status name: {topic: n}} of the ``published <topic>`` counters of a DiagnosticArray
    (CDR), each node's count of the messages it published
    (tripod_runtime.counters.PublishCounts); {} for bytes that do not parse."""
    if len(data) < 8 or data[0] != 0 or data[1] not in (0, 1):
        return {}
    order = "<" if data[1] == 1 else ">"
    out: dict[str, dict[str, int]] = {}
    try:
        _, pos = _cdr_string(data, 12, order)  # header.frame_id
        pos = 4 + ((pos - 4 + 3) & ~3)
        (n_status,) = struct.unpack_from(order + "I", data, pos)
        pos += 4
        for _ in range(n_status):
            name, pos = _cdr_string(data, pos + 1, order)  # after the level byte
            _, pos = _cdr_string(data, pos, order)  # message
            _, pos = _cdr_string(data, pos, order)  # hardware_id
            pos = 4 + ((pos - 4 + 3) & ~3)
            (n_values,) = struct.unpack_from(order + "I", data, pos)
            pos += 4
            counts = out.setdefault(name, {})
            for _ in range(n_values):
                key, pos = _cdr_string(data, pos, order)
                value, pos = _cdr_string(data, pos, order)
                if key.startswith("published ") and value.isdigit():
                    counts[key[len("published "):]] = int(value)
    except (ValueError, struct.error):
        return {}
    return out


# The contract's topics with several publishers (DESIGN.md section 6), and how to tell them
# apart from the bytes: the message info names no publisher, but each publisher numbers its
# own messages 1, 2, 3 ...
_SOURCE_READERS = {"visualization_msgs/msg/MarkerArray": _markers_source,
                   "diagnostic_msgs/msg/DiagnosticArray": _diagnostics_source}


def publisher_source(schema_name: str, data: bytes) -> str:
    """Which publisher sent a message of a type several nodes publish: a MarkerArray's first
    marker namespace up to its first '/' ("truth", "estimate"), a DiagnosticArray's first
    status name (the node's); "" for every other type and for bytes that do not parse (the
    gaps of such a message are then judged with the topic's other unnamed ones)."""
    read = _SOURCE_READERS.get(schema_name)
    if read is None or len(data) < 8 or data[0] != 0 or data[1] not in (0, 1):
        return ""
    try:
        return read(data, "<" if data[1] == 1 else ">")
    except (ValueError, struct.error):
        return ""


class SequenceGaps:
    """Messages a subscriber never got, from the publishers' sequence numbers (rmw's
    ``publication_sequence_number``: 1, 2, 3 ... per publisher): the recorder's own drops.

    The message info names no publisher: a topic's numbers are followed per ``source`` (what
    `publisher_source` reads from the bytes; "" where nothing tells the publishers apart), and
    a gap is counted as lost only where no two publishers can share a source, i.e. while the
    topic has at most as many publishers (``publishers()``, asked when a number skips) as
    sources were seen on it; else its skipped numbers are counted as not judged. A number at
    or below the last one starts the count anew (a publisher that restarted); numbers before
    the first one seen were published before the subscription matched: not a drop.
    `lost` counts a message that was received but not written (`RecordingSink`).

    The end of a stream has no later number to show a gap: the publishers' own counts
    (``published <topic>`` on /diagnostics, `published`) close it at `settle`. Where a topic's
    publishers (as many as its sources) say they published more than the last numbers
    received, the difference is lost too (``by counters``); where none of a topic's messages
    ever arrived though its publishers counted some published while it was matched, the
    topic is ``silent`` (how many: the counts' rise since the first one seen matched)."""

    def __init__(self):
        self.received: dict[str, int] = {}
        self.dropped: dict[str, int] = {}
        self.not_judged: dict[str, int] = {}
        self.by_counters: dict[str, int] = {}
        self.silent: dict[str, int] = {}
        self._last: dict[tuple[str, str], int] = {}
        self._sources: dict[str, set[str]] = {}
        self._counts: dict[str, dict[str, list[int]]] = {}  # topic -> status -> [first, last]
        self._settled = False

    def published(self, status: str, topic: str, count: int, matched: bool) -> None:
        """Node ``status`` says it published ``count`` messages of ``topic`` so far;
        ``matched``: the recorder's subscription to it has a publisher now."""
        per_status = self._counts.setdefault(topic, {})
        entry = per_status.get(status)
        if entry is None or count < entry[1]:  # (a restarted node counts anew)
            if matched:
                per_status[status] = [count, count]
            return
        entry[1] = count

    def settle(self) -> None:
        """Close every stream with its publishers' last counts (class docstring); once."""
        if self._settled:
            return
        self._settled = True
        for topic, per_status in self._counts.items():
            tracks = [seq for (t, _), seq in self._last.items() if t == topic]
            if not tracks:
                rise = sum(last - first for first, last in per_status.values())
                if rise > 0:
                    self.silent[topic] = rise
            elif len(tracks) == len(per_status):
                tail = sum(last for _, last in per_status.values()) - sum(tracks)
                if tail > 0:
                    self.by_counters[topic] = tail
                    self.dropped[topic] = self.dropped.get(topic, 0) + tail

    def seen(self, topic: str, seq: int, publishers: Callable[[], int],
             source: str = "") -> int:
        """Record message ``seq`` of ``topic`` from ``source``; the number found missing."""
        self.received[topic] = self.received.get(topic, 0) + 1
        return self._follow(topic, seq, publishers, source)

    def lost(self, topic: str, seq: int, publishers: Callable[[], int],
             source: str = "") -> None:
        """Message ``seq`` of ``topic`` was received but will not be in the file."""
        self.received[topic] = self.received.get(topic, 0) + 1
        self._follow(topic, seq, publishers, source)
        self.dropped[topic] = self.dropped.get(topic, 0) + 1

    def _follow(self, topic: str, seq: int, publishers: Callable[[], int], source: str) -> int:
        self.dropped.setdefault(topic, 0)
        sources = self._sources.setdefault(topic, set())
        sources.add(source)
        track = (topic, source)
        last = self._last.get(track)
        self._last[track] = seq
        if last is None or seq <= 0 or seq <= last + 1:
            return 0
        gap = seq - last - 1
        if publishers() > len(sources):
            self.not_judged[topic] = self.not_judged.get(topic, 0) + gap
            return 0
        self.dropped[topic] += gap
        return gap

    def as_metadata(self) -> dict[str, str]:
        """The ``tripod_recorder`` metadata record: received and dropped per topic, and where
        there were any the skipped numbers not judged, the losses found by the publishers'
        counts (included in dropped), the silent topics (`settle` first) and the last number
        received of each topic with one source."""
        def each(prefix, counts):
            return {f"{prefix} {t}": str(n) for t, n in sorted(counts.items()) if n}
        topics_seen = sorted(set(self.received) | set(self.dropped))
        return {**{f"received {t}": str(self.received.get(t, 0)) for t in topics_seen},
                **{f"dropped {t}": str(self.dropped.get(t, 0)) for t in topics_seen},
                **each("not judged", self.not_judged), **each("by counters", self.by_counters),
                **each("silent", self.silent), **each("last", self.last_numbers())}

    def last_numbers(self) -> dict[str, int]:
        """{topic: the last sequence number received} of the topics with one source (what a
        publisher's own count is compared with, `recording.RecorderAccount.unaccounted`)."""
        return {t: seq for (t, source), seq in self._last.items()
                if self._sources.get(t) == {source}}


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


def channel_specs(recorded: Sequence[str], type_hash: Callable[[str], str]) -> list[ChannelSpec]:
    """The MCAP channels of the topics ``recorded``, in that order: each one's ros2msg
    schema, the QoS the contract offers (rosbag2's ``offered_qos_profiles``) and its type
    hash ``type_hash(topic)`` (RIHS01_<sha256>, "" unknown)."""
    from tripod_msgs_py.mcap_schema import ros2msg_schema
    from tripod_msgs_py.qos import topic_offered_qos_yaml
    from tripod_msgs_py.topics import topic_type
    specs = []
    for topic in recorded:
        schema = ros2msg_schema(topic_type(topic))
        specs.append(ChannelSpec(topic=topic, schema_name=schema.name, schema_data=schema.data,
                                 offered_qos_yaml=topic_offered_qos_yaml(topic),
                                 type_hash=type_hash(topic)))
    return specs


def run_record(cfg: RecorderConfig, namespace: str, *, started_wall_ns: int) -> dict[str, str]:
    """The ``tripod_run`` record: the run's inputs (``run_info``), when and what the
    recorder recorded, and the namespace it recorded from (issue 18)."""
    return {**parse_run_info(cfg.run_info), "started_wall_ns": str(started_wall_ns),
            "recorder_topics": " ".join(cfg.topics), "namespace": namespace}


def truth_gated(cfg: RecorderConfig) -> bool:
    """Whether the truth waits for the `TruthGate` (recorded, with topics to match first)."""
    return GROUND_TRUTH_STATE in cfg.topics and bool(cfg.matched_first)


def subscribed_first(cfg: RecorderConfig) -> list[str]:
    """The topics the recorder subscribes to at once, in the order recorded: all, the truth
    excepted while it is gated (`TruthGate`)."""
    gated = truth_gated(cfg)
    return [t for t in cfg.topics if not (gated and t == GROUND_TRUTH_STATE)]


def same_type_first(topic: str, recorded: Sequence[str]) -> list[str]:
    """``topic``, then every recorded topic of its type: where the recorder's own
    subscriptions tell the type hash of ``topic`` (the gated truth has none yet)."""
    from tripod_msgs_py.topics import topic_type
    kind = topic_type(topic)
    return [topic] + [t for t in recorded if topic_type(t) is kind]


def open_sink(cfg: RecorderConfig, specs: Sequence[ChannelSpec], *, namespace: str,
              started_wall_ns: int, publishers: Callable[[str], int],
              on_gap: Callable[[str, int], None], on_reject: Callable[[str, Exception], None],
              on_error: Callable[[Exception], None], poll_s: float,
              writer_priority: int) -> RecordingSink:
    """The recording of ``cfg`` (its file, chunks, compression and flush period) with the
    channels ``specs``, its ``tripod_run`` record (`run_record`), behind its writer thread
    (`RecordingSink`, holding at most ``max_queued_mb``; the other arguments are its)."""
    from tripod_msgs_py.cdr import SEQUENCE_STAMPED_TYPES
    from tripod_msgs_py.topics import DIAGNOSTICS
    writer = McapRecordingWriter(
        cfg.output, specs, run_info=run_record(cfg, namespace, started_wall_ns=started_wall_ns),
        flush_period_s=cfg.flush_period_s, chunk_size_bytes=cfg.chunk_size_bytes,
        compression=cfg.compression)
    return RecordingSink(
        writer, schema_names={c.topic: c.schema_name for c in specs},
        in_sequence={c.topic: c.schema_name in SEQUENCE_STAMPED_TYPES for c in specs},
        publishers=publishers, max_queued_bytes=int(cfg.max_queued_mb * 1024 * 1024),
        on_gap=on_gap, on_reject=on_reject, on_error=on_error, poll_s=poll_s,
        diagnostics_topic=DIAGNOSTICS, writer_priority=writer_priority)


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
                 chunk_size_bytes: int = CHUNK_SIZE_BYTES, compression: str = "zstd",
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


def _malloc_trim() -> Callable[[int], int] | None:
    """glibc's malloc_trim, None where the C library has none (musl, macOS)."""
    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").malloc_trim
    except (OSError, AttributeError, TypeError):
        return None


MALLOC_TRIM = _malloc_trim()


def release_free_heap() -> None:
    """Give the heap's free pages back to the system (glibc ``malloc_trim(0)``; nothing where
    the C library has no such call). Why: a backlog of the writer on a loaded machine (a
    second of messages queued) grows the heap, and glibc keeps what it freed; called after a
    flush with nothing queued, it keeps the recorder's resident memory at what it holds
    (issue 25: memory flat in a 10-minute soak). A few hundred microseconds, twice a second
    at most."""
    if MALLOC_TRIM is not None:
        MALLOC_TRIM(0)


def name_os_thread(name: str) -> None:
    """Give the calling thread ``name`` (at most 15 bytes) where the kernel shows it (top -H,
    /proc/PID/task/TID/comm); nothing where that is not Linux."""
    if sys.platform.startswith("linux"):
        import ctypes
        try:
            ctypes.CDLL(None).prctl(15, name.encode()[:15], 0, 0, 0)  # PR_SET_NAME
        except (OSError, AttributeError):
            pass


class RecordingSink:
    """The recorder's writer thread (issue 24): what the receive path hands over (`put`:
    one append) is written by this thread, off that path: the leading stamp, the publisher's
    source and sequence number (`SequenceGaps`), the MCAP message, the chunks and their
    compression and the flush policy (`McapRecordingWriter.flush_if_due`).

    ``in_sequence``: {topic: its stamp is the first sequence element's}; ``schema_names``:
    {topic: pkg/msg/Name}; ``publishers(topic)``: how many publishers the topic has now (asked
    when a sequence number skips). ``max_queued_bytes``: bytes handed over and not yet
    written that the sink holds; a message past it is counted lost (`SequenceGaps.lost`), so
    a writer that cannot keep up loses counted messages, never memory without bound.
    ``diagnostics_topic``: where the publishers' ``published <topic>`` counts come (read from
    the bytes, `diagnostics_published`, for `SequenceGaps.published`).
    ``on_gap(topic, lost so far)``, ``on_reject(topic, exc)`` (a message without a readable
    stamp: written with its receive time) and ``on_error(exc)`` (a write that failed: every
    later message is counted lost) run on the writer thread. ``poll_s``: the thread writes
    what was handed over (and keeps the flush policy) this often, or at a `wake`.

    The thread puts itself at SCHED_FIFO ``writer_priority`` (0: normal scheduling) whenever
    it finds itself elsewhere (the node process's priority,
    `tripod_runtime.realtime.realtime_scheduling`, reaches every thread): its work is the bulk
    of the recorder's CPU and can wait, while the receive path and the middleware's threads
    must run as soon as a message is there; above every normal process, it is not preempted
    by them while it holds the interpreter lock.

    `hold_writing` is a test hook: a writer that cannot keep up."""

    def __init__(self, writer: McapRecordingWriter, *, schema_names: Mapping[str, str],
                 in_sequence: Mapping[str, bool], publishers: Callable[[str], int],
                 max_queued_bytes: int, on_gap: Callable[[str, int], None] = lambda t, n: None,
                 on_reject: Callable[[str, Exception], None] = lambda t, e: None,
                 on_error: Callable[[Exception], None] = lambda e: None, poll_s: float = 0.1,
                 diagnostics_topic: str = "/diagnostics", writer_priority: int = 0):
        from tripod_msgs_py.cdr import cdr_leading_stamp_ns
        self.writer = writer
        self.gaps = SequenceGaps()
        self.error: Exception | None = None
        self._writing = threading.Event()  # cleared: hold (`hold_writing`)
        self._writing.set()
        self._write_held = threading.Event()
        self._stamp_ns = cdr_leading_stamp_ns
        self._schema_names = dict(schema_names)
        self._in_sequence = dict(in_sequence)
        self._publishers = publishers
        self._max_queued = int(max_queued_bytes)
        self._on_gap, self._on_reject, self._on_error = on_gap, on_reject, on_error
        self._poll_s = float(poll_s)
        self._diagnostics = diagnostics_topic
        self._priority = int(writer_priority)
        self._queue: deque = deque()
        self._wake = threading.Event()
        self._bytes_in = 0   # written by the receive path only
        self._bytes_out = 0  # written by this thread only
        self._closing = False
        self._thread = threading.Thread(target=self._run, name="recorder-writer", daemon=True)
        self._thread.start()

    def put(self, topic: str, data: bytes, info: Mapping) -> None:
        """Hand over one message as the middleware gave it (CDR bytes, rclpy's message info
        with ``received_timestamp`` and ``publication_sequence_number``); the receive path's
        only work per message. Call `wake` after a batch."""
        n = len(data)
        if self._bytes_in + n - self._bytes_out > self._max_queued:
            # counted lost by the writer thread; the head still tells the publisher apart
            self._queue.append((topic, data[:SOURCE_HEAD_BYTES], info, False))
            return
        self._bytes_in += n
        self._queue.append((topic, data, info, True))

    def wake(self) -> None:
        self._wake.set()

    @property
    def queued(self) -> int:
        """Messages handed over and not yet written."""
        return len(self._queue)

    def _run(self) -> None:
        name_os_thread("rec.writer")
        while True:
            self._wake.wait(self._poll_s)
            self._wake.clear()
            self._leave_realtime()
            if not self._writing.is_set():
                self._write_held.set()
                self._writing.wait()
                self._write_held.clear()
            queue, write = self._queue, self._write
            while queue:
                item = queue.popleft()
                try:
                    write(*item)
                except Exception as exc:  # noqa: BLE001 (never a silent end of the thread)
                    self._failed(exc)
                    self.gaps.lost(item[0], 0, lambda: 0)
            if self.error is None:
                try:
                    if self.writer.flush_if_due() and not queue:
                        release_free_heap()
                except Exception as exc:  # noqa: BLE001 (a full disk: said, counted)
                    self._failed(exc)
            if self._closing and not queue:
                return

    def _write(self, topic: str, data: bytes, info: Mapping, kept: bool) -> None:
        received_ns = int(info.get("received_timestamp") or 0) or time.time_ns()
        seq = int(info.get("publication_sequence_number") or 0)
        publishers = partial(self._publishers, topic)
        source = publisher_source(self._schema_names.get(topic, ""), data)
        if kept:
            self._bytes_out += len(data)  # (it leaves the queue)
        if not kept or self.error is not None:
            self.gaps.lost(topic, seq, publishers, source)
            self._on_gap(topic, self.gaps.dropped[topic])
            return
        if self.gaps.seen(topic, seq, publishers, source):
            self._on_gap(topic, self.gaps.dropped[topic])
        if topic == self._diagnostics:
            for status, counts in diagnostics_published(data).items():
                for name, n in counts.items():
                    self.gaps.published(status, name, n, self._publishers(name) > 0)
        try:
            stamp_ns = self._stamp_ns(data, in_sequence=self._in_sequence.get(topic, False))
        except ValueError as exc:  # recorded anyway, stamped with its receive time
            self._on_reject(topic, exc)
            stamp_ns = received_ns
        try:
            self.writer.write(topic, data, log_time_ns=received_ns, publish_time_ns=stamp_ns,
                              sequence=seq & 0xFFFFFFFF)
        except Exception as exc:  # noqa: BLE001
            self._failed(exc)
            self.gaps.dropped[topic] += 1  # (received, seen: not in the file)

    def hold_writing(self, timeout_s: float = 10.0) -> bool:
        """Test hook: the thread writes nothing until `release_writing`; True once it holds
        (everything handed over before the call may still be written)."""
        self._writing.clear()
        self._wake.set()
        return self._write_held.wait(timeout_s)

    def release_writing(self) -> None:
        self._writing.set()

    def _failed(self, exc: Exception) -> None:
        if self.error is None:
            self.error = exc
            self._on_error(exc)

    def _leave_realtime(self) -> None:
        if not hasattr(os, "sched_getscheduler"):
            return
        policy = os.SCHED_FIFO if self._priority else os.SCHED_OTHER
        try:
            if os.sched_getscheduler(0) != policy or \
                    os.sched_getparam(0).sched_priority != self._priority:
                os.sched_setscheduler(0, policy, os.sched_param(self._priority))
        except OSError:
            self._priority = 0

    def close(self, metadata_name: str, error: str = "") -> RecordingSummary:
        """Write what is queued, then ``metadata_name`` (the `SequenceGaps` record, with
        ``error``: why the receive path stopped, or the failed write), the rosbag2 record and
        the summary; the thread ends. Idempotent."""
        if not self.writer.closed:
            self._closing = True
            self._writing.set()
            self._wake.set()
            self._thread.join()
            self.gaps.settle()
            errors = [e for e in (error, self.error and f"{type(self.error).__name__}: "
                                  f"{self.error}") if e]
            self.writer.add_metadata(metadata_name, {
                **self.gaps.as_metadata(), **({"error": "; ".join(errors)} if errors else {})})
        return self.writer.close()


def stop_summary(summary: RecordingSummary, gaps: SequenceGaps) -> str:
    """What the recorder says when it stops: how many messages it wrote where, what it lost
    per topic, what its publishers counted that never came."""
    lost = {t: n for t, n in gaps.dropped.items() if n}
    return f"wrote {summary.message_count} messages to {summary.path}" + (
        f"; lost {sum(lost.values())} ({lost})" if lost else "; lost none") + (
        f"; never received {gaps.silent} (published after the match, by their "
        "publishers' counts)" if gaps.silent else "")


def finish_recording(sink: RecordingSink, stalls: ReceiveStalls,
                     receive_error: Exception | None) -> tuple[str, str]:
    """Close the recording of ``sink`` once its receive path stopped (on ``receive_error``,
    None: it was stopped): the ``tripod_recorder`` record says why it stopped and the
    receive thread's stalls (`ReceiveStalls.summary`) as its ``error``. Returns (the stalls'
    sentence, "" none: an error to log; the `stop_summary`)."""
    from tripod_bringup.recording.mcap_file import RECORDER_METADATA
    error = receive_error and f"receiving stopped: {type(receive_error).__name__}: " \
        f"{receive_error}"
    starved = stalls.summary()
    summary = sink.close(RECORDER_METADATA, "; ".join(e for e in (error, starved) if e))
    return starved, stop_summary(summary, sink.gaps)


class TruthGate:
    """The recorder's start gate (issue 24): the truth, on whose subscription the simulator
    starts its run (its start hold), is subscribed once every ``matched_first`` topic has a
    publisher, or once ``wait_s`` passed since ``now_s`` (recording without the rest)."""

    def __init__(self, matched_first: Sequence[str], wait_s: float, *, now_s: float):
        self.matched_first, self.deadline_s = tuple(matched_first), now_s + wait_s
        self.wait_s = wait_s

    @classmethod
    def for_config(cls, cfg: RecorderConfig, *, now_s: float) -> TruthGate | None:
        """The gate of ``cfg`` from ``now_s`` on; None when the truth is not gated."""
        if not truth_gated(cfg):
            return None
        return cls(cfg.matched_first, cfg.matched_first_s, now_s=now_s)

    def missed(self, waiting: Sequence[str]) -> str:
        """The warning when the wait ended with ``waiting`` still without a publisher."""
        from tripod_msgs_py.topics import node_topic
        return (f"no publisher matched on {[node_topic(t) for t in waiting]} within "
                f"{self.wait_s:g} s: recording without it")

    def check(self, now_s: float, publishers: Callable[[str], int]) -> list[str] | None:
        """None: wait on; else open now, with the topics still without a publisher (``[]``:
        every one matched; otherwise the wait is over, to be said)."""
        waiting = [t for t in self.matched_first if publishers(t) < 1]
        if waiting and now_s < self.deadline_s:
            return None
        return waiting


def recover_command(cut: str, fixed: str) -> int:
    """``tripod-record --recover CUT FIXED``: the exit code; what it recovered on stdout, or
    why not on stderr."""
    from tripod_bringup.recording.mcap_file import RecordingError
    try:
        s = recover(cut, fixed)
    except RecordingError as exc:
        print(f"tripod-record: {exc}", file=sys.stderr)
        return 1
    print(f"recovered {s.message_count} messages into {s.path}")
    return 0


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


class ReceiveStalls:
    """The receive thread's stalls (recorder_node, ``stall_s``), pure: a turn of its loop
    more than ``stall_s`` after the one before is a stall, and the topics that were coming
    then (fed within max(stall_s, 1 s) before it) and took nothing more since are what the
    ``tripod_recorder`` record says may be missing, uncounted: a recorder starved until its
    publishers stopped cannot count what it never saw."""

    def __init__(self, stall_s: float, *, now_s: float):
        self.stall_s = stall_s
        self._last_turn_s = now_s
        self._fed: dict[str, float] = {}    # topic -> the turn it last took a message of it
        self.stalled: dict[str, float] = {}  # topic -> the stall after which nothing came

    def turn(self, now_s: float) -> None:
        """A turn of the receive loop at ``now_s`` (the caller's steady clock)."""
        last = self._last_turn_s
        if now_s - last > self.stall_s:
            recent = last - max(self.stall_s, 1.0)
            self.stalled.update({t: now_s - last for t, at in self._fed.items() if at >= recent})
        self._last_turn_s = now_s

    def fed(self, topic: str, turn_s: float) -> None:
        """Messages of ``topic`` were taken in the turn at ``turn_s``."""
        self._fed[topic] = turn_s
        if self.stalled:
            self.stalled.pop(topic, None)

    def summary(self) -> str:
        """The record's sentence, "" when no topic stayed stalled."""
        if not self.stalled:
            return ""
        return (f"the recorder could not run for {max(self.stalled.values()):.1f} s and "
                f"received nothing more of {' '.join(sorted(self.stalled))}: what was "
                "published meanwhile may be missing, uncounted")


class DrainWait:
    """When a stopped recorder has taken what was queued for it: nothing received for
    ``quiet_s``, or a message the middleware received after the stop was taken (a run that
    goes on does not hold the recorder). Pure: the times come from the caller."""

    def __init__(self, quiet_s: float, *, now_s: float):
        self.quiet_s = quiet_s
        self.last_received_s = now_s  # steady clock
        self.stop_ns: int | None = None  # system time of the stop (the middleware's clock)
        self.after_stop = False

    def received(self, now_s: float, received_ns: int) -> None:
        """A batch was taken at ``now_s``; ``received_ns`` the middleware's receive time of
        its last message."""
        self.last_received_s = now_s
        if self.stop_ns is not None and received_ns > self.stop_ns:
            self.after_stop = True

    def drained(self, now_s: float, now_ns: int) -> bool:
        """Asked after a stop (the first call marks it at ``now_ns``)."""
        if self.stop_ns is None:
            self.stop_ns = now_ns
        return self.after_stop or now_s - self.last_received_s >= self.quiet_s
