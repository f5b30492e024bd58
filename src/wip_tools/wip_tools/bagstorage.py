"""The storage files of a bag as rosbag2 Jazzy writes them (on rosbags 0.11's writers).

* ``McapStorage``: rosbags' MCAP writer with rosbag2's file name (``<bag>_<n>.mcap``), the
  channel metadata rosbag2 writes (``offered_qos_profiles`` as rosbag2 dumps it,
  ``topic_type_hash``), the ``rosbag2`` metadata record with ``ROS_DISTRO``, zstd chunks
  if asked; it knows what it has committed (chunks written whole) and can go back to it
  after a failed write (``salvage``).
* ``Sqlite3Storage``: the same for sqlite3 (``<bag>_<n>.db3``); committed is what the last
  transaction commit holds.
* ``_File``: the MCAP file, unbuffered, whose write writes every byte or raises: a short
  write (the last bytes before ENOSPC) must not pass unnoticed, and no buffered tail may be
  written after the cut.
"""
from __future__ import annotations

import errno
import os
import sqlite3
from collections import defaultdict
from io import BytesIO
from pathlib import Path

from rosbags.rosbag2 import storage_mcap as _mcap
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

from .bagio import ROS_DISTRO, dump_qos, yaml_with_distro

NO_TIME = 2**63 - 1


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
        self.chunk = _mcap.PendingChunk(NO_TIME, 0, BytesIO(), defaultdict(list))
        self.compression = "zstd" if compress else ""
        self.compressor = _mcap.zstd.compress if compress else (lambda x: x)
        self.message_start_time = NO_TIME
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
        self.chunk = _mcap.PendingChunk(NO_TIME, 0, BytesIO(), defaultdict(list))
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
        self.times = [NO_TIME, 0]
        self.good = ({}, NO_TIME, 0)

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
