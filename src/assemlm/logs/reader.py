"""One streaming reader for the robot recordings of DESIGN 8: MCAP files (ros2 profile), rosbag2
directories (MCAP or sqlite3 storage) and ROS 1 bags, one file or several (split bags).

    with open_recording(path) as recording:
        for message in recording.messages(["/joint_states", "/tcp_pose"]):   # name suffixes
            message.topic, message.stamp_ns, message.data.position

Messages come in time order (the container's log time, ns), decoded by ``rosbags`` (attribute
access, numpy arrays). Memory stays flat in the file's size: the reader keeps the chunk
indexes (or sqlite's cursor) and decodes one chunk at a time, several only where chunks
overlap in time (unsorted ROS 1 chunks, split files that interleave).

Definitions: a connection is decoded with the definition stored in its file (one typestore
per distinct definition, so the three ``RobotStates`` generations of :mod:`.schema` decode as
written); without one, with :func:`.schema.default_typestore` (ROS 2 Humble or ROS 1 Noetic,
with the project's types). A stored definition that does not fit its messages (converted
rosbag2 databases can hold truncated ones) gives way to the default typestore, with a note.
Types known to neither are skipped and counted (``report.skipped_unknown``), as are messages
that are not CDR or ROS 1 encoded. Service-event topics (rosbag2's ``<service>/_service_event``,
types ``pkg/srv/*_Event``) are never decoded (rosbags does not name their types as their
definitions do): they are skipped and counted in ``report.skipped_service``.

Damage: the reader uses the files' indexes (the MCAP summary, the ROS 1 index) and, where they
are missing or broken (a recorder killed before closing, a cut copy), scans the data chunk by
chunk and says so in the notes. A truncated or corrupt file is read up to the damage; then
``messages()`` raises :class:`RecordingError` naming the file and where (offset, chunk, message)
or, with ``on_error="report"``, ends there and records the error in ``report.error``. Only
paths that are no recording raise ValueError; :func:`open_recording` raises RecordingError only
for a file it cannot open or a rosbag2 compression it does not read. rosbag2 directories are
read from their storage files as ``metadata.yaml`` lists them: ``rosbags``' directory reader
yields nothing for topics whose QoS profiles in the metadata differ from the storage's (the
notes then say so).
"""

from __future__ import annotations

import bz2
import functools
import heapq
import os
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from functools import partial
from operator import itemgetter
from pathlib import Path, PurePath
from typing import Any, Literal, NamedTuple

import lz4.frame
import yaml
import zstandard
from rosbags.interfaces import MessageDefinitionFormat
from rosbags.rosbag2.metadata import parse_qos
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.msg import normalize_msgtype
from rosbags.typesys.store import Typestore

from assemlm.logs.schema import default_typestore, match_topic

Format = Literal["mcap", "rosbag2", "ros1"]
OnError = Literal["raise", "report"]


class TopicInfo(NamedTuple):
    name: str
    msgtype: str
    count: int | None  # from the files' metadata or index; None where they do not say


class Message(NamedTuple):
    topic: str
    msgtype: str
    stamp_ns: int  # the container's log time
    data: Any  # the decoded message (a rosbags dataclass)


@dataclass
class ReadReport:
    """What the last :meth:`Recording.messages` read: messages per topic, skipped messages per
    topic, notes on how the files were read, and the error it stopped at (None: none)."""

    counts: dict[str, int] = field(default_factory=dict)
    skipped_unknown: dict[str, int] = field(default_factory=dict)
    skipped_service: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    error: str | None = None


class RecordingError(Exception):
    """A recording that cannot be read (further): the message names the file and where;
    ``messages_read``: the messages yielded before."""

    def __init__(self, message: str, messages_read: int = 0):
        super().__init__(message)
        self.messages_read = messages_read


def _check(condition: bool, problem: str) -> None:
    if not condition:
        raise RecordingError(problem)


# ---------------------------------------------------------------------------- storage files
@dataclass(frozen=True)
class _Conn:
    """One connection (channel) of one storage file."""

    key: int  # its id in the file
    topic: str
    msgtype: str
    definition: tuple[str, str] | None  # ("msg" | "idl", text); None: not in the file
    count: int | None
    encoding: str  # "cdr", "ros1" or what the file says (then unreadable)
    qos: tuple = ()  # rosbag2: the offered QoS profiles (rosbags' Qos)


class _Route:
    """Where one connection's messages go in a read: decoded (``decode``, else ``fallback``)
    or counted in ``skipped``."""

    __slots__ = ("topic", "msgtype", "file", "decode", "fallback", "skipped")

    def __init__(self, conn: _Conn, file: Path, decode, fallback, skipped: dict[str, int] | None):
        self.topic, self.msgtype, self.file = conn.topic, conn.msgtype, file
        self.decode, self.fallback, self.skipped = decode, fallback, skipped


#: (stamp_ns, route, raw bytes); route None: the start of a segment not loaded yet.
_Item = tuple[int, "_Route | None", "bytes | None"]
_STAMP = itemgetter(0)


class _Segment(NamedTuple):
    """A time range of one file loaded as a whole (a chunk)."""

    start_ns: int
    end_ns: int  # inclusive
    keys: frozenset[int] | None  # the connections in it; None: not known
    load: Callable[[dict[int, _Route]], Iterable[_Item]]  # its routed messages, in time order


class _StorageFile:
    """A storage file opened and indexed: ``connections``, ``segments``, ``damage`` (where
    reading must stop, found when opening; None: none) and ``notes``."""

    ros_version = 2

    def __init__(self, path: Path):
        self.path = path
        self.connections: list[_Conn] = []
        self.segments: list[_Segment] = []
        self.damage: str | None = None
        self.notes: list[str] = []

    def close(self) -> None:
        pass


class _MissingFile(_StorageFile):
    def __init__(self, path: Path, listed_in: Path):
        super().__init__(path)
        self.damage = f"{path}: listed in {listed_in} but missing"


class _BinaryFile(_StorageFile):
    """A storage file read with seeks: ``_index`` fills the connections and segments."""

    def __init__(self, path: Path):
        super().__init__(path)
        try:
            self._file = path.open("rb")
        except OSError as exc:
            raise RecordingError(f"{path}: cannot open: {exc}") from None
        self.size = os.fstat(self._file.fileno()).st_size
        try:
            self._index()
        except RecordingError as exc:
            self.damage = str(exc)
        except Exception as exc:  # a record broken in a way not checked for: the damage, without a place
            self.damage = f"{path}: broken ({type(exc).__name__}: {exc})"

    def _index(self) -> None:
        raise NotImplementedError

    def _read(self, offset: int, size: int, what: str) -> bytes:
        data = b""
        if offset + size <= self.size:  # a corrupt length must not allocate its claim
            self._file.seek(offset)
            data = self._file.read(size)
        _check(
            len(data) == size,
            f"{self.path}: truncated: {what} needs {size} bytes at offset {offset}, "
            f"the file has {max(self.size - offset, 0)}",
        )
        return data

    def close(self) -> None:
        self._file.close()


def _check_magic(path: Path, head: bytes, magic: bytes, kind: str) -> None:
    if not head:
        raise RecordingError(f"{path}: the file is empty (0 bytes)")
    _check(
        not magic.startswith(head) or head == magic,
        f"{path}: truncated inside the magic: {len(head)} of its {len(magic)} bytes at offset 0",
    )
    _check(head == magic, f"{path}: not {kind} (bad magic {head!r} at offset 0)")


def _decompress(data: bytes, compression: str, size: int, where: str) -> bytes:
    try:
        if compression in ("", "none"):
            out = data
        elif compression == "zstd":
            out = zstandard.ZstdDecompressor().decompressobj().decompress(data)  # sized by the data, not the claim
        elif compression == "lz4":
            out = lz4.frame.decompress(data)
        elif compression == "bz2":
            out = bz2.decompress(data)
        else:
            raise RecordingError(f"{where}: unknown compression {compression!r}")
    except RecordingError:
        raise
    except Exception as exc:  # the decompressors' own error types
        raise RecordingError(f"{where}: cannot decompress ({compression}): {type(exc).__name__}: {exc}") from None
    _check(len(out) == size, f"{where}: {len(out)} bytes uncompressed, its header says {size}")
    return out


# ---------------------------------------------------------------------------- MCAP
MCAP_MAGIC = b"\x89MCAP0\r\n"
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_RECORD = struct.Struct("<BQ")  # opcode, length
_MESSAGE = struct.Struct("<HIQ")  # channel id, sequence, log time (then publish time, data)
_CHUNK = struct.Struct("<QQQI")  # start, end, uncompressed size, crc (then compression, records)
_CHUNK_INDEX = struct.Struct("<QQQQ")  # start, end, chunk offset, chunk length (then more)
_STATISTICS = struct.Struct("<QHIIIIQQ")  # counts and times (then per channel counts)
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_OP_CHUNK_INDEX, _OP_STATISTICS, _OP_DATA_END = 0x08, 0x0B, 0x0F
_SCHEMA_FORMATS = {"ros2msg": "msg", "ros2idl": "idl", "omgidl": "idl"}
_RUN_BYTES = 1 << 20  # unchunked messages are loaded in runs of about this size


class _Fields:
    """The little-endian fields of one MCAP record body ``buf[pos:end]``, in order."""

    def __init__(self, buf: bytes, pos: int, end: int):
        self.buf, self.pos, self.end = buf, pos, end

    def _take(self, size: int) -> int:
        start, self.pos = self.pos, self.pos + size
        _check(self.pos <= self.end, f"a field runs past its record (at {start})")
        return start

    def unpack(self, fmt: struct.Struct) -> tuple:
        return fmt.unpack_from(self.buf, self._take(fmt.size))

    def blob(self, length: struct.Struct = _U32) -> bytes:
        (size,) = self.unpack(length)
        start = self._take(size)
        return self.buf[start : start + size]

    def string(self) -> str:
        return self.blob().decode()

    def mapping(self, key: struct.Struct | None, value: struct.Struct | None) -> dict:
        """A map (its byte length first); None for strings."""
        data = self.blob()
        inner, out = _Fields(data, 0, len(data)), {}
        while inner.pos < inner.end:
            k = inner.string() if key is None else inner.unpack(key)[0]
            out[k] = inner.string() if value is None else inner.unpack(value)[0]
        return out


def _mcap_records(buf: bytes, where: str) -> Iterator[tuple[int, int, int]]:
    """(opcode, body start, body end) of each record in ``buf``."""
    pos, end = 0, len(buf)
    while pos < end:
        _check(pos + 9 <= end, f"{where}: the record at {pos} is cut short")
        op, length = _RECORD.unpack_from(buf, pos)
        body, pos = pos + 9, pos + 9 + length
        _check(pos <= end, f"{where}: the record at {body - 9} (opcode 0x{op:02x}) runs past the end")
        yield op, body, pos


def _mcap_messages(buf: bytes, routes: dict[int, _Route], where: str) -> list[_Item]:
    """The routed messages among the records in ``buf``, in time order (the hot loop)."""
    out: list[_Item] = []
    append, route_of, unpack_record, unpack_message = out.append, routes.get, _RECORD.unpack_from, _MESSAGE.unpack_from
    pos, end = 0, len(buf)
    try:
        while pos < end:
            op, length = unpack_record(buf, pos)
            body = pos + 9
            pos = body + length
            if op == _OP_MESSAGE:
                channel, _, stamp = unpack_message(buf, body)
                route = route_of(channel)
                if route is not None:
                    append((stamp, route, buf[body + 22 : pos]))
    except struct.error:
        raise RecordingError(f"{where}: the record at {pos} is cut short") from None
    _check(pos == end, f"{where}: its last record runs past its end")
    out.sort(key=_STAMP)
    return out


class _McapFile(_BinaryFile):
    def _index(self) -> None:
        self._schemas: dict[int, tuple[str, str, str]] = {}  # id: name, encoding, text
        self._channels: dict[int, tuple[str, int, str, dict[str, str]]] = {}  # id: topic, schema, encoding, metadata
        self._counts: dict[int, int] | None = None
        try:
            self._read_header()
            if not self._read_summary():
                self._counts = {}
                self._scan()
        finally:
            self.connections = [self._conn(key) for key in sorted(self._channels)]

    def _conn(self, key: int) -> _Conn:
        topic, schema_id, encoding, metadata = self._channels[key]
        name, schema_encoding, text = self._schemas.get(schema_id, ("", "", ""))
        definition = (_SCHEMA_FORMATS[schema_encoding], text) if schema_encoding in _SCHEMA_FORMATS and text else None
        count = None if self._counts is None else self._counts.get(key, 0)
        return _Conn(
            key, topic, name or "<no schema>", definition, count, encoding, _qos(metadata.get("offered_qos_profiles"))
        )

    def _read_header(self) -> None:
        _check_magic(self.path, self._file.read(len(MCAP_MAGIC)), MCAP_MAGIC, "an MCAP file")
        op, length = _RECORD.unpack(self._read(8, 9, "the header record"))
        _check(op == _OP_HEADER, f"{self.path}: no header record at offset 8")
        profile = _Fields(self._read(17, length, "the header record"), 0, length).string()
        if profile != "ros2":
            self.notes.append(f"{self.path}: MCAP profile {profile!r}, not 'ros2'")

    # --------------------------------------------------------------- the summary (an index)
    def _read_summary(self) -> bool:
        """Definitions, counts and chunks from the summary section; False (with a note) where
        the file has none or a broken one."""
        tail = self._read(self.size - 37, 37, "the footer") if self.size >= 8 + 9 + 37 else b""
        if tail[-8:] != MCAP_MAGIC or tail[0] != _OP_FOOTER:
            self.notes.append(f"{self.path}: no footer (truncated or not closed): scanned the data section")
            return False
        summary_start, _, crc = struct.unpack_from("<QQI", tail, 9)
        if not 8 < summary_start <= self.size - 37:
            self.notes.append(f"{self.path}: no summary section: scanned the data section")
            return False
        summary = self._read(summary_start, self.size - 37 - summary_start, "the summary")
        if crc and zlib.crc32(summary + tail[:25]) != crc:  # the crc covers the footer up to itself
            self.notes.append(f"{self.path}: the summary's checksum does not match: scanned the data section")
            return False
        try:
            chunks = self._parse_summary(summary, summary_start)
        except (RecordingError, struct.error, UnicodeDecodeError) as exc:
            self.notes.append(f"{self.path}: the summary is unreadable ({exc}): scanned the data section")
            return False
        unindexed = not chunks and (self._counts is None or sum(self._counts.values()) > 0)
        if unindexed or chunks and not self._channels:
            self.notes.append(
                f"{self.path}: the summary lacks chunk indexes, statistics or channels: scanned the data section"
            )
            return False
        self.segments = [
            _Segment(start, end, keys, partial(self._load_chunk, offset, length))
            for start, end, offset, length, keys in chunks
        ]
        return True

    def _parse_summary(self, summary: bytes, offset: int) -> list[tuple]:
        chunks = []
        for op, body, end in _mcap_records(summary, f"{self.path}: the summary at offset {offset}"):
            fields = _Fields(summary, body, end)
            if op in (_OP_SCHEMA, _OP_CHANNEL):
                self._definition(op, fields)
            elif op == _OP_STATISTICS:
                fields.unpack(_STATISTICS)
                self._counts = fields.mapping(_U16, _U64)
            elif op == _OP_CHUNK_INDEX:
                start, stop, chunk_offset, length = fields.unpack(_CHUNK_INDEX)
                # the channels with message indexes in the chunk (a file written without those: unknown)
                keys = frozenset(fields.mapping(_U16, _U64)) or None
                chunks.append((start, stop, chunk_offset, length, keys))
        return chunks

    def _definition(self, op: int, fields: _Fields) -> None:
        """A schema or channel record."""
        if op == _OP_SCHEMA:
            (key,) = fields.unpack(_U16)
            self._schemas[key] = (fields.string(), fields.string(), fields.blob().decode())
        else:
            key, schema = fields.unpack(struct.Struct("<HH"))
            self._channels[key] = (fields.string(), schema, fields.string(), fields.mapping(None, None))

    # --------------------------------------------------------------- no index: a scan
    def _scan(self) -> None:
        """The data section record by record, chunks decompressed (for their channels and
        times): definitions, counts and segments up to the data-end record or the damage."""
        self._run: list | None = None  # unchunked messages: [start, end, first, last, channels]
        pos = 8
        try:
            while True:
                _check(
                    pos < self.size,
                    f"{self.path}: truncated: the file ends at offset {pos}, before its data-end record",
                )
                op, length = _RECORD.unpack(self._read(pos, 9, "a record header"))
                if op in (_OP_DATA_END, _OP_FOOTER):
                    return
                body = self._read(pos + 9, length, f"the record at offset {pos} (opcode 0x{op:02x})")
                if op != _OP_MESSAGE:
                    self._end_run()
                try:
                    self._scan_record(op, body, pos, pos + 9 + length)
                except (struct.error, UnicodeDecodeError) as exc:
                    raise RecordingError(
                        f"{self.path}: the record at offset {pos} (opcode 0x{op:02x}) is broken "
                        f"({type(exc).__name__}: {exc})"
                    ) from None
                pos += 9 + length
        finally:
            self._end_run()

    def _scan_record(self, op: int, body: bytes, pos: int, end: int) -> None:
        if op in (_OP_SCHEMA, _OP_CHANNEL):
            self._definition(op, _Fields(body, 0, len(body)))
        elif op == _OP_MESSAGE:
            channel, _, stamp = _MESSAGE.unpack_from(body)
            self._counts[channel] = self._counts.get(channel, 0) + 1
            if self._run is None or self._run[1] - self._run[0] > _RUN_BYTES:
                self._end_run()
                self._run = [pos, end, stamp, stamp, {channel}]
            run = self._run
            run[1], run[2], run[3] = end, min(run[2], stamp), max(run[3], stamp)
            run[4].add(channel)
        elif op == _OP_CHUNK:
            where = f"{self.path}: chunk at offset {pos}"
            records, stamps, keys = self._chunk_records(body, where), [], set()
            for inner, start, stop in _mcap_records(records, where):
                if inner in (_OP_SCHEMA, _OP_CHANNEL):
                    self._definition(inner, _Fields(records, start, stop))
                elif inner == _OP_MESSAGE:
                    channel, _, stamp = _MESSAGE.unpack_from(records, start)
                    self._counts[channel] = self._counts.get(channel, 0) + 1
                    stamps.append(stamp)
                    keys.add(channel)
            if stamps:
                self.segments.append(
                    _Segment(min(stamps), max(stamps), frozenset(keys), partial(self._load_chunk, pos, end - pos))
                )

    def _end_run(self) -> None:
        if self._run is not None:
            start, end, first, last, keys = self._run
            self.segments.append(_Segment(first, last, frozenset(keys), partial(self._load_run, start, end)))
            self._run = None

    # --------------------------------------------------------------- loading
    @staticmethod
    def _chunk_records(body: bytes, where: str) -> bytes:
        """The uncompressed records of a chunk record's ``body``, checked against its crc."""
        fields = _Fields(body, 0, len(body))
        try:
            _, _, size, crc = fields.unpack(_CHUNK)
            compression = fields.string()
            compressed = fields.blob(_U64)
        except (RecordingError, struct.error, UnicodeDecodeError) as exc:
            raise RecordingError(f"{where}: broken chunk header ({exc})") from None
        records = _decompress(compressed, compression, size, where)
        _check(not crc or zlib.crc32(records) == crc, f"{where}: checksum mismatch (corrupt data)")
        return records

    def _load_chunk(self, offset: int, length: int, routes: dict[int, _Route]) -> list[_Item]:
        where = f"{self.path}: chunk at offset {offset}"
        record = self._read(offset, length, "the chunk")
        _check(record[0] == _OP_CHUNK, f"{where}: not a chunk (a corrupt index)")
        return _mcap_messages(self._chunk_records(record[9:], where), routes, where)

    def _load_run(self, start: int, end: int, routes: dict[int, _Route]) -> list[_Item]:
        return _mcap_messages(
            self._read(start, end - start, "the messages"), routes, f"{self.path}: the messages at offset {start}"
        )


def _qos(profiles: str | list | None) -> tuple:
    """Offered QoS profiles (YAML text or, in metadata version 9, a list) as rosbags parses them,
    to compare them as its directory reader does; none given: none."""
    try:
        return tuple(parse_qos(profiles or []))
    except Exception:  # noqa: BLE001 - compared only: what rosbags cannot parse stays as given
        return (str(profiles),)


# ---------------------------------------------------------------------------- ROS 1
ROS1_MAGIC = b"#ROSBAG V2.0\n"
_OP_ROS1_MESSAGE, _OP_ROS1_CHUNK, _OP_ROS1_CHUNK_INFO, _OP_ROS1_CONNECTION = b"\x02", b"\x05", b"\x06", b"\x07"
_TIME = struct.Struct("<II")  # sec, nsec


def _ros1_time(value: bytes) -> int:
    sec, nsec = _TIME.unpack(value)
    return sec * 10**9 + nsec


def _ros1_fields(buf: bytes, pos: int, end: int) -> dict[bytes, bytes]:
    """A ROS 1 record header ``buf[pos:end]``: ``name=value`` fields, each after its u32 size."""
    fields = {}
    while pos < end:
        (size,) = _U32.unpack_from(buf, pos)
        start, pos = pos + 4, pos + 4 + size
        name, sep, value = buf[start:pos].partition(b"=")
        if not sep or pos > end:
            raise RecordingError(f"a header field at {start - 4} is broken")
        fields[name] = value
    return fields


def _ros1_records(buf: bytes, where: str) -> Iterator[tuple[dict[bytes, bytes], int, int]]:
    """(header fields, data start, data end) of each record in ``buf``."""
    pos, end = 0, len(buf)
    try:
        while pos < end:
            (header_size,) = _U32.unpack_from(buf, pos)
            header_end = pos + 4 + header_size
            (data_size,) = _U32.unpack_from(buf, header_end)
            data, next_pos = header_end + 4, header_end + 4 + data_size
            _check(next_pos <= end, f"the record at {pos} runs past the end")
            yield _ros1_fields(buf, pos + 4, header_end), data, next_pos
            pos = next_pos
    except (RecordingError, struct.error) as exc:
        raise RecordingError(f"{where}: the record at {pos} is cut short or broken ({exc})") from None


def _ros1_messages(buf: bytes, routes: dict[int, _Route], where: str) -> list[_Item]:
    """The routed messages among the records of a chunk, in time order."""
    out: list[_Item] = []
    try:
        for fields, start, end in _ros1_records(buf, where):
            if fields.get(b"op") == _OP_ROS1_MESSAGE:
                route = routes.get(_U32.unpack(fields[b"conn"])[0])
                if route is not None:
                    out.append((_ros1_time(fields[b"time"]), route, buf[start:end]))
    except (KeyError, struct.error) as exc:
        raise RecordingError(f"{where}: a message record lacks or breaks its field {exc}") from None
    out.sort(key=_STAMP)
    return out


def _topic_name(name: str) -> str:
    return "/" + "/".join(part for part in name.split("/") if part)


class _Ros1File(_BinaryFile):
    ros_version = 1

    def _index(self) -> None:
        self._conns: dict[int, _Conn] = {}
        try:
            self._read_indexed()
        finally:
            self.connections = list(self._conns.values())

    def _read_indexed(self) -> None:
        _check_magic(self.path, self._file.read(len(ROS1_MAGIC)), ROS1_MAGIC, "a ROS 1 v2.0 bag")
        fields, _, data_start = self._record_at(len(ROS1_MAGIC), "the bag header")
        try:
            (index_pos,) = _U64.unpack(fields[b"index_pos"])
            (conn_count,) = _U32.unpack(fields[b"conn_count"])
            (chunk_count,) = _U32.unpack(fields[b"chunk_count"])
        except (KeyError, struct.error) as exc:
            raise RecordingError(f"{self.path}: the bag header lacks or breaks {exc}") from None
        if index_pos == 0 or index_pos > self.size:
            self.notes.append(
                f"{self.path}: "
                + ("not closed (no index)" if index_pos == 0 else "truncated (its index is beyond the end)")
                + ": scanned the chunks"
            )
            self._scan(data_start, self.size)
            return
        try:
            self._read_index(index_pos, conn_count, chunk_count)
        except RecordingError as exc:
            self.notes.append(f"{self.path}: the index is broken ({exc}): scanned the chunks")
            self._conns, self.segments = {}, []
            self._scan(data_start, index_pos)

    def _record_at(self, pos: int, what: str) -> tuple[dict[bytes, bytes], int, int]:
        """(header fields, data offset, next record's offset) of the record at ``pos``."""
        what = f"{what} at offset {pos}"
        (header_size,) = _U32.unpack(self._read(pos, 4, what))
        header = self._read(pos + 4, header_size, what)
        (data_size,) = _U32.unpack(self._read(pos + 4 + header_size, 4, what))
        data = pos + 8 + header_size
        _check(
            data + data_size <= self.size,
            f"{self.path}: truncated: {what} needs {data + data_size - pos} bytes, the file has {self.size - pos}",
        )
        try:
            return _ros1_fields(header, 0, header_size), data, data + data_size
        except RecordingError as exc:
            raise RecordingError(f"{self.path}: {what}: {exc}") from None

    def _connection(self, header: dict[bytes, bytes], data: dict[bytes, bytes]) -> None:
        (key,) = _U32.unpack(header[b"conn"])
        text = data.get(b"message_definition", b"").decode()
        self._conns.setdefault(
            key,
            _Conn(
                key,
                _topic_name(header[b"topic"].decode()),
                normalize_msgtype(data[b"type"].decode()),
                ("msg", text) if text else None,
                None,
                "ros1",
            ),
        )

    def _read_index(self, pos: int, conn_count: int, chunk_count: int) -> None:
        where = f"{self.path}: the index at offset {pos}"
        index, counts = self._read(pos, self.size - pos, "the index"), {}
        records = _ros1_records(index, where)
        try:
            for _ in range(conn_count):
                header, start, end = next(records)
                self._connection(header, _ros1_fields(index, start, end))
            for _ in range(chunk_count):
                header, start, end = next(records)
                _check(header.get(b"op") == _OP_ROS1_CHUNK_INFO, f"{where}: a chunk info is missing")
                (chunk_pos,) = _U64.unpack(header[b"chunk_pos"])
                per_conn = dict(struct.iter_unpack("<II", index[start:end]))
                for key, count in per_conn.items():
                    counts[key] = counts.get(key, 0) + count
                self.segments.append(
                    _Segment(
                        _ros1_time(header[b"start_time"]),
                        _ros1_time(header[b"end_time"]),
                        frozenset(per_conn),
                        partial(self._load_chunk, chunk_pos),
                    )
                )
        except (StopIteration, KeyError, struct.error, UnicodeDecodeError) as exc:
            raise RecordingError(f"{where}: ends early or lacks a field ({type(exc).__name__} {exc})") from None
        self._conns = {k: replace(c, count=counts.get(k, 0)) for k, c in self._conns.items()}

    def _scan(self, pos: int, stop: int) -> None:
        """The records from ``pos`` to ``stop``, chunks decompressed (for their connections and
        times): connections, counts and segments up to ``stop`` or the damage."""
        counts: dict[int, int] = {}
        try:
            while pos < stop:
                header, data, next_pos = self._record_at(pos, "the record")
                op = header.get(b"op")
                if op == _OP_ROS1_CHUNK:
                    self._scan_chunk(pos, counts)
                elif op == _OP_ROS1_CONNECTION:
                    try:
                        self._connection(
                            header,
                            _ros1_fields(self._read(data, next_pos - data, "the connection"), 0, next_pos - data),
                        )
                    except (KeyError, struct.error, UnicodeDecodeError) as exc:
                        raise RecordingError(
                            f"{self.path}: the connection at offset {pos} lacks or breaks {exc}"
                        ) from None
                pos = next_pos
        finally:
            self._conns = {k: replace(c, count=counts.get(k, 0)) for k, c in self._conns.items()}

    def _scan_chunk(self, pos: int, counts: dict[int, int]) -> None:
        where = f"{self.path}: chunk at offset {pos}"
        records, stamps, keys = self._chunk_data(pos), [], set()
        try:
            for header, start, end in _ros1_records(records, where):
                op = header.get(b"op")
                if op == _OP_ROS1_CONNECTION:
                    self._connection(header, _ros1_fields(records, start, end))
                elif op == _OP_ROS1_MESSAGE:
                    (key,) = _U32.unpack(header[b"conn"])
                    counts[key] = counts.get(key, 0) + 1
                    stamps.append(_ros1_time(header[b"time"]))
                    keys.add(key)
        except (KeyError, struct.error, UnicodeDecodeError) as exc:
            raise RecordingError(f"{where}: a record lacks or breaks its field {exc}") from None
        if stamps:
            self.segments.append(_Segment(min(stamps), max(stamps), frozenset(keys), partial(self._load_chunk, pos)))

    def _chunk_data(self, pos: int) -> bytes:
        header, data, next_pos = self._record_at(pos, "the chunk")
        where = f"{self.path}: chunk at offset {pos}"
        try:
            compression, (size,) = header[b"compression"].decode(), _U32.unpack(header[b"size"])
        except (KeyError, struct.error, UnicodeDecodeError) as exc:
            raise RecordingError(f"{where}: its header lacks or breaks {exc}") from None
        return _decompress(self._read(data, next_pos - data, "the chunk"), compression, size, where)

    def _load_chunk(self, pos: int, routes: dict[int, _Route]) -> list[_Item]:
        return _ros1_messages(self._chunk_data(pos), routes, f"{self.path}: chunk at offset {pos}")


# ---------------------------------------------------------------------------- rosbag2 sqlite3
_DEFINITION_FORMATS = {MessageDefinitionFormat.MSG: "msg", MessageDefinitionFormat.IDL: "idl"}


class _Sqlite3File(_StorageFile):
    """A rosbag2 sqlite3 database, through rosbags' storage reader (one streaming segment)."""

    def __init__(self, path: Path):
        super().__init__(path)
        self._reader: Sqlite3Reader | None = Sqlite3Reader(path)
        try:
            self._reader.open()
        except Exception as exc:  # apsw's and rosbags' errors on a damaged database
            self.damage, self._reader = f"{path}: cannot read the database: {type(exc).__name__}: {exc}", None
            return
        for c in self._reader.connections:
            kind = _DEFINITION_FORMATS.get(c.msgdef.format)
            self.connections.append(
                _Conn(
                    c.id,
                    c.topic,
                    c.msgtype,
                    (kind, c.msgdef.data) if kind and c.msgdef.data else None,
                    c.msgcount,
                    c.ext.serialization_format,
                    tuple(c.ext.offered_qos_profiles),
                )
            )
        metadata = self._reader.metadata
        if metadata.message_count:
            self.segments.append(_Segment(metadata.start_time, metadata.end_time, None, self._rows))

    def _rows(self, routes: dict[int, _Route]) -> Iterator[_Item]:
        wanted, rows = [c for c in self._reader.connections if c.id in routes], 0
        try:
            for conn, stamp, raw in self._reader.messages(wanted):
                rows += 1
                yield stamp, routes[conn.id], raw
        except Exception as exc:  # apsw's errors on a damaged database
            raise RecordingError(
                f"{self.path}: message {rows + 1} in time order: {type(exc).__name__}: {exc}"
            ) from None

    def close(self) -> None:
        if self._reader is not None:
            self._reader.close()


# ---------------------------------------------------------------------------- rosbag2 directories
_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _rosbag2_metadata(directory: Path) -> tuple[dict | None, list[str]]:
    """``metadata.yaml``'s ``rosbag2_bagfile_information`` (None: missing or unreadable) and notes."""
    path = directory / "metadata.yaml"
    if not path.is_file():
        return None, [f"{directory}: no metadata.yaml: read the storage files in it"]
    try:
        info = yaml.load(path.read_text(), Loader=_YAML_LOADER)["rosbag2_bagfile_information"]
        info["storage_files"] = [directory / PurePath(name).name for name in info["relative_file_paths"]]
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError) as exc:
        return None, [f"{path} is unreadable ({type(exc).__name__}: {exc}): read the storage files beside it"]
    mode = str(info.get("compression_mode") or "").lower()
    if mode not in ("", "none"):
        raise RecordingError(f"{path}: rosbag2 {mode} compression ({info.get('compression_format')}) is not read")
    return info, []


def _open_rosbag2(directory: Path) -> tuple[list[_StorageFile], list[str]]:
    info, notes = _rosbag2_metadata(directory)
    if info is None:
        paths = sorted(p for p in directory.iterdir() if p.suffix in (".mcap", ".db3"))
    else:
        paths = info["storage_files"]
    files = []
    try:
        for path in paths:
            files.append(
                _open_storage(path, _file_kind(path))
                if path.exists()
                else _MissingFile(path, directory / "metadata.yaml")
            )
    except BaseException:
        for file in files:
            file.close()
        raise
    if info is not None:
        notes += _metadata_mismatches(directory, info, [c for f in files for c in f.connections])
    return files, notes


def _metadata_mismatches(directory: Path, info: dict, conns: list[_Conn]) -> list[str]:
    """Notes where ``metadata.yaml`` and the storage files disagree: topics whose QoS profiles
    differ (rosbags' directory reader matches connections by them, so yields none), counts."""
    silent, miscounted = [], []
    for entry in info.get("topics_with_message_count") or []:
        try:
            meta, listed = entry["topic_metadata"], entry.get("message_count")
            same = [c for c in conns if c.topic == meta["name"] and c.msgtype == meta["type"]]
            qos = _qos(meta.get("offered_qos_profiles"))
        except (KeyError, TypeError, AttributeError):  # an entry rosbags could not read either
            continue
        stored = sum(c.count or 0 for c in same)
        if listed and same and all(c.qos != qos for c in same):
            silent.append(meta["name"])
        if listed is not None and listed != stored:
            miscounted.append(f"{meta['name']} ({listed} listed, {stored} stored)")
    notes = []
    if silent:
        notes.append(
            f"{directory}: metadata yields no messages for {', '.join(silent)} (its QoS profiles differ "
            "from the storage files'): read the storage files directly"
        )
    if miscounted:
        notes.append(
            f"{directory}: metadata.yaml's message counts differ from the storage files': " + ", ".join(miscounted)
        )
    return notes


# ---------------------------------------------------------------------------- definitions
def _idl_types(text: str) -> dict:
    """Types from IDL text, one document or rosbag2's concatenation (``IDL: <name>`` sections)."""
    separator = "=" * 80 + "\n"
    if not text.startswith(separator + "IDL: "):
        return get_types_from_idl(text)
    types: dict = {}
    for section in text.split(separator)[1:]:
        types |= get_types_from_idl(section.split("\n", 1)[1])
    return types


@functools.lru_cache(maxsize=256)
def _store_for(msgtype: str, kind: str, text: str) -> Typestore:
    """A typestore with the types of a stored definition (``kind`` "msg" or "idl"), its
    deserializers made; shared by the recordings that store the same definition (read only)."""
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(text, msgtype) if kind == "msg" else _idl_types(text))
    _check(msgtype in store.fielddefs, f"it does not define {msgtype}")
    store.get_msgdef(msgtype)  # fails here for a field of a type it does not define
    return store


def _is_service_event(conn: _Conn) -> bool:
    return conn.topic.endswith("/_service_event") or "/srv/" in conn.msgtype and conn.msgtype.endswith("_Event")


# ---------------------------------------------------------------------------- time order
def _lazy(segment: _Segment, routes: dict[int, _Route]) -> Iterator[_Item]:
    yield segment.start_ns, None, None  # the merge loads a segment only when time reaches it
    yield from segment.load(routes)


def _overlapping(segments: list[tuple[_Segment, dict]]) -> Iterator[list[tuple[_Segment, dict]]]:
    """``segments`` (by start) in runs of segments whose time ranges overlap."""
    run, end = [], -1
    for item in segments:
        if run and item[0].start_ns > end:
            yield run
            run = []
        run.append(item)
        end = max(end, item[0].end_ns)
    if run:
        yield run


def _time_ordered(files: list[tuple[_StorageFile, dict[int, _Route]]]) -> Iterator[_Item]:
    segments = sorted(
        (
            (s, routes)
            for f, routes in files
            if routes
            for s in f.segments
            if s.keys is None or not s.keys.isdisjoint(routes)
        ),
        key=lambda item: item[0].start_ns,
    )
    for run in _overlapping(segments):
        if len(run) == 1:
            yield from run[0][0].load(run[0][1])
            continue
        for item in heapq.merge(*(_lazy(s, routes) for s, routes in run), key=_STAMP):
            if item[1] is not None:
                yield item


# ---------------------------------------------------------------------------- the recording
class Recording:
    """One recording, open (a context manager): :attr:`topics` from the files' indexes and
    :meth:`messages`, a stream in time order."""

    def __init__(self, path: Path, format: Format, files: list[_StorageFile], notes: list[str]):
        self.path, self.format, self._files = path, format, files
        self._notes = notes + [note for f in files for note in f.notes]
        self.report = ReadReport(notes=list(self._notes))
        by_topic: dict[str, list[_Conn]] = {}
        for conn in (c for f in files for c in f.connections):
            by_topic.setdefault(conn.topic, []).append(conn)
        self.topics: dict[str, TopicInfo] = {
            name: TopicInfo(
                name, conns[0].msgtype, None if any(c.count is None for c in conns) else sum(c.count for c in conns)
            )
            for name, conns in sorted(by_topic.items())
        }

    @property
    def files(self) -> list[Path]:
        """The storage files read."""
        return [f.path for f in self._files]

    @property
    def damage(self) -> str | None:
        """The damage found when opening (reading stops there), or None."""
        return "; ".join(f.damage for f in self._files if f.damage) or None

    def close(self) -> None:
        for f in self._files:
            f.close()

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def messages(self, topics: Iterable[str] | str | None = None, on_error: OnError = "raise") -> Iterator[Message]:
        """The messages of ``topics`` (name suffixes, :func:`.schema.match_topic`; None: all) in
        time order. A damaged file raises RecordingError after what can be read, or with
        ``on_error="report"`` ends there with ``report.error`` set; :attr:`report` is this read's."""
        if on_error not in ("raise", "report"):
            raise ValueError(f"on_error is 'raise' or 'report', not {on_error!r}")
        report = self.report = ReadReport(notes=list(self._notes))
        wanted = None if topics is None else self._matching([topics] if isinstance(topics, str) else topics, report)
        routes = [
            (f, {c.key: self._route(f, c, report) for c in f.connections if wanted is None or c.topic in wanted})
            for f in self._files
        ]
        return self._stream(routes, report, on_error)

    def _matching(self, suffixes: Iterable[str], report: ReadReport) -> set[str]:
        wanted = set()
        for suffix in suffixes:
            if not (found := match_topic(suffix, self.topics)):
                report.notes.append(f"no topic matches {suffix!r}")
            wanted.update(found)
        return wanted

    def _route(self, file: _StorageFile, conn: _Conn, report: ReadReport) -> _Route:
        if _is_service_event(conn):
            return _Route(conn, file.path, None, None, report.skipped_service)
        if conn.encoding not in ("cdr", "ros1"):
            return _Route(conn, file.path, None, None, report.skipped_unknown)
        method = "deserialize_ros1" if conn.encoding == "ros1" else "deserialize_cdr"
        default = default_typestore(file.ros_version)
        fallback = (
            partial(getattr(default, method), typename=conn.msgtype) if conn.msgtype in default.fielddefs else None
        )
        store = self._stored_types(file, conn, fallback is not None, report) if conn.definition else None
        if store is not None:
            return _Route(conn, file.path, partial(getattr(store, method), typename=conn.msgtype), fallback, None)
        return _Route(conn, file.path, fallback, None, None if fallback else report.skipped_unknown)

    @staticmethod
    def _stored_types(file: _StorageFile, conn: _Conn, has_default: bool, report: ReadReport) -> Typestore | None:
        """The typestore of ``conn``'s stored definition, None where it is unusable (noted)."""
        try:
            return _store_for(conn.msgtype, *conn.definition)
        except Exception as exc:  # rosbags' parser and code generator raise several types
            report.notes.append(
                f"{file.path}: the stored definition of {conn.msgtype} is unusable "
                f"({type(exc).__name__}: {exc}): "
                + ("using the default typestore" if has_default else "its messages are skipped")
            )
            return None

    def _stream(
        self, routes: list[tuple[_StorageFile, dict[int, _Route]]], report: ReadReport, on_error: OnError
    ) -> Iterator[Message]:
        counts, read = report.counts, 0
        try:
            for stamp, route, raw in _time_ordered(routes):
                decode = route.decode
                if decode is None:
                    route.skipped[route.topic] = route.skipped.get(route.topic, 0) + 1
                    continue
                try:
                    data = decode(raw)
                except Exception as exc:  # rosbags' SerdeError and the struct/numpy errors below it
                    data = self._decode_again(
                        route, raw, exc, f"message {read + 1} of this read ({route.topic} at {stamp} ns)", report
                    )
                counts[route.topic] = counts.get(route.topic, 0) + 1
                read += 1
                yield Message(route.topic, route.msgtype, stamp, data)
            _check(self.damage is None, self.damage or "")
        except RecordingError as exc:
            error = exc
        except Exception as exc:  # a library error not tied to a place: named with the recording
            error = RecordingError(f"{self.path}: {type(exc).__name__}: {exc}")
        else:
            return
        error.messages_read = read
        report.error = str(error)
        if on_error == "raise":
            raise error

    @staticmethod
    def _decode_again(route: _Route, raw: bytes, problem: Exception, where: str, report: ReadReport):
        """``raw`` decoded by the default typestore where the stored definition failed (then used
        for the rest of the read), else RecordingError."""
        if route.fallback is not None:
            try:
                data = route.fallback(raw)
            except Exception:  # noqa: BLE001 - the stored definition's problem is the one reported
                pass
            else:
                route.decode, route.fallback = route.fallback, None
                report.notes.append(
                    f"{route.file}: the stored definition of {route.msgtype} does not fit the "
                    f"messages on {route.topic} ({problem}): decoded with the default typestore"
                )
                return data
        raise RecordingError(f"{route.file}: {where} cannot be decoded as {route.msgtype}: {problem}")


# ---------------------------------------------------------------------------- opening
_STORAGE_SUFFIXES = {".mcap": "mcap", ".db3": "sqlite3", ".bag": "ros1"}
_KIND_FORMATS: dict[str, Format] = {"mcap": "mcap", "sqlite3": "rosbag2", "ros1": "ros1"}


def _file_kind(path: Path) -> str:
    """ "mcap", "ros1" or "sqlite3", by content, else by name; ValueError for neither."""
    try:
        with path.open("rb") as f:
            head = f.read(16)
    except OSError as exc:
        raise RecordingError(f"{path}: cannot open: {exc}") from None
    for kind, magic in (("mcap", MCAP_MAGIC[:5]), ("ros1", b"#ROSBAG"), ("sqlite3", b"SQLite format 3\x00")):
        if head.startswith(magic):
            return kind
    if path.suffix in _STORAGE_SUFFIXES:
        return _STORAGE_SUFFIXES[path.suffix]
    raise ValueError(
        f"{path} is not a recording (neither an MCAP file, a ROS 1 bag nor a rosbag2 database, by content or by name)"
    )


def _open_storage(path: Path, kind: str) -> _StorageFile:
    return {"mcap": _McapFile, "ros1": _Ros1File, "sqlite3": _Sqlite3File}[kind](path)


def _open_files(path: Path, paths: Sequence[Path]) -> Recording:
    for p in paths:
        if not p.is_file():
            raise ValueError(f"{p} is not a recording file" + (" (no such file)" if not p.exists() else ""))
    kinds = {p: _file_kind(p) for p in paths}
    if len(set(kinds.values())) > 1:
        raise ValueError(f"{path}: one recording's files are of one kind, not {sorted(set(kinds.values()))}")
    files: list[_StorageFile] = []
    try:
        for p in paths:
            files.append(_open_storage(p, kinds[p]))
    except BaseException:
        for f in files:
            f.close()
        raise
    return Recording(path, _KIND_FORMATS[kinds[paths[0]]], files, [])


def open_recording(path: Path | str | Sequence[Path | str]) -> Recording:
    """The recording at ``path``: an ``.mcap`` file, a rosbag2 directory or one of its storage
    files (``.mcap`` reads as format "mcap", ``.db3`` as "rosbag2"), a ROS 1 ``.bag``, or a list
    of split files (or a directory of split ``.bag`` files) read as one. ValueError for a path
    that is no recording."""
    if not isinstance(path, str | os.PathLike):
        paths = [Path(p) for p in path]
        if not paths:
            raise ValueError("open_recording needs at least one path")
        return _open_files(paths[0], paths)
    path = Path(path)
    if not path.exists():
        raise ValueError(f"{path} is not a recording: no such file or directory")
    if not path.is_dir():
        return _open_files(path, [path])
    if (bags := sorted(path.glob("*.bag"))) and not (path / "metadata.yaml").exists():
        return _open_files(path, bags)
    if (path / "metadata.yaml").exists() or any(p.suffix in (".mcap", ".db3") for p in path.iterdir()):
        files, notes = _open_rosbag2(path)
        return Recording(path, "rosbag2", files, notes)
    raise ValueError(f"{path} is not a recording: a directory without metadata.yaml, .bag, .mcap or .db3 files")
