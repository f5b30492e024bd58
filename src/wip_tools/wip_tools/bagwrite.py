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
* The storage files themselves (MCAP written unbuffered, every write whole or an error)
  are wip_tools.bagstorage's.
"""
from __future__ import annotations

import errno
import os
import sqlite3
from collections import defaultdict
from io import StringIO
from pathlib import Path

from rosbags.rosbag2 import Writer
from rosbags.rosbag2.metadata import dump_qos_v9
from ruamel.yaml import YAML

from .bagio import ROS_DISTRO, STORAGES, ensure_type
from .bagstorage import NO_TIME, McapStorage, Sqlite3Storage

COMPRESSIONS = ("zstd", "none")
EXTENSIONS = {"mcap": ".mcap", "sqlite3": ".db3"}
RESERVE_NAME = ".wip-record-reserve"
# Room kept for the summary and metadata.yaml: at least this, and twice what they need.
MIN_RESERVE = 256 * 1024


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
        self.file_start = NO_TIME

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
        self.file_start = NO_TIME
        if self.files and hasattr(self.storage, "prior_ratio"):
            self.storage.prior_ratio = self.last_ratio
        seen = set()
        for conn in self.connections:
            if conn.msgtype not in seen:
                seen.add(conn.msgtype)
                self.storage.add_msgtype(conn)
            self.storage.add_connection(conn, "")

    def split_due(self, timestamp: int) -> bool:
        if self.file_start == NO_TIME:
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
        self.min_timestamp, self.max_timestamp = (start, end) if end else (NO_TIME, 0)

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
