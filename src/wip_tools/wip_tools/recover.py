"""wip-bag-recover: rebuild a complete rosbag2 bag from one whose recorder was killed.

What a hard-killed wip-record (SIGKILL, power loss) leaves in the bag folder:
* MCAP: <bag>.mcap with the header and every chunk made durable by the recorder's last
  flush (wip-record flushes every --flush-period s), possibly a torn last record, and no
  summary, footer or metadata.yaml. Tools that need the summary (rosbags' reader) refuse it.
* sqlite3: <bag>.db3 holding every transaction committed at the recorder's last flush
  (sqlite rolls a torn transaction back when the file is next opened), without the
  metadata row and without metadata.yaml.

A split bag (<bag>_0.mcap, <bag>_1.mcap, ...) is read file by file in their order; the
last one is the one that can be torn. This command reads what is there — MCAP by a
record-by-record scan that stops at the first incomplete record; sqlite3 by its tables —
and writes a new, complete bag (storage file with summary/index, metadata.yaml with
counts, times, type hashes and the offered QoS profiles) to --output (default:
<bag>.recovered). The damaged bag is left as it was.
"""
from __future__ import annotations

import argparse
import re
import sqlite3
import struct
import sys
from dataclasses import dataclass, field
from pathlib import Path

from wip_core.harness.cli import EXIT_CODES, output_folder
from wip_core.params import ParameterError

MCAP_MAGIC = b"\x89MCAP0\r\n"
OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_FOOTER, OP_DATA_END = (0x03, 0x04, 0x05, 0x06,
                                                                       0x02, 0x0F)


@dataclass
class Topic:
    name: str
    msgtype: str
    msgdef: str
    qos: str                      # offered_qos_profiles as the storage holds it (YAML)
    digest: str = ""
    serialization_format: str = "cdr"


@dataclass
class Salvage:
    storage: str
    topics: dict[int, Topic] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)  # (topic id, ns, data)
    notes: list[str] = field(default_factory=list)


def _u16(b, o):
    return struct.unpack_from("<H", b, o)[0], o + 2


def _u32(b, o):
    return struct.unpack_from("<I", b, o)[0], o + 4


def _u64(b, o):
    return struct.unpack_from("<Q", b, o)[0], o + 8


def _str(b, o):
    n, o = _u32(b, o)
    if o + n > len(b):
        raise ValueError("string past record end")
    return bytes(b[o:o + n]).decode("utf-8"), o + n


def _records(buf: bytes, start: int, notes: list, where: str):
    """(opcode, body) of each complete record from start; stops at a torn one."""
    o = start
    while o < len(buf):
        if o + 9 > len(buf):
            notes.append(f"{where}: torn record header at byte {o} (dropped)")
            return
        op = buf[o]
        n = struct.unpack_from("<Q", buf, o + 1)[0]
        if o + 9 + n > len(buf):
            notes.append(f"{where}: torn record (opcode 0x{op:02x}) at byte {o} (dropped)")
            return
        yield op, memoryview(buf)[o + 9:o + 9 + n]
        o += 9 + n


def _mcap_inner(op, body, sal: Salvage, schemas: dict, channels: dict) -> None:
    if op == OP_SCHEMA:
        sid, o = _u16(body, 0)
        name, o = _str(body, o)
        enc, o = _str(body, o)
        n, o = _u32(body, o)
        schemas[sid] = (name, enc, bytes(body[o:o + n]).decode("utf-8"))
    elif op == OP_CHANNEL:
        cid, o = _u16(body, 0)
        sid, o = _u16(body, o)
        topic, o = _str(body, o)
        enc, o = _str(body, o)
        mlen, o = _u32(body, o)
        end = o + mlen
        meta = {}
        while o < end:
            k, o = _str(body, o)
            v, o = _str(body, o)
            meta[k] = v
        name, _senc, data = schemas[sid]
        channels[cid] = sid
        sal.topics[cid] = Topic(topic, name, data, meta.get("offered_qos_profiles", ""),
                                meta.get("topic_type_hash", ""), serialization_format=enc)
    elif op == OP_MESSAGE:
        cid, o = _u16(body, 0)
        _seq, o = _u32(body, o)
        log_time, o = _u64(body, o)
        _pub, o = _u64(body, o)
        if cid not in sal.topics:
            raise ValueError(f"message on unknown channel {cid}")
        sal.messages.append((cid, log_time, bytes(body[o:])))


def salvage_mcap(path: Path) -> Salvage:
    sal = Salvage("mcap")
    buf = path.read_bytes()
    if not buf.startswith(MCAP_MAGIC):
        raise ValueError(f"{path}: not an MCAP file (bad magic)")
    schemas: dict = {}
    channels: dict = {}
    for op, body in _records(buf, len(MCAP_MAGIC), sal.notes, path.name):
        if op in (OP_DATA_END, OP_FOOTER):
            break
        if op == OP_CHUNK:
            _t0, o = _u64(body, 0)
            _t1, o = _u64(body, o)
            size, o = _u64(body, o)
            _crc, o = _u32(body, o)
            comp, o = _str(body, o)
            n, o = _u64(body, o)
            data = bytes(body[o:o + n])
            if comp == "zstd":
                from backports import zstd
                data = zstd.decompress(data)
            elif comp:
                raise ValueError(f"{path}: chunk compression {comp!r} not supported")
            for iop, ibody in _records(data, 0, sal.notes, f"{path.name} chunk"):
                _mcap_inner(iop, ibody, sal, schemas, channels)
        else:
            _mcap_inner(op, body, sal, schemas, channels)
    return sal


def salvage_sqlite3(path: Path) -> Salvage:
    sal = Salvage("sqlite3")
    # Opening read-write lets sqlite roll back a hot journal left by the killed writer.
    con = sqlite3.connect(f"file:{path}", uri=True)
    try:
        defs = {}
        try:
            for t, enc, data in con.execute(
                    "SELECT topic_type, encoding, encoded_message_definition "
                    "FROM message_definitions"):
                defs[t] = data
        except sqlite3.OperationalError:
            sal.notes.append("no message_definitions table (old schema)")
        for tid, name, typ, fmt, qos, digest in con.execute(
                "SELECT id, name, type, serialization_format, offered_qos_profiles, "
                "type_description_hash FROM topics"):
            sal.topics[tid] = Topic(name, typ, defs.get(typ, ""), qos, digest, fmt)
        for tid, ts, data in con.execute(
                "SELECT topic_id, timestamp, data FROM messages ORDER BY id"):
            sal.messages.append((tid, ts, bytes(data)))
    finally:
        con.close()
    return sal


def _file_index(path: Path) -> tuple:
    """Sort key of a bag's files: rosbag2 numbers them <bag>_0, <bag>_1, ..."""
    m = re.search(r"_(\d+)$", path.stem)
    return (int(m.group(1)) if m else -1, path.name)


def find_storage(bag: Path) -> tuple[str, list[Path]]:
    """Return the storage of bag and its files in their order (a split bag has several)."""
    mcaps = sorted(bag.glob("*.mcap"), key=_file_index)
    dbs = sorted(bag.glob("*.db3"), key=_file_index)
    if bool(mcaps) == bool(dbs):
        raise ValueError(f"{bag}: expected .mcap or .db3 files (one storage), found "
                         f"{[p.name for p in mcaps + dbs]}")
    return ("mcap", mcaps) if mcaps else ("sqlite3", dbs)


def salvage_files(kind: str, paths: list[Path]) -> Salvage:
    """Salvage each file of a (split) bag and merge them, topics by name."""
    sal = Salvage(kind)
    by_name: dict[str, int] = {}
    for path in paths:
        part = salvage_mcap(path) if kind == "mcap" else salvage_sqlite3(path)
        ids = {}
        for tid, t in part.topics.items():
            if t.name not in by_name:
                by_name[t.name] = len(by_name) + 1
                sal.topics[by_name[t.name]] = t
            ids[tid] = by_name[t.name]
        sal.messages.extend((ids[tid], ts, data) for tid, ts, data in part.messages)
        sal.notes.extend(part.notes)
    return sal


def recover(bag: Path, out: Path, storage: str | None = None) -> tuple[Salvage, dict[str, int]]:
    """Salvage bag and write the complete bag out; returns (salvage, per-topic counts)."""
    from rosbags.rosbag2.metadata import parse_qos

    from .bagio import ensure_type, typestore
    from .bagwrite import CrashSafeWriter

    kind, paths = find_storage(bag)
    sal = salvage_files(kind, paths)
    w = CrashSafeWriter(out, storage or kind)
    ids = {}
    try:
        for tid, t in sorted(sal.topics.items()):
            try:
                qos = parse_qos(t.qos) if t.qos else []
            except Exception as e:  # noqa: BLE001 - unreadable QoS is reported, not fatal
                sal.notes.append(f"{t.name}: unreadable offered_qos_profiles ({e}); none kept")
                qos = []
            conn_kw = {}
            try:
                ensure_type(t.msgtype)
            except LookupError:
                # Not in the typestore: keep the stored definition; hash as stored.
                conn_kw = {"msgdef": t.msgdef, "rihs01": t.digest or "RIHS01_" + "0" * 64}
            if conn_kw:
                w.connections[t.name] = w.writer.add_connection(
                    t.name, t.msgtype, offered_qos_profiles=qos, **conn_kw)
                w.counts[t.name] = 0
            else:
                w.connections[t.name] = w.writer.add_connection(
                    t.name, t.msgtype, typestore=typestore(), offered_qos_profiles=qos)
                w.counts[t.name] = 0
            ids[tid] = t.name
        for tid, ts, data in sal.messages:
            w.write(ids[tid], ts, data)
    except BaseException:
        w.writer.abort()
        raise
    w.close()
    return sal, dict(w.counts)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="wip-bag-recover", description=__doc__, epilog=EXIT_CODES,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bag", help="bag folder left by a killed recorder")
    ap.add_argument("-o", "--output", default=None, help="new bag folder (default: BAG.recovered)")
    ap.add_argument("-s", "--storage", default=None, choices=("mcap", "sqlite3"),
                    help="storage of the new bag (default: that of the damaged one)")
    ap.add_argument("--force", action="store_true",
                    help="rebuild even if the bag has a metadata.yaml")
    args = ap.parse_args(argv)
    bag = Path(args.bag)
    out = Path(args.output) if args.output else bag.with_name(bag.name + ".recovered")
    if not bag.is_dir():
        print(f"wip-bag-recover: {bag} is not a bag folder", file=sys.stderr)
        return 2
    if (bag / "metadata.yaml").exists() and not args.force:
        print(f"wip-bag-recover: {bag} has metadata.yaml: it was closed properly "
              "(use --force to rebuild anyway)")
        return 0
    if out.exists():
        print(f"wip-bag-recover: {out} exists already; not overwriting", file=sys.stderr)
        return 2
    try:
        output_folder(str(out), "wip-bag-recover", "--output")
    except ParameterError as e:
        print(f"wip-bag-recover: {e}", file=sys.stderr)
        return 2
    try:
        sal, counts = recover(bag, out, args.storage)
    except (ValueError, OSError, sqlite3.DatabaseError) as e:
        print(f"wip-bag-recover: {e}", file=sys.stderr)
        return 2
    print(f"wip-bag-recover: {bag} ({sal.storage}) -> {out}: {len(sal.messages)} messages")
    for name, n in sorted(counts.items()):
        print(f"  {name}: {n}")
    for note in sal.notes:
        print(f"  note: {note}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
