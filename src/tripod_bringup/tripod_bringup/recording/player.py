"""Replaying a recording in recorded time (DESIGN.md section 7, issue 6).

Pure (no rclpy): `playback` picks and renames the messages of a `Recording`, `play` sends
them through any ``publish(topic, data)`` callable at their recorded log-time offsets divided
by ``rate`` (``rate = 0``: as fast as possible), with injectable ``sleep``/``now`` so a test can
drive it in-process, e.g. into an estimator node, and block in ``publish`` until the node has
answered (lock-step replay). player_node is the rclpy shell around the same functions.

Topics are named as the contract names them, the recorded run's namespace stripped
(`Recording.contract_topics`, issue 18): ``topics``, ``remap`` and `Outgoing.topic` all speak
those names, and player_node publishes them under its own namespace.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Iterable, Mapping, Sequence

from tripod_bringup.recording.mcap_file import RecordedMessage, Recording
from tripod_common.stamps import NS_PER_S
from tripod_msgs_py.topics import CLOCK


@dataclass(frozen=True)
class PlayerConfig:
    """Parameters of player_node (STYLE.md convention 4)."""

    file: str = ""                  # the MCAP recording to replay (required by the node)
    rate: float = 1.0               # playback speed factor; 0 = as fast as possible
    topics: tuple[str, ...] = ()    # recorded topics to replay (empty: all)
    remap: tuple[str, ...] = ()     # "from:=to" renames of recorded topics
    clock: bool = True              # replay the recorded /clock (for use_sim_time consumers)
    start_delay_s: float = 0.5      # wall time to let subscribers match before the first message

    def __post_init__(self):
        if not isinstance(self.file, str):
            raise ValueError(f"file must name an MCAP recording, got {self.file!r}")
        if not (math.isfinite(self.rate) and self.rate >= 0):
            raise ValueError(f"rate must be a finite number >= 0 (0: as fast as possible), "
                             f"got {self.rate!r}")
        if not (math.isfinite(self.start_delay_s) and self.start_delay_s >= 0):
            raise ValueError(f"start_delay_s must be a finite number >= 0, got "
                             f"{self.start_delay_s!r}")
        parse_remaps(self.remap)


def parse_remaps(items: Sequence[str]) -> dict[str, str]:
    """["/from:=/to", ...] -> {"/from": "/to"}; ValueError naming the bad item."""
    out = {}
    for item in items:
        src, sep, dst = str(item).partition(":=")
        if not sep or not src.startswith("/") or not dst.startswith("/"):
            raise ValueError(f"remap items must look like '/from:=/to', got {item!r}")
        out[src] = dst
    return out


@dataclass(frozen=True)
class Outgoing:
    """A message to send: the output topic (after remapping), the recorded message, and its
    offset in recorded time from the first selected message (s)."""

    topic: str
    message: RecordedMessage
    offset_s: float


def playback(recording: Recording, *, topics: Iterable[str] = (), clock: bool = True,
             remap: Mapping[str, str] | None = None) -> list[Outgoing]:
    """The selected messages in log-time order with their output topics and offsets.

    ``topics`` empty: every recorded topic. ``clock`` False drops /clock. Raises ValueError for
    a requested topic the recording does not have.
    """
    contract = recording.contract_topics()
    name = {t: contract.get(t, t) for t in recording.topics}  # recorded -> contract name
    recorded = set(name.values())
    wanted = set(topics) or recorded
    missing = sorted(wanted - recorded)
    if missing:
        raise ValueError(f"{recording.path}: no topic(s) {missing} in the recording; it has "
                         f"{sorted(recorded)}")
    if not clock:
        wanted.discard(CLOCK)
    remap = dict(remap or {})
    msgs = list(recording.select(t for t, n in name.items() if n in wanted))
    if not msgs:
        return []
    t0 = msgs[0].log_time_ns
    return [Outgoing(topic=remap.get(name[m.topic], name[m.topic]), message=m,
                     offset_s=(m.log_time_ns - t0) / NS_PER_S) for m in msgs]


def play(outgoing: Sequence[Outgoing], publish: Callable[[str, bytes], None], *,
         rate: float = 1.0, sleep: Callable[[float], None] = time.sleep,
         now: Callable[[], float] = time.monotonic) -> int:
    """Send every message at ``offset_s / rate`` after the start (``rate`` 0: no waiting).

    ``publish(topic, cdr_bytes)`` may block (lock-step); later messages then go out as soon as
    they are due. Returns the number of messages sent.
    """
    if not (math.isfinite(rate) and rate >= 0):
        raise ValueError(f"rate must be a finite number >= 0, got {rate!r}")
    start = now()
    for out in outgoing:
        if rate > 0:
            wait = start + out.offset_s / rate - now()
            if wait > 0:
                sleep(wait)
        publish(out.topic, out.message.data)
    return len(outgoing)


def due(outgoing: Sequence[Outgoing], next_index: int, elapsed_s: float, rate: float) -> int:
    """Index one past the last message due ``elapsed_s`` wall seconds after the start
    (for a timer-driven player: send ``outgoing[next_index:returned]``)."""
    if rate == 0:
        return len(outgoing)
    i = next_index
    limit = elapsed_s * rate
    while i < len(outgoing) and outgoing[i].offset_s <= limit:
        i += 1
    return i
