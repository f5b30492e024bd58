"""Writing a rosbag2 bag as rosbag2 Jazzy does, split, compressed, durable, and survivable.

* Files are named as rosbag2 names them, ``<bag>_0.mcap``, ``<bag>_1.mcap``, ... (``.db3``
  for sqlite3). With ``max_bag_size`` (bytes) or ``max_bag_duration`` (ns) a new file is
  started before the message that would go past the limit (rosbag2's ``--max-bag-size`` /
  ``--max-bag-duration``); each file is complete (summary, footer) when the next begins, and
  ``metadata.yaml`` lists every file with its start, duration and message count.
* MCAP chunks are zstd-compressed by default, as ``ros2 bag record -s mcap`` writes them
  (the mcap writer's default); the bag's own ``compression_mode`` stays empty, as rosbag2's
  chunk compression is storage-internal. sqlite3 is not compressed.
* ``flush`` makes what is written durable (a hard kill loses at most the time since): it
  closes the pending MCAP chunk and fsyncs, or commits the sqlite3 transaction.
* A failed write (ENOSPC, EIO, the file or folder removed) raises ``WriteFailed`` at the
  write, flush or close that meets it. ``close`` then leaves a valid bag of what was made
  durable before: the torn tail of the MCAP file is cut off (or the sqlite3 transaction
  rolled back), the summary and ``metadata.yaml`` are written with the counts of what is
  kept. Room for them is held by a reserve file in the bag folder (freed at close), so a
  full disk does not also take the summary. The pending chunk is what is lost.
* The MCAP file is written unbuffered through ``_File``, whose writes either write every
  byte or raise: a short write (the last bytes before ENOSPC) must not pass unnoticed, and
  no buffered tail may be written after the cut.
"""
from __future__ import annotations

import errno
import os
import sqlite3
from collections import defaultdict
from io import BytesIO, StringIO
from pathlib import Path

from rosbags.rosbag2 import Writer
from rosbags.rosbag2 import storage_mcap as _mcap
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer
from ruamel.yaml import YAML

from .bagio import ROS_DISTRO, STORAGES, yaml_with_distro, dump_qos, ensure_type

COMPRESSIONS = ("zstd", "none")
EXTENSIONS = {"mcap": ".mcap", "sqlite3": ".db3"}
RESERVE_NAME = ".wip-record-reserve"
# Room kept for the summary and metadata.yaml: at least this, and twice what they need.
MIN_RESERVE = 256 * 1024
_NO_TIME = 2**63 - 1


class WriteFailed(OSError):
    """Writing the bag failed; ``cause`` says why in one phrase."""

    def __init__(self, path: Path, cause: str):
        super().__init__(f"{path}: {cause}")
        self.path = path
        self.cause = cause


def describe(e: BaseException) -> str:
    """One phrase for a failed write: 'No space left on device (ENOSPC)', ..."""
    if isinstance(e, OSError) and e.errno:
        name = errno.errorcode.get(e.errno, str(e.errno))
        return f"{os.strerror(e.errno)} ({name})"
    if isinstance(e, sqlite3.Error):
        return f"sqlite3: {e}"
    return str(e) or type(e).__name__


class _File:
    """Unbuffered binary file whose write writes every byte or raises."""

    def __init__(self, path: Path):
        self.f = open(path, "xb", buffering=0)     # noqa: SIM115 - closed by close()

    def write(self, data) -> int:
        mv = memoryview(data).cast("B")
        total = len(mv)
        while mv:
            n = self.f.write(mv)
            if not n:
                raise OSError(errno.EIO, os.strerror(errno.EIO))
            mv = mv[n:]
        return total

    def tell(self) -> int:
        return self.f.tell()

    def fileno(self) -> int:
        return self.f.fileno()

    def flush(self) -> None:
        pass

    def sync(self) -> None:
        os.fsync(self.f.fileno())

    def cut(self, size: int) -> None:
        os.ftruncate(self.f.fileno(), size)
        self.f.seek(size)

    def close(self) -> None:
        self.f.close()


class McapStorage(_mcap.McapWriter):
    """rosbags' MCAP writer: rosbag2's file name, channel and bag metadata; zstd chunks."""

    def __init__(self, path: Path, compress: bool):
        # As rosbags' McapWriter.__init__, but for the file name (rosbag2: <bag>_<n>.mcap)
        # and the file object.
        self.path = path
        self.bio = _File(path)
        self.bio.write(b"\x89MCAP0\r\n")
        rec = BytesIO()
        _mcap.write_string(rec, "ros2")
        _mcap.write_string(rec, f"rosbags-{_mcap.version('rosbags')}")
        _mcap.write_record(self.bio, 0x01, rec)
        self.schemas = []
        self.channels = []
        self.chunks = []
        self.chunk = _mcap.PendingChunk(_NO_TIME, 0, BytesIO(), defaultdict(list))
        self.compression = "zstd" if compress else ""
        self.compressor = _mcap.zstd.compress if compress else (lambda x: x)
        self.message_start_time = _NO_TIME
        self.message_end_time = 0
        self.channel_stats: dict[int, int] = {}
        self.raw_bytes = self.disk_bytes = 0
        self.prior_ratio = 1.0
        self._commit()

    def _commit(self) -> None:
        self.good_end = self.bio.tell()
        self.good = (dict(self.channel_stats), self.message_start_time, self.message_end_time)

    def close_chunk(self) -> None:
        raw, before = self.chunk.bio.tell(), self.bio.tell()
        super().close_chunk()
        self.raw_bytes += raw
        self.disk_bytes += self.bio.tell() - before
        self._commit()

    def commit(self) -> None:
        if self.chunk.msgs or self.chunk.bio.tell():
            self.close_chunk()
        self.bio.sync()

    def ratio(self) -> float:
        """Bytes on disk per byte of chunk content so far (the compression achieved)."""
        return self.disk_bytes / self.raw_bytes if self.raw_bytes else self.prior_ratio

    def size(self) -> int:
        """Return the file's size once the pending chunk is written (at the compression so far)."""
        return self.bio.tell() + int(self.chunk.bio.tell() * self.ratio())

    def committed(self) -> tuple[dict[int, int], int, int]:
        return self.good

    def salvage(self) -> None:
        """Drop what was not committed (the pending chunk, a torn tail); closeable after."""
        self.chunk = _mcap.PendingChunk(_NO_TIME, 0, BytesIO(), defaultdict(list))
        stats, self.message_start_time, self.message_end_time = self.good
        self.channel_stats = dict(stats)
        for cid in (c.id for c in self.channels):
            self.channel_stats.setdefault(cid, 0)
        self.bio.cut(self.good_end)

    def summary_bytes(self) -> int:
        return (sum(len(s.data) + len(s.name) + 40 for s in self.schemas)
                + sum(len(c.metadata) + len(c.topic) + len(c.schema) + 40 for c in self.channels)
                + sum(c.tell() + 9 for c in self.chunks) + 4096)

    def add_connection(self, connection, offered_qos_profiles: str) -> None:
        meta = BytesIO()
        for key, value in (("offered_qos_profiles", dump_qos(connection.ext.offered_qos_profiles)),
                           ("topic_type_hash", connection.digest)):
            _mcap.write_string(meta, key)
            _mcap.write_string(meta, value)
        self.channels.append(_mcap.Channel(connection.id, connection.msgtype, connection.topic,
                                           connection.ext.serialization_format, meta.getvalue()))
        self.channel_stats[connection.id] = 0
        _mcap.write_channel(self.chunk.bio, self.channels[-1], self.schemas)

    def close(self, version: int, metadata: str) -> None:
        """Close as rosbags 0.11's McapWriter.close does, but for the 'rosbag2' metadata record.

        rosbags puts only serialized_metadata (with ros_distro "rosbags") in it. This record
        holds ROS_DISTRO (the key rosbag2's MCAP plugin has written since Iron, rosbag2 0.22
        / 0.24) and serialized_metadata (added in rosbag2 0.25, i.e. Jazzy), with ros_distro
        jazzy. The rest (data end, summary, summary offsets, footer) is rosbags' layout.
        """
        w = _mcap
        if self.chunk.bio.tell():
            self.close_chunk()

        metadata_start = self.bio.tell()
        rec = BytesIO()
        w.write_string(rec, "rosbag2")
        sub = BytesIO()
        for key, value in (("ROS_DISTRO", ROS_DISTRO),
                           ("serialized_metadata", yaml_with_distro(metadata).strip())):
            w.write_string(sub, key)
            w.write_string(sub, value)
        w.write_uint32(rec, sub.tell())
        rec.write(sub.getbuffer())
        w.write_record(self.bio, 0x0C, rec)
        metadata_end = self.bio.tell()

        rec = BytesIO()
        w.write_uint32(rec, 0)
        w.write_record(self.bio, 0x0F, rec)                  # data end

        schema_start = self.bio.tell()
        for schema in self.schemas:
            w.write_schema(self.bio, schema)
        channel_start = self.bio.tell()
        for channel in self.channels:
            w.write_channel(self.bio, channel, self.schemas)
        chunk_start = self.bio.tell()
        for chunk in self.chunks:
            w.write_record(self.bio, 0x08, chunk)             # chunk indexes

        metadata_index_start = self.bio.tell()
        rec = BytesIO()
        w.write_uint64(rec, metadata_start)
        w.write_uint64(rec, metadata_end - metadata_start)
        w.write_string(rec, "rosbag2")
        w.write_record(self.bio, 0x0D, rec)

        statistics_start = self.bio.tell()
        rec = BytesIO()
        w.write_uint64(rec, sum(self.channel_stats.values()))
        w.write_uint16(rec, len(self.schemas))
        w.write_uint32(rec, len(self.channels))
        w.write_uint32(rec, 0)                                # attachments
        w.write_uint32(rec, 1)                                # metadata records
        w.write_uint32(rec, len(self.chunks))
        w.write_uint64(rec, self.message_start_time if self.chunks else 0)
        w.write_uint64(rec, self.message_end_time)
        w.write_uint32(rec, len(self.channel_stats) * 10)
        for cid, count in sorted(self.channel_stats.items()):
            w.write_uint16(rec, cid)
            w.write_uint64(rec, count)
        w.write_record(self.bio, 0x0B, rec)

        summary_offset_start = self.bio.tell()
        for opcode, start, end in ((0x03, schema_start, channel_start),
                                   (0x04, channel_start, chunk_start),
                                   (0x08, chunk_start, metadata_index_start),
                                   (0x0D, metadata_index_start, statistics_start),
                                   (0x0B, statistics_start, summary_offset_start)):
            if start != end or opcode in (0x0D, 0x0B):
                rec = BytesIO()
                rec.write(bytes([opcode]))
                w.write_uint64(rec, start)
                w.write_uint64(rec, end - start)
                w.write_record(self.bio, 0x0E, rec)

        rec = BytesIO()
        w.write_uint64(rec, schema_start)
        w.write_uint64(rec, summary_offset_start)
        w.write_uint32(rec, 0)
        w.write_record(self.bio, 0x02, rec)                   # footer
        self.bio.write(b"\x89MCAP0\r\n")                     # magic
        self.bio.sync()
        self.bio.close()


class Sqlite3Storage(Sqlite3Writer):
    """rosbags' sqlite3 writer: rosbag2's file name, ros_distro and offered profiles."""

    def __init__(self, path: Path, compress: bool):
        # As rosbags' Sqlite3Writer.__init__, but for the file name (rosbag2: <bag>_<n>.db3).
        self.path = path
        self.conn = sqlite3.connect(f"file:{self.path}", uri=True)
        self.conn.executescript(self.SQLITE_SCHEMA)
        self.cursor = self.conn.cursor()
        self.cursor.execute("UPDATE schema SET ros_distro = ?", (ROS_DISTRO,))
        self.counts: dict[int, int] = defaultdict(int)
        self.times = [_NO_TIME, 0]
        self.good = ({}, _NO_TIME, 0)

    def add_connection(self, connection, offered_qos_profiles: str) -> None:
        super().add_connection(connection, dump_qos(connection.ext.offered_qos_profiles))

    def write(self, connection, timestamp: int, data) -> None:
        super().write(connection, timestamp, data)
        self.counts[connection.id] += 1
        self.times = [min(self.times[0], timestamp), max(self.times[1], timestamp)]

    def commit(self) -> None:
        self.conn.commit()
        self.good = (dict(self.counts), *self.times)

    def size(self) -> int:
        return os.path.getsize(self.path)

    def committed(self) -> tuple[dict[int, int], int, int]:
        return self.good

    def salvage(self) -> None:
        self.conn.rollback()
        self.counts = defaultdict(int, self.good[0])
        self.times = [self.good[1], self.good[2]]

    def summary_bytes(self) -> int:
        return 16384

    def close(self, version: int, metadata: str) -> None:
        super().close(version, yaml_with_distro(metadata).strip())


class Rosbag2Writer(Writer):
    """rosbags' rosbag2 writer with rosbag2's file names, split files and zstd MCAP chunks."""

    STORAGE_CLASSES = {"mcap": McapStorage, "sqlite3": Sqlite3Storage}

    def __init__(self, path: Path, storage: str, compress: bool, max_bag_size: int = 0,
                 max_bag_duration_ns: int = 0):
        super().__init__(path, version=Writer.VERSION_LATEST, storage_plugin=STORAGES[storage])
        self.storage_name = storage
        self.compress = compress and storage == "mcap"
        self.max_bag_size = int(max_bag_size)
        self.max_bag_duration_ns = int(max_bag_duration_ns)
        self.files: list[dict] = []      # closed files: path, counts, start, end
        self.file_start = _NO_TIME

    def open(self) -> None:
        self.path.mkdir(mode=0o755, parents=True)
        self._open_file()

    def _open_file(self) -> None:
        name = f"{self.path.name}_{len(self.files)}{EXTENSIONS[self.storage_name]}"
        try:
            self.storage = self.STORAGE_CLASSES[self.storage_name](self.path / name,
                                                                   self.compress)
        except BaseException:
            (self.path / name).unlink(missing_ok=True)   # a torn header is no file of the bag
            raise
        self.file_start = _NO_TIME
        if self.files and hasattr(self.storage, "prior_ratio"):
            self.storage.prior_ratio = self.last_ratio
        seen = set()
        for conn in self.connections:
            if conn.msgtype not in seen:
                seen.add(conn.msgtype)
                self.storage.add_msgtype(conn)
            self.storage.add_connection(conn, "")

    def split_due(self, timestamp: int) -> bool:
        if self.file_start == _NO_TIME:
            return False
        st = self.storage
        if (self.max_bag_size and st.size() >= self.max_bag_size
                and getattr(st, "raw_bytes", 1) == 0):
            st.close_chunk()      # the first chunk tells how much compression shrinks them
        return bool((self.max_bag_size and st.size() >= self.max_bag_size)
                    or (self.max_bag_duration_ns
                        and timestamp - self.file_start >= self.max_bag_duration_ns))

    def write(self, connection, timestamp: int, data) -> None:
        if (self.max_bag_size or self.max_bag_duration_ns) and self.split_due(timestamp):
            self._close_file()
            self._open_file()
        super().write(connection, timestamp, data)
        self.file_start = min(self.file_start, timestamp)

    def _close_file(self) -> None:
        st = self.storage
        st.commit()
        self.last_ratio = st.ratio() if hasattr(st, "ratio") else 1.0
        counts, start, end = st.committed()
        st.close(self.version, self._dump(self.metadata()["rosbag2_bagfile_information"]))
        self.files.append({"path": st.path.name, "counts": counts, "start": start, "end": end})
        self.storage = None

    def kept(self) -> tuple[dict[int, int], int, int]:
        """Per connection id the messages in closed files and committed in the open one."""
        parts = [(f["counts"], f["start"], f["end"]) for f in self.files]
        if self.storage is not None:
            parts.append(self.storage.committed())
        counts: dict[int, int] = defaultdict(int)
        for c, _s, _e in parts:
            for cid, n in c.items():
                counts[cid] += n
        starts = [s for c, s, _e in parts if sum(c.values())]
        ends = [e for c, _s, e in parts if sum(c.values())]
        return dict(counts), min(starts, default=0), max(ends, default=0)

    def salvage(self) -> None:
        """After a failed write: keep what was committed, so that close writes a valid bag."""
        if self.storage is not None:
            self.storage.salvage()
        counts, start, end = self.kept()
        self.counts = {c.id: counts.get(c.id, 0) for c in self.connections}
        self.min_timestamp, self.max_timestamp = (start, end) if end else (_NO_TIME, 0)

    def metadata(self) -> dict:
        files = list(self.files)
        if self.storage is not None:
            counts, start, end = self.storage.committed()
            files.append({"path": self.storage.path.name, "counts": counts, "start": start,
                          "end": end})
        count = sum(self.counts.values())
        start = self.min_timestamp if count else 0
        return {"rosbag2_bagfile_information": {
            "version": self.version,
            "storage_identifier": self.storage_plugin.name.lower(),
            "relative_file_paths": [f["path"] for f in files],
            "duration": {"nanoseconds": max(0, self.max_timestamp - start) if count else 0},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {"topic_metadata": {
                    "name": x.topic,
                    "type": x.msgtype,
                    "serialization_format": x.ext.serialization_format,
                    "offered_qos_profiles": dump_qos_v9(x.ext.offered_qos_profiles),
                    "type_description_hash": x.digest},
                 "message_count": self.counts[x.id]}
                for x in self.connections],
            "compression_format": "",
            "compression_mode": "",
            "files": [{"path": f["path"],
                       "starting_time": {"nanoseconds_since_epoch":
                                         f["start"] if sum(f["counts"].values()) else 0},
                       "duration": {"nanoseconds": max(0, f["end"] - f["start"])
                                    if sum(f["counts"].values()) else 0},
                       "message_count": sum(f["counts"].values())} for f in files],
            "custom_data": self.custom_data or None,
            "ros_distro": ROS_DISTRO,
        }}

    @staticmethod
    def _dump(data: dict) -> str:
        y = YAML(typ="safe")
        y.default_flow_style = False
        out = StringIO()
        y.dump(data, out)
        return out.getvalue()

    def close(self) -> None:
        if self.storage is not None:
            self._close_file()
        text = self._dump(self.metadata())
        tmp = self.metapath.with_suffix(".yaml.tmp")
        tmp.write_text(text, "utf8")
        tmp.replace(self.metapath)


class CrashSafeWriter:
    """The bag a recorder writes: durable at every ``flush``, valid after a failed write."""

    def __init__(self, path: str | os.PathLike, storage: str = "mcap", compression: str = "zstd",
                 max_bag_size: int = 0, max_bag_duration: float = 0.0):
        if storage not in STORAGES:
            raise ValueError(f"storage {storage!r}: allowed {sorted(STORAGES)}")
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression {compression!r}: allowed {list(COMPRESSIONS)}")
        self.storage = storage
        self.path = Path(path)
        self.writer = Rosbag2Writer(self.path, storage, compression == "zstd", max_bag_size,
                                    int(round(max_bag_duration * 1e9)))
        self.reserve = self.path / RESERVE_NAME
        self.reserved = 0
        self.connections: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        self.closed = False
        self.failed: WriteFailed | None = None
        try:
            self.writer.open()
            self._keep_room()
        except OSError as e:
            raise self._fail(e) from e

    def _fail(self, e: BaseException) -> WriteFailed:
        if self.failed is None:
            self.failed = e if isinstance(e, WriteFailed) else WriteFailed(self.path, describe(e))
        return self.failed

    def _keep_room(self) -> None:
        """Hold room on the disk for the summary and metadata.yaml."""
        st = self.writer.storage
        need = max(MIN_RESERVE, 2 * (st.summary_bytes() + 4096 + 600 * len(self.connections)
                                     + 200 * len(self.writer.files)))
        if need <= self.reserved:
            return
        with open(self.reserve, "ab") as f:
            try:
                os.posix_fallocate(f.fileno(), 0, need)
            except OSError as e:
                if e.errno not in (errno.EOPNOTSUPP, errno.EINVAL):
                    raise
                f.write(b"\0" * (need - self.reserved))
            os.fsync(f.fileno())
        self.reserved = need

    def _check_file(self) -> None:
        st = self.writer.storage
        if isinstance(st, McapStorage) and os.fstat(st.bio.fileno()).st_nlink == 0:
            raise OSError(errno.ENOENT, "the bag file was removed")
        if not self.path.is_dir():
            raise OSError(errno.ENOENT, "the bag folder was removed")

    def add_topic(self, topic: str, msgtype: str, offered_qos=()) -> None:
        ts = ensure_type(msgtype)
        try:
            self.connections[topic] = self.writer.add_connection(
                topic, msgtype, typestore=ts, offered_qos_profiles=list(offered_qos))
        except (OSError, sqlite3.Error) as e:
            raise self._fail(e) from e
        self.counts[topic] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        if self.failed is not None:
            raise self.failed
        try:
            self.writer.write(self.connections[topic], int(timestamp_ns), data)
        except (OSError, sqlite3.Error) as e:
            raise self._fail(e) from e
        self.counts[topic] += 1

    def flush(self) -> None:
        """Make what is written durable; raise WriteFailed if that fails."""
        if self.failed is not None:
            raise self.failed
        if self.writer.storage is None:
            return
        try:
            self._check_file()
            self.writer.storage.commit()
            self._keep_room()
        except (OSError, sqlite3.Error) as e:
            raise self._fail(e) from e

    def kept(self) -> tuple[dict[str, int], int, int]:
        """Messages per topic that the bag holds durably, and their first and last time."""
        counts, start, end = self.writer.kept()
        return ({c.topic: counts.get(c.id, 0) for c in self.connections.values()}, start, end)

    def close(self) -> None:
        """Close the bag; after a failure, close what is kept. Raise WriteFailed on failure."""
        if self.closed:
            if self.failed is not None:
                raise self.failed
            return
        self.closed = True
        try:
            self.reserve.unlink(missing_ok=True)
        except OSError:
            pass
        if self.failed is None:
            try:
                self._check_file()
                self.writer.close()
                return
            except (OSError, sqlite3.Error) as e:
                self._fail(e)
        try:
            self.writer.salvage()
            self.writer.close()
            self.counts = self.kept()[0]
        except (OSError, sqlite3.Error) as e:
            self.failed.cause += f"; the bag could not be closed either: {describe(e)}"
        raise self.failed
