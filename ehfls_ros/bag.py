"""rosbag2 bags (format 9) written and read with the ``rosbags`` library; no ROS imports.

Writing keeps the serialized CDR exactly as received. To survive a SIGKILL the writer
closes and flushes an MCAP chunk (or commits the sqlite3 transaction) every ``flush_period``
seconds; ``recover()`` turns what a killed recorder left into a complete bag.
"""

from __future__ import annotations

import json
import shutil
import sqlite3
import struct
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .core.errors import EhflsError

# The experiment's topics (relative to the rig's namespace) and their types.
TOPIC_TYPES: dict[str, str] = {
    "force": "geometry_msgs/msg/WrenchStamped",
    "displacement": "sensor_msgs/msg/JointState",
    "pressure": "sensor_msgs/msg/FluidPressure",
    "disturbance/displacement": "sensor_msgs/msg/JointState",
    "reference": "geometry_msgs/msg/WrenchStamped",
    "valve_command": "geometry_msgs/msg/Vector3Stamped",
    "metrics": "diagnostic_msgs/msg/DiagnosticArray",
    "status": "diagnostic_msgs/msg/DiagnosticArray",
}
SIGNAL_TOPICS = ("force", "displacement", "pressure", "disturbance/displacement", "reference",
                 "valve_command")
RUN_FILE = "ehfls_run.json"  # the run's configuration, also kept beside the storage file
STORAGES = ("mcap", "sqlite3")


class BagError(EhflsError):
    """A bag cannot be written, read or recovered; the message names the file and the problem."""


def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


@dataclass
class QosInfo:
    reliability: str = "reliable"
    durability: str = "volatile"
    history: str = "keep_last"
    depth: int = 200


def _qos(info: QosInfo) -> Any:
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    never = QosTime(sec=0x7FFFFFFF, nsec=0xFFFFFFFF)
    return Qos(
        history={"keep_last": QosHistory.KEEP_LAST, "keep_all": QosHistory.KEEP_ALL}.get(
            info.history, QosHistory.KEEP_LAST),
        depth=info.depth,
        reliability={"reliable": QosReliability.RELIABLE,
                     "best_effort": QosReliability.BEST_EFFORT}.get(info.reliability,
                                                                    QosReliability.RELIABLE),
        durability={"transient_local": QosDurability.TRANSIENT_LOCAL,
                    "volatile": QosDurability.VOLATILE}.get(info.durability, QosDurability.VOLATILE),
        deadline=never, lifespan=never, liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=never, avoid_ros_namespace_conventions=False,
    )


class BagWriter:
    """A rosbag2 writer for raw CDR that stays recoverable (context manager)."""

    def __init__(self, path: Path, storage: str = "mcap", run_config: dict[str, Any] | None = None):
        from rosbags.rosbag2 import StoragePlugin, Writer

        if storage not in STORAGES:
            raise BagError(f"{path}: storage must be one of {', '.join(STORAGES)}, got {storage!r}")
        if path.exists():
            raise BagError(f"{path}: already exists (a bag is never overwritten)")
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self.path = path
        self.storage = storage
        self._writer = Writer(path, version=9, storage_plugin=plugin)
        self._typestore = _typestore()
        self._conns: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self.run_config = run_config or {}
        for key, value in self.run_config.items():
            self._writer.set_custom_data(f"ehfls.{key}", value if isinstance(value, str)
                                         else json.dumps(value))
        self._writer.open()
        (path / RUN_FILE).write_text(json.dumps(self.run_config, indent=1) + "\n")

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def add_topic(self, topic: str, msgtype: str, qos: list[QosInfo] | None = None) -> None:
        self._conns[topic] = self._writer.add_connection(
            topic, msgtype, typestore=self._typestore,
            offered_qos_profiles=[_qos(q) for q in (qos or [QosInfo()])])
        self.counts[topic] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        self._writer.write(self._conns[topic], timestamp_ns, data)
        self.counts[topic] += 1

    def flush(self) -> None:
        """Make everything written so far survive a SIGKILL (rosbags keeps no public API for
        this: the MCAP storage closes its pending chunk, sqlite3 commits)."""
        st = getattr(self._writer, "storage", None)
        if st is None:
            return
        if hasattr(st, "close_chunk"):
            if st.chunk.bio.tell():
                st.close_chunk()
            st.bio.flush()
        elif hasattr(st, "conn"):
            st.conn.commit()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None  # type: ignore[assignment]


# -- reading ------------------------------------------------------------------------------
@dataclass
class BagSignals:
    """Per-topic sample stamps and values (SI units) of one experiment bag."""

    path: Path
    config: dict[str, Any]
    stamps: dict[str, np.ndarray] = field(default_factory=dict)
    values: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    types: dict[str, str] = field(default_factory=dict)
    duration_ns: int = 0
    metrics_last: dict[str, str] = field(default_factory=dict)
    status: list[tuple[str, dict[str, str], str]] = field(default_factory=list)


def _open_reader(path: Path) -> Any:
    from rosbags.highlevel import AnyReader

    if not path.exists():
        raise BagError(f"{path}: no such bag")
    if not (path / "metadata.yaml").exists():
        raise BagError(f"{path}: not a rosbag2 bag (no metadata.yaml; a killed recording? "
                       f"try `ehfls bag recover {path}`)")
    try:
        reader = AnyReader([path], default_typestore=_typestore())
        reader.open()
    except Exception as exc:
        raise BagError(f"{path}: cannot open ({type(exc).__name__}: {exc})") from None
    return reader


def _extract(topic_rel: str, msg: Any) -> dict[str, float]:
    if topic_rel in ("force", "reference"):
        w = msg.wrench
        return {"value": w.force.x, "d1": w.torque.x, "d2": w.torque.y, "d3": w.torque.z}
    if topic_rel == "displacement":
        return {"position": msg.position[0], "velocity": msg.velocity[0]}
    if topic_rel == "pressure":
        return {"value": msg.fluid_pressure}
    if topic_rel == "disturbance/displacement":
        names = list(msg.name)
        i = names.index("disturbance_cylinder")
        j = names.index("disturbance_cylinder_true") if "disturbance_cylinder_true" in names else i
        return {"position": msg.position[i], "velocity": msg.velocity[i],
                "acceleration": msg.effort[i], "true_position": msg.position[j],
                "true_velocity": msg.velocity[j], "true_acceleration": msg.effort[j]}
    if topic_rel == "valve_command":
        return {"value": msg.vector.x}
    return {}


def read_signals(path: Path, namespace: str | None = None) -> BagSignals:
    """Read an experiment bag: values keyed by topic (relative to the rig's namespace)."""
    path = Path(path)
    reader = _open_reader(path)
    try:
        config = _config_from(path, custom_data(path))
        ns = namespace if namespace is not None else config.get(
            "namespace", _namespace_of(c.topic for c in reader.connections))
        prefix = ns.rstrip("/") + "/"
        out = BagSignals(path=path, config=config)
        wanted = {}
        for c in reader.connections:
            if not c.topic.startswith(prefix):
                continue
            rel = c.topic[len(prefix):]
            if rel not in TOPIC_TYPES:
                continue
            if c.msgtype != TOPIC_TYPES[rel]:
                raise BagError(f"{path}: topic {c.topic} has type {c.msgtype}, expected "
                               f"{TOPIC_TYPES[rel]}")
            wanted[c.id] = rel
            out.types[rel] = c.msgtype
        if not wanted:
            raise BagError(f"{path}: no ehfls topics under {ns} (topics: "
                           f"{', '.join(sorted({c.topic for c in reader.connections})) or 'none'})")
        rows: dict[str, list[tuple[int, dict[str, float]]]] = {rel: [] for rel in wanted.values()}
        conns = [c for c in reader.connections if c.id in wanted]
        metrics_count = 0
        for conn, _ts, raw in reader.messages(connections=conns):
            rel = wanted[conn.id]
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as exc:
                raise BagError(f"{path}: a {conn.topic} message does not deserialize "
                               f"({type(exc).__name__})") from None
            if rel == "status":
                for st in msg.status:
                    out.status.append((conn.topic, {kv.key: kv.value for kv in st.values},
                                       st.message))
                continue
            if rel == "metrics":
                metrics_count += 1
                for st in msg.status:
                    out.metrics_last = {kv.key: kv.value for kv in st.values}
                continue
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            rows[rel].append((stamp, _extract(rel, msg)))
        out.duration_ns = int(reader.duration)
    except BagError:
        raise
    except Exception as exc:
        raise BagError(f"{path}: cannot read ({type(exc).__name__}: {exc})") from None
    finally:
        reader.close()
    for rel, items in rows.items():
        out.counts[rel] = len(items)
        if rel == "metrics":
            out.counts[rel] = metrics_count
            continue
        if rel == "status":
            out.counts[rel] = len(out.status)
            continue
        items.sort(key=lambda r: r[0])
        out.stamps[rel] = np.array([r[0] for r in items], dtype=np.int64)
        keys = items[0][1].keys() if items else []
        out.values[rel] = {k: np.array([r[1][k] for r in items]) for k in keys}
    return out


def custom_data(path: Path) -> dict[str, str]:
    import yaml

    try:
        meta = yaml.safe_load((path / "metadata.yaml").read_text())
        data = meta["rosbag2_bagfile_information"].get("custom_data") or {}
    except (OSError, KeyError, TypeError, yaml.YAMLError):
        return {}
    return {str(k): str(v) for k, v in data.items()}


def _namespace_of(topics: Iterable[str]) -> str:
    """The one namespace the rig's topics are under in a bag that does not say it (recorded
    by another tool); /ehfls if none or several."""
    found = set()
    for topic in topics:
        rels = [rel for rel in TOPIC_TYPES if topic.endswith("/" + rel)]
        if rels:  # the longest: disturbance/displacement, not displacement
            found.add(topic[:-len(max(rels, key=len)) - 1] or "/")
    return found.pop() if len(found) == 1 else "/ehfls"


def _config_from(path: Path, custom: dict[str, str]) -> dict[str, Any]:
    config: dict[str, Any] = {}
    for key, value in custom.items():
        if key.startswith("ehfls."):
            try:
                config[key[6:]] = json.loads(value)
            except json.JSONDecodeError:
                config[key[6:]] = value
    if not config and (path / RUN_FILE).exists():
        try:
            config = json.loads((path / RUN_FILE).read_text())
        except (OSError, json.JSONDecodeError):
            config = {}
    return config


def aligned(sig: BagSignals, *topics: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The stamps present on all ``topics``, with the index of each into its topic's arrays."""
    common = sig.stamps[topics[0]]
    for t in topics[1:]:
        common = np.intersect1d(common, sig.stamps[t], assume_unique=False)
    idx = {t: np.searchsorted(sig.stamps[t], common) for t in topics}
    return common, idx


# -- recovery -----------------------------------------------------------------------------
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
        new = f.name.replace(tmp.name, path.name) if f.suffix in (".mcap", ".db3") else f.name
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
    files = sorted(p.name for p in path.iterdir() if p.suffix in (".mcap", ".db3"))
    info["relative_file_paths"] = files
    for f in info.get("files", []):
        f["path"] = files[0]
    meta.write_text(yaml.safe_dump(data, sort_keys=False))


def _salvage_mcap(src: Path) -> tuple[dict[int, tuple[str, str]], list[tuple[int, int, bytes]]]:
    """Channels and messages of every complete chunk of a (possibly truncated) MCAP file."""
    import zstandard

    data = src.read_bytes()
    if data[:8] != b"\x89MCAP0\r\n":
        raise BagError(f"{src}: not an MCAP file")
    pos = 8
    channels: dict[int, tuple[str, str]] = {}
    schemas: dict[int, str] = {}
    messages: list[tuple[int, int, bytes]] = []

    def walk(buf: bytes) -> None:
        p = 0
        while p + 9 <= len(buf):
            op = buf[p]
            (length,) = struct.unpack_from("<Q", buf, p + 1)
            body = buf[p + 9:p + 9 + length]
            if len(body) < length:
                return
            p += 9 + length
            if op == 0x03:  # schema: id u16, name, encoding, data
                (sid,) = struct.unpack_from("<H", body, 0)
                name, _ = _mcap_str(body, 2)
                schemas[sid] = name
            elif op == 0x04:  # channel: id u16, schema u16, topic, encoding, metadata
                cid, sid = struct.unpack_from("<HH", body, 0)
                topic, _ = _mcap_str(body, 4)
                channels[cid] = (topic, schemas.get(sid, ""))
            elif op == 0x05:  # message: channel u16, seq u32, log_time u64, publish u64, data
                cid, _seq, log_time = struct.unpack_from("<HIQ", body, 0)
                messages.append((cid, log_time, bytes(body[22:])))

    while pos + 9 <= len(data):
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        end = pos + 9 + length
        if end > len(data):
            break  # the truncated tail: everything before it is complete
        body = data[pos + 9:end]
        if op == 0x06:  # chunk
            _start, _end, _usize, _crc = struct.unpack_from("<QQQI", body, 0)
            comp, p = _mcap_str(body, 28)
            (clen,) = struct.unpack_from("<Q", body, p)
            records = body[p + 8:p + 8 + clen]
            if comp == "zstd":
                records = zstandard.ZstdDecompressor().decompress(records, max_output_size=_usize)
            elif comp:
                raise BagError(f"{src}: unsupported chunk compression {comp!r}")
            walk(records)
        elif op in (0x03, 0x04, 0x05):
            walk(data[pos:end])
        pos = end
    return channels, [m for m in messages if m[0] in channels]


def _mcap_str(buf: bytes, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    return buf[pos + 4:pos + 4 + n].decode(), pos + 4 + n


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
