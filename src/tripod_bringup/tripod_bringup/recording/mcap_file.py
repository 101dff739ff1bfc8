"""Reading a tripod recording: one rosbag2-compatible MCAP file (DESIGN.md section 7, issue 6).

Pure (no rclpy): the player and the analysis read files only through `open_recording`, which
checks that the file is an MCAP of the ``ros2`` profile, collects schemas, channels, metadata
records and messages in one sequential pass, and raises `RecordingError` with a sentence a
user can act on for anything else (a foreign file, a truncated one, an unknown encoding).

A recording cut off by SIGKILL has no summary and no footer; ``allow_truncated=True`` returns
every message of the chunks written before the cut (the recorder closes a chunk at least every
``flush_period_s``) and sets ``Recording.truncated``; `recover` rewrites them as a complete file.

Metadata records the recorder writes (the keys are documented in `RUN_INFO_KEYS`):

- ``rosbag2``: key ``serialized_metadata``, the YAML of rosbag2's BagMetadata, version 9, as
  rosbag2_storage_mcap writes it at close (``ros2 bag info`` reads it).
- ``tripod_run``: run information written at start, so it survives a SIGKILL.
- ``tripod_recorder``: the recorder's account, written at close: ``received <topic>`` (taken
  from the middleware), ``dropped <topic>`` (lost: publisher sequence numbers that never
  arrived, and messages received but not written), ``not judged <topic>`` (skipped numbers
  that two publishers could share; absent when none), ``by counters <topic>`` (of dropped:
  the end of a stream that never came, by its publishers' own ``published`` counts on
  /diagnostics), ``silent <topic>`` (no message ever arrived, though its publishers counted
  this many published while it was matched), ``last <topic>`` (the last publisher sequence
  number received, of a topic with one publisher), ``error`` (why the recorder stopped
  receiving or writing, when it did). `RecorderAccount` reads it; a recording without it (cut
  off, or not made by tripod's recorder) has an unknown loss.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator, Mapping

from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from tripod_msgs_py import topics as contract

PROFILE = "ros2"
ROSBAG2_METADATA = "rosbag2"
ROSBAG2_METADATA_KEY = "serialized_metadata"
RUN_INFO_METADATA = "tripod_run"
RECORDER_METADATA = "tripod_recorder"  # the recorder's account: received and lost per topic
MCAP_MAGIC = b"\x89MCAP0\r\n"

# Keys of the ``tripod_run`` metadata record (all values are strings, as MCAP requires).
# The analysis needs controller and estimator; the scenario timing falls back to the defaults
# of tripod_scenario.ScenarioConfig when absent (and says so in metrics.json).
RUN_INFO_KEYS: Mapping[str, str] = {
    "controller": "control law: dhsmc | ismc | id",
    "estimator": "state source of the controller: ukf | off (the controller saw the truth)",
    "seed": "seed of the simulator's noise generator (integer)",
    "scenario": "free-form scenario name, e.g. paper",
    "lock_step": "true | false: the sim waited for each command",
    "shock_start_s": "start of the shock disturbance (sim time, s)",
    "shock_end_s": "end of the shock disturbance (sim time, s)",
    "load_start_s": "start of the constant load disturbance (sim time, s), lasting to the end",
    "square_side_m": "side of the base's square path (m)",
    "terrain_heights_m": "the ground under legs 1-3 (m, space-separated; issue 28), when not 0",
    "slope_deg": "the ground's slope (degrees), when not 0",
    "slope_axis_deg": "the slope's horizontal axis from world x (degrees), when not 0",
    "foot_friction": "the sliding friction of feet 1-3 (space-separated), when not 1",
    "payload_mass_kg": "the payload the gripper takes (kg), when not 0",
    "payload_attach_s": "when the gripper takes it (sim time, s), when not 0",
    "payload_release_s": "when it lets go of it (sim time, s; 0: never), when not 0",
    "started_wall_ns": "wall-clock start of the recording (ns since the epoch), set by the "
                       "recorder",
    "recorder_topics": "space-separated topics the recorder subscribed to, set by the recorder",
    "namespace": "ROS namespace of the recorded run (/ for none), set by the recorder; the "
                 "channels carry the contract's names, without it",
}


class RecordingError(RuntimeError):
    """A file that is not a readable tripod recording; the message says what and why."""


@dataclass(frozen=True)
class RecorderAccount:
    """The ``tripod_recorder`` record of a recording: received and lost messages per topic
    (``lost``: only the topics that lost any), skipped numbers not judged, and the error that
    stopped the recorder ("" for none). ``known`` is False where the file has no such record
    (a recorder killed before its close, or another recorder): then nothing says it is whole."""

    received: Mapping[str, int]
    lost: Mapping[str, int]
    not_judged: Mapping[str, int]
    error: str = ""
    known: bool = True
    silent: Mapping[str, int] = field(default_factory=dict)
    last_sequence: Mapping[str, int] = field(default_factory=dict)
    by_counters: Mapping[str, int] = field(default_factory=dict)  # (of ``lost``)

    @classmethod
    def from_metadata(cls, record: Mapping[str, str] | None) -> "RecorderAccount":
        if record is None:
            return cls({}, {}, {}, known=False)

        def per_topic(prefix: str) -> dict[str, int]:
            return {k[len(prefix):]: int(v) for k, v in record.items() if k.startswith(prefix)}
        return cls(per_topic("received "), {t: n for t, n in per_topic("dropped ").items() if n},
                   per_topic("not judged "), record.get("error", ""),
                   silent=per_topic("silent "), last_sequence=per_topic("last "),
                   by_counters=per_topic("by counters "))

    @property
    def total_lost(self) -> int:
        return sum(self.lost.values())

    @property
    def whole(self) -> bool:
        """The recorder says it lost nothing and kept receiving to the end."""
        return self.known and not self.lost and not self.silent and not self.error

    def unaccounted(self, published: Mapping[str, int]) -> dict[str, int]:
        """{topic: messages its publisher counts (``published``: {topic: n}, one publisher's
        own count, e.g. the simulator's last /diagnostics) after the last one received}: the
        end of a stream that the recorder never saw nor counted (a recorder starved until its
        publishers were gone), beyond what the recorder itself counted so (``by counters``).
        Only topics with one source and a received message."""
        seen = {t: n + self.by_counters.get(t, 0) for t, n in self.last_sequence.items()}
        return {t: n - seen[t] for t, n in published.items() if t in seen and n > seen[t]}

    def summary(self) -> str:
        """One line: "lost none", "lost N (topic n, ...)", or why the loss is unknown."""
        if not self.known:
            return "loss unknown (no tripod_recorder record: the recorder did not close the file)"
        text = "lost none" if not self.lost else (
            f"lost {self.total_lost} of {sum(self.received.values()) + self.total_lost} "
            "messages (" + ", ".join(f"{t} {n}" for t, n in sorted(self.lost.items())) + ")")
        if self.silent:
            text += "; never received: " + ", ".join(
                f"{t} ({n} published while matched)" for t, n in sorted(self.silent.items()))
        if self.not_judged:
            text += "; not judged: " + ", ".join(
                f"{t} {n}" for t, n in sorted(self.not_judged.items()))
        return text + (f"; recorder error: {self.error}" if self.error else "")


def read_recorder_account(path: str | Path) -> RecorderAccount:
    """The `RecorderAccount` of the file at ``path``, from its summary's metadata index (the
    messages are not read); of a file without a summary (cut off), an unknown one."""
    from mcap.reader import make_reader
    path = Path(path)
    try:
        with path.open("rb") as f:
            for m in make_reader(f).iter_metadata():
                if m.name == RECORDER_METADATA:
                    return RecorderAccount.from_metadata(m.metadata)
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except _READ_ERRORS:
        pass
    return RecorderAccount.from_metadata(None)


@dataclass(frozen=True)
class RecordedMessage:
    """One message: topic, its type ``pkg/msg/Name``, log (receive) and publish (stamp) times
    in integer ns, the CDR bytes, and the channel id in the file."""

    topic: str
    schema_name: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    channel_id: int
    sequence: int = 0


@dataclass(frozen=True)
class Recording:
    """Everything of one file: schemas and channels by id, metadata records by name (the last
    one of each name wins), messages sorted by log time, and whether the file was cut off."""

    path: Path
    schemas: Mapping[int, Schema]
    channels: Mapping[int, Channel]
    metadata: Mapping[str, Mapping[str, str]]
    messages: tuple[RecordedMessage, ...]
    truncated: bool
    truncation_reason: str = ""
    library: str = ""

    @property
    def run_info(self) -> dict[str, str]:
        """The ``tripod_run`` record ({} if the recorder was not given any)."""
        return dict(self.metadata.get(RUN_INFO_METADATA, {}))

    @property
    def recorder_account(self) -> RecorderAccount:
        """The recorder's own account of what it lost (``tripod_recorder`` record)."""
        return RecorderAccount.from_metadata(self.metadata.get(RECORDER_METADATA))

    @property
    def topics(self) -> dict[str, str]:
        """{topic: ``pkg/msg/Name``} of every channel."""
        return {c.topic: self.schemas[c.schema_id].name for c in self.channels.values()}

    def contract_topics(self) -> dict[str, str]:
        """{recorded topic: contract topic} of every channel of the contract (issue 18): the
        run's namespace stripped where the channel names carry it (a rosbag2 recording of a run
        under /run1 has /run1/joint_states; tripod's recorder writes /joint_states already).
        RecordingError when the names carry more than one namespace (more than one run)."""
        split = {t: contract.split_namespace(t) for t in self.topics}
        split = {t: s for t, s in split.items() if s is not None}
        spaces = sorted({ns for ns, _ in split.values()})
        if len(spaces) > 1:
            raise RecordingError(f"{self.path}: the contract's topics appear under several "
                                 f"namespaces {spaces}; a recording must hold one run")
        return {t: name for t, (_, name) in split.items()}

    @property
    def namespace(self) -> str:
        """ROS namespace of the recorded run: the ``tripod_run`` record's, else the one the
        channel names carry (`contract_topics`), else the root "/"."""
        if self.run_info.get("namespace"):
            return self.run_info["namespace"]
        carried = {contract.split_namespace(t)[0] for t in self.contract_topics()}
        return carried.pop() if carried else "/"

    def counts(self) -> dict[str, int]:
        """Messages per topic."""
        out = {t: 0 for t in self.topics}
        for m in self.messages:
            out[m.topic] += 1
        return out

    def select(self, topics: Iterable[str] | None = None) -> Iterator[RecordedMessage]:
        """Messages of ``topics`` (None: all) in log-time order."""
        wanted = None if topics is None else set(topics)
        return (m for m in self.messages if wanted is None or m.topic in wanted)


_READ_ERRORS = (McapError, struct.error, EOFError, ValueError, IndexError, UnicodeDecodeError)


def open_recording(path: str | Path, *, allow_truncated: bool = False) -> Recording:
    """Read ``path`` completely -> Recording.

    Raises RecordingError if the file does not exist, is not MCAP, is not of the ``ros2``
    profile, uses a schema or message encoding other than ros2msg/cdr, or (unless
    ``allow_truncated``) ends before its footer.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    with path.open("rb") as f:
        head = f.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            raise RecordingError(f"{path}: not an MCAP file (it does not start with the MCAP "
                                 f"magic bytes); expected a recording made by tripod-record")
        f.seek(0)
        return _read(path, f, allow_truncated)


def _read(path: Path, f, allow_truncated: bool) -> Recording:
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    metadata: dict[str, dict[str, str]] = {}
    messages: list[RecordedMessage] = []
    library, footer, reason = "", False, ""
    try:
        for record in StreamReader(f, validate_crcs=True).records:
            if isinstance(record, Header):
                if record.profile != PROFILE:
                    raise RecordingError(
                        f"{path}: MCAP profile is {record.profile!r}, not {PROFILE!r}: this is "
                        f"not a ROS 2 recording")
                library = record.library
            elif isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = _checked_channel(path, record, schemas)
            elif isinstance(record, Message):
                ch = channels.get(record.channel_id)
                if ch is None:
                    raise RecordingError(f"{path}: a message on unknown channel "
                                         f"{record.channel_id}; the file is corrupt")
                messages.append(RecordedMessage(
                    topic=ch.topic, schema_name=schemas[ch.schema_id].name,
                    log_time_ns=record.log_time, publish_time_ns=record.publish_time,
                    data=bytes(record.data), channel_id=record.channel_id,
                    sequence=record.sequence))
            elif isinstance(record, Metadata):
                metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Footer):
                footer = True
    except RecordingError:
        raise
    except _READ_ERRORS as exc:
        reason = f"a record is cut off ({type(exc).__name__}{f': {exc}' if str(exc) else ''})"
    if not footer:
        reason = reason or "the file ends before its footer"
        if not allow_truncated:
            raise RecordingError(
                f"{path}: the recording is truncated ({reason}); it was probably cut off "
                f"(SIGKILL, full disk). `tripod-record --recover {path} FIXED.mcap` rewrites "
                f"the {len(messages)} messages that could be read as a complete file")
    messages.sort(key=lambda m: m.log_time_ns)  # stable: file order within equal times
    return Recording(path=path, schemas=schemas, channels=channels, metadata=metadata,
                     messages=tuple(messages), truncated=not footer, truncation_reason=reason,
                     library=library)


def _checked_channel(path: Path, ch: Channel, schemas: Mapping[int, Schema]) -> Channel:
    schema = schemas.get(ch.schema_id)
    if schema is None:
        raise RecordingError(f"{path}: channel {ch.topic!r} refers to schema {ch.schema_id}, "
                             f"which the file does not define")
    if ch.message_encoding != "cdr" or schema.encoding != "ros2msg":
        raise RecordingError(
            f"{path}: channel {ch.topic!r} has message encoding {ch.message_encoding!r} and "
            f"schema encoding {schema.encoding!r}; a ROS 2 recording uses 'cdr' and 'ros2msg'")
    return ch

