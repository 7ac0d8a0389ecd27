"""Recovery: a complete bag from what a killed recorder left (complete MCAP chunks, read
with the ``mcap`` library; committed sqlite3 rows)."""

from __future__ import annotations

import json
import shutil
import sqlite3
import struct
import tempfile
from dataclasses import dataclass
from pathlib import Path

from .base import RUN_FILE, STORAGE_SUFFIXES, BagError
from .writer import BagWriter

MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass
class Recovery:
    path: Path
    storage: str
    messages: int
    per_topic: dict[str, int]
    last_stamp_ns: int


def recover(path: Path) -> Recovery:
    """Rebuild a complete bag from what a killed recorder left in ``path`` (in place)."""
    path = Path(path)
    if path.is_file() and path.suffix in STORAGE_SUFFIXES:  # what `bag info` names
        path = path.parent
    if not path.is_dir():
        raise BagError(f"{path}: no such bag directory")
    mcaps, dbs = sorted(path.glob("*.mcap")), sorted(path.glob("*.db3"))
    if not mcaps and not dbs:
        raise BagError(f"{path}: no .mcap or .db3 storage file to recover")
    storage = "mcap" if mcaps else "sqlite3"
    src = (mcaps or dbs)[0]
    if storage == "mcap":
        channels, messages = _salvage_mcap(src)
    else:
        channels, messages = _salvage_sqlite(src)
    if not messages:
        raise BagError(f"{src}: no complete message to recover")
    run = {}
    if (path / RUN_FILE).exists():
        try:
            run = json.loads((path / RUN_FILE).read_text())
        except (OSError, json.JSONDecodeError):
            run = {}
    tmp = Path(tempfile.mkdtemp(prefix="ehfls-recover-", dir=path.parent)) / path.name
    per_topic: dict[str, int] = {}
    with BagWriter(tmp, storage, run) as w:
        for cid, (topic, msgtype) in channels.items():
            w.add_topic(topic, msgtype)
            per_topic[topic] = 0
            del cid
        for cid, ts, data in messages:
            topic = channels[cid][0]
            w.write(topic, ts, data)
            per_topic[topic] += 1
    broken = path / "broken"
    broken.mkdir(exist_ok=True)
    for f in list(path.iterdir()):
        if f.name != "broken":
            shutil.move(str(f), str(broken / f.name))
    for f in tmp.iterdir():
        new = f.name.replace(tmp.name, path.name) if f.suffix in STORAGE_SUFFIXES else f.name
        shutil.move(str(f), str(path / new))
    shutil.rmtree(tmp.parent, ignore_errors=True)
    _fix_metadata_paths(path)
    last = max(ts for _, ts, _ in messages)
    return Recovery(path, storage, len(messages), per_topic, last)


def _fix_metadata_paths(path: Path) -> None:
    import yaml

    meta = path / "metadata.yaml"
    data = yaml.safe_load(meta.read_text())
    info = data["rosbag2_bagfile_information"]
    files = sorted(p.name for p in path.iterdir() if p.suffix in STORAGE_SUFFIXES)
    info["relative_file_paths"] = files
    for f in info.get("files", []):
        f["path"] = files[0]
    meta.write_text(yaml.safe_dump(data, sort_keys=False))


def _salvage_mcap(src: Path) -> tuple[dict[int, tuple[str, str]], list[tuple[int, int, bytes]]]:
    """Channels and messages of every complete record of a (possibly truncated) MCAP file:
    the stream reader yields each chunk's records once the whole chunk is read, and stops
    with an error at the truncated tail."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    channels: dict[int, tuple[str, str]] = {}
    schemas: dict[int, str] = {}
    messages: list[tuple[int, int, bytes]] = []
    with open(src, "rb") as f:
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise BagError(f"{src}: not an MCAP file")
        f.seek(0)
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    channels[record.id] = (record.topic, schemas.get(record.schema_id, ""))
                elif isinstance(record, Message):
                    messages.append((record.channel_id, record.log_time, bytes(record.data)))
        except (McapError, EOFError, ValueError, OSError, struct.error):
            # the truncated tail (cut in a record's fixed fields: struct.error); everything
            # before it is complete
            pass
    return channels, [m for m in messages if m[0] in channels]


def _salvage_sqlite(src: Path) -> tuple[dict[int, tuple[str, str]], list[tuple[int, int, bytes]]]:
    try:
        con = sqlite3.connect(f"file:{src}?mode=ro", uri=True)
        topics = {row[0]: (row[1], row[2]) for row in
                  con.execute("SELECT id, name, type FROM topics")}
        msgs = [(r[0], r[1], bytes(r[2])) for r in
                con.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY id")]
        con.close()
    except sqlite3.Error as exc:
        raise BagError(f"{src}: not a readable sqlite3 bag ({exc})") from None
    return topics, msgs
