"""Read ROS bags of any kind through one small interface.

``open_bag`` opens a ROS 1 ``.bag`` file, a ROS 2 bag folder (sqlite3 or MCAP storage), or a
bare ``.mcap`` / ``.db3`` file, on top of rosbags' ``AnyReader``. Messages are decoded with
the definitions the bag carries; types it does not define come from a default store (ROS 2
Humble, or ROS 1 Noetic for ROS 1 bags). Everything that can go wrong with the file becomes
one :class:`BagError` line.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import ReaderError as Reader1Error
from rosbags.rosbag2 import ReaderError as Reader2Error
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError

from rugslam.errors import BagError
from rugslam.io.messages import typestore
from rugslam.io.tf import TransformTree, transforms_from_msg
from rugslam.types import NS_PER_S, StaticTransform

#: What a damaged file raises somewhere inside rosbags.
_READ_ERRORS = (
    AnyReaderError,
    Reader1Error,
    Reader2Error,
    SerdeError,
    TypesysError,
    struct.error,
    EOFError,
    ValueError,
    IndexError,
    KeyError,
    OSError,
    OverflowError,  # a damaged size field in an mcap chunk
)


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag: its message type, message count and first/last log time (ns)."""

    msgtype: str
    count: int
    first_ns: int | None = None
    last_ns: int | None = None

    @property
    def rate_hz(self) -> float | None:
        """Mean message rate over the topic's own time span; None with fewer than two messages."""
        if self.first_ns is None or self.last_ns is None or self.count < 2 or self.last_ns <= self.first_ns:
            return None
        return (self.count - 1) * NS_PER_S / (self.last_ns - self.first_ns)


def bag_format(path: Path) -> str:
    """ "ROS1", "ROS2 mcap" or "ROS2 sqlite3", from the file name or the folder's storage files."""
    if path.is_dir():
        suffixes = {p.suffix for p in path.iterdir()}
        return "ROS2 mcap" if ".mcap" in suffixes or ".zstd" in suffixes else "ROS2 sqlite3"
    return {".bag": "ROS1", ".mcap": "ROS2 mcap", ".db3": "ROS2 sqlite3"}.get(path.suffix, "unknown")


class BagReader:
    """An open bag. Use :func:`open_bag` as a context manager rather than building one directly."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f"no such file or folder: {self.path}")
        if self.path.is_file() and self.path.suffix not in (".bag", ".mcap", ".db3"):
            raise BagError(f"{self.path}: not a bag (expected a .bag or .mcap file, or a ROS 2 bag folder)")
        if self.path.is_dir() and not (self.path / "metadata.yaml").is_file():
            raise BagError(f"{self.path}: not a ROS 2 bag folder (no metadata.yaml)")
        self.format = bag_format(self.path)
        self._store = Stores.ROS1_NOETIC if self.format == "ROS1" else Stores.ROS2_HUMBLE
        self._reader: AnyReader | None = None
        self._topics: dict[str, TopicInfo] | None = None

    # -- lifecycle ---------------------------------------------------------------------

    def open(self) -> BagReader:
        try:
            reader = AnyReader([self.path], default_typestore=typestore(self._store))
            reader.open()
        except FileNotFoundError as exc:
            raise BagError(f"{self.path}: not a bag ({exc})") from None
        except _READ_ERRORS as exc:
            raise BagError(
                f"{self.path}: not a readable bag, damaged or truncated ({_reason(exc)})"
            ) from None
        self._reader = reader
        self._complete_types()
        return self

    def close(self) -> None:
        if self._reader is not None:
            reader, self._reader = self._reader, None
            reader.close()

    def __enter__(self) -> BagReader:
        return self if self._reader is not None else self.open()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    @property
    def _any(self) -> AnyReader:
        if self._reader is None:
            raise BagError(f"{self.path}: bag is not open (use `with open_bag(path) as bag:`)")
        return self._reader

    def _complete_types(self) -> None:
        """Register default definitions for message types the bag uses but does not define.

        AnyReader falls back to the default store only when no connection has a definition;
        a bag where some do and some don't would otherwise fail on the undefined ones.
        """
        reader = self._any
        missing = {c.msgtype for c in reader.connections} - set(reader.typestore.fielddefs)
        default = typestore(self._store).fielddefs
        if missing & set(default):
            reader.typestore.register(
                {k: v for k, v in default.items() if k not in reader.typestore.fielddefs}
            )

    # -- contents ----------------------------------------------------------------------

    @property
    def message_count(self) -> int:
        return int(self._any.message_count)

    @property
    def start_ns(self) -> int | None:
        """Log time of the first message (ns); None for an empty bag."""
        return int(self._any.start_time) if self.message_count else None

    @property
    def end_ns(self) -> int | None:
        """Log time of the last message (ns); None for an empty bag."""
        if not self.message_count:
            return None
        return int(self._any.end_time) - 1  # rosbags reports the nanosecond after the last message

    @property
    def duration_s(self) -> float:
        """Seconds between the first and the last message (0 for empty or one-message bags)."""
        return 0.0 if self.start_ns is None else (self.end_ns - self.start_ns) / NS_PER_S  # type: ignore[operator]

    def topics(self, stamps: bool = True) -> dict[str, TopicInfo]:
        """Topic name -> TopicInfo, sorted by name.

        With ``stamps`` the first and last log times are filled in, which takes one pass over
        the raw messages (no decoding; cached); without, only types and counts (instant).
        """
        if stamps and self._topics is not None:
            return self._topics
        infos = {
            name: TopicInfo(info.msgtype or "(mixed types)", int(info.msgcount))
            for name, info in sorted(self._any.topics.items())
        }
        if not stamps:
            return infos
        first, last = self._stamp_ranges()
        self._topics = {
            name: TopicInfo(info.msgtype, info.count, first.get(name), last.get(name))
            for name, info in infos.items()
        }
        return self._topics

    def _stamp_ranges(self) -> tuple[dict[str, int], dict[str, int]]:
        """First and last log time of each topic (ns).

        ROS 1 bags index every message's time per connection, so they need no data pass;
        the other formats are scanned once without decoding.
        """
        first: dict[str, int] = {}
        last: dict[str, int] = {}

        def see(topic: str, lo: int, hi: int) -> None:
            first[topic] = min(first.get(topic, lo), lo)
            last[topic] = max(last.get(topic, hi), hi)

        if self.format == "ROS1":
            for connection in self._any.connections:
                index = connection.owner.indexes.get(connection.id)  # sorted by time
                if index:
                    see(connection.topic, index[0].time, index[-1].time)
        else:
            for connection, stamp, _ in self._raw(self._any.connections):
                see(connection.topic, stamp, stamp)
        return first, last

    def require(self, topic: str, msgtype: str | None = None) -> None:
        """Raise BagError unless ``topic`` is in the bag (and carries ``msgtype``, if given)."""
        topics = self.topics(stamps=False)
        if topic not in topics:
            raise BagError(f"{self.path}: no topic {topic!r} (topics: {', '.join(topics) or 'none'})")
        if msgtype is not None and topics[topic].msgtype != msgtype:
            raise BagError(
                f"{self.path}: topic {topic!r} carries {topics[topic].msgtype}, expected {msgtype}"
            )

    def messages(
        self,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        stop_ns: int | None = None,
    ) -> Iterator[tuple[str, int, Any]]:
        """(topic, log time ns, decoded message) in log-time order, streamed from disk.

        ``topics`` restricts to those topics (each must exist); ``start_ns`` / ``stop_ns``
        to log times in [start_ns, stop_ns).
        """
        reader = self._any
        if topics is None:
            connections = list(reader.connections)
        else:
            wanted = list(topics)
            for topic in wanted:
                self.require(topic)
            connections = [c for c in reader.connections if c.topic in wanted]
        for connection, stamp, raw in self._raw(connections, start_ns, stop_ns):
            try:
                msg = reader.deserialize(raw, connection.msgtype)
            except _READ_ERRORS as exc:
                raise BagError(
                    f"{self.path}: cannot decode {connection.msgtype} on {connection.topic} ({_reason(exc)})"
                ) from None
            yield connection.topic, int(stamp), msg

    def _raw(
        self, connections: list[Any], start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[tuple[Any, int, bytes]]:
        if not connections:
            return
        try:
            yield from self._any.messages(connections, start=start_ns, stop=stop_ns)
        except _READ_ERRORS as exc:
            raise BagError(f"{self.path}: bag is damaged or truncated ({_reason(exc)})") from None

    # -- transforms --------------------------------------------------------------------

    def static_transforms(self) -> list[StaticTransform]:
        """Every transform on /tf_static (empty if the bag has none), in the order recorded."""
        if "/tf_static" not in self.topics(stamps=False):
            return []
        return [t for _, _, msg in self.messages(["/tf_static"]) for t in transforms_from_msg(msg)]

    def transform_tree(self) -> TransformTree:
        """The static transform tree of /tf_static."""
        return TransformTree(self.static_transforms())


_MAX_REASON = 160  # characters of a reader's own message kept in an error line


def _reason(exc: BaseException) -> str:
    """One line describing ``exc`` (rosbags messages are sometimes tuples or multi-line)."""
    text = " ".join(str(a) for a in exc.args) if exc.args else type(exc).__name__
    text = " ".join(text.split()) or type(exc).__name__
    # a damaged record can quote kilobytes of message definition: keep the line readable
    return text if len(text) <= _MAX_REASON else text[: _MAX_REASON - 3] + "..."


def open_bag(path: str | Path) -> BagReader:
    """Open a bag for reading; use as ``with open_bag(path) as bag: ...``."""
    return BagReader(path).open()
