"""Reading an experiment bag: each per-sample topic's stamps and values (SI units)."""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..interface import (
    DEFAULT_NAMESPACE,
    DISTURBANCE_JOINT,
    DISTURBANCE_TRUE_JOINT,
    TOPIC_TYPES,
    plant_overload,
)
from .base import CONFIG_PREFIX, RESULT_PREFIX, RUN_FILE, STORAGE_SUFFIXES, BagError, typestore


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
    # the controllers that answered (valve_command's frame_id) and how many commands each
    controllers: dict[str, int] = field(default_factory=dict)
    # per topic, messages of a stamp already read (a second writer's), left out of the
    # arrays: one sample per stamp, the first recorded
    duplicates: dict[str, int] = field(default_factory=dict)
    # findings the recorder wrote at the end of the run (custom metadata ehfls_result.*)
    result: dict[str, Any] = field(default_factory=dict)

    @property
    def overload(self) -> dict[str, Any] | None:
        """Realtime: whether the plant was overloaded and its longest stall (s), by its last
        status in the bag that says (a killed recording has no end-of-run metadata), else by
        the metadata; None where neither says (lockstep, or an older bag)."""
        for _topic, values, _message in reversed(self.status):
            if (found := plant_overload(values)) is not None:
                return found
        found = self.result.get("overload")
        return found if isinstance(found, dict) else None


def bag_directory(path: Path) -> Path:
    """The bag a path names: a bag directory, or one of its storage files (``ros2 bag info``
    takes either); a BagError saying why not."""
    path = Path(path)
    if path.is_file() and path.suffix in STORAGE_SUFFIXES:
        return path.parent
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    if path.is_file():
        raise BagError(f"{path}: not a bag (a bag directory, or its .mcap or .db3 file)")
    return path


def open_reader(path: Path) -> Any:
    """An open ``rosbags`` AnyReader of the bag (a directory or its storage file), or a
    BagError saying why not."""
    from rosbags.highlevel import AnyReader

    path = bag_directory(path)
    if not (path / "metadata.yaml").exists():
        raise BagError(f"{path}: not a complete rosbag2 bag (no metadata.yaml: a killed "
                       f"recording?); `ehfls bag recover {path}` rebuilds it")
    try:
        reader = AnyReader([path], default_typestore=typestore())
        reader.open()
    except Exception as exc:
        raise BagError(f"{path}: cannot open ({type(exc).__name__}: {exc}); if the recording "
                       f"was cut short, `ehfls bag recover {path}` rebuilds it") from None
    return reader


def _extract(topic_rel: str, msg: Any) -> dict[str, float]:
    if topic_rel in ("force", "reference"):
        w = msg.wrench
        return {"value": w.force.x, "d1": w.torque.x, "d2": w.torque.y, "d3": w.torque.z}
    if topic_rel == "displacement":
        return {"position": msg.position[0], "velocity": msg.velocity[0]}
    if topic_rel in ("pressure", "pressure_a", "pressure_b"):
        return {"value": msg.fluid_pressure}
    if topic_rel == "disturbance/displacement":
        names = list(msg.name)
        i = names.index(DISTURBANCE_JOINT)
        j = names.index(DISTURBANCE_TRUE_JOINT) if DISTURBANCE_TRUE_JOINT in names else i
        return {"position": msg.position[i], "velocity": msg.velocity[i],
                "acceleration": msg.effort[i], "true_position": msg.position[j],
                "true_velocity": msg.velocity[j], "true_acceleration": msg.effort[j]}
    if topic_rel == "valve_command":
        return {"value": msg.vector.x}
    return {}


def read_signals(path: Path, namespace: str | None = None) -> BagSignals:
    """Read an experiment bag (a directory or its storage file): values keyed by topic
    (relative to the rig's namespace)."""
    path = bag_directory(path)
    reader = open_reader(path)
    try:
        custom = custom_data(path)
        config = _config_from(path, custom)
        ns = namespace if namespace is not None else config.get(
            "namespace", namespace_of(c.topic for c in reader.connections))
        prefix = ns.rstrip("/") + "/"
        out = BagSignals(path=path, config=config, result=_prefixed(custom, RESULT_PREFIX))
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
            if rel == "valve_command":
                frame = str(msg.header.frame_id)
                out.controllers[frame] = out.controllers.get(frame, 0) + 1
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
        items.sort(key=lambda r: r[0])  # stable: of one stamp, the first recorded first
        kept = [r for i, r in enumerate(items) if i == 0 or r[0] != items[i - 1][0]]
        if len(kept) < len(items):  # a second writer's, in a bag another recorder wrote
            out.duplicates[rel] = len(items) - len(kept)
            items = kept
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


def namespace_of(topics: Iterable[str]) -> str:
    """The one namespace the rig's topics are under in a bag that does not say it (recorded
    by another tool); the default namespace if none or several."""
    found = set()
    for topic in topics:
        rels = [rel for rel in TOPIC_TYPES if topic.endswith("/" + rel)]
        if rels:  # the longest: disturbance/displacement, not displacement
            found.add(topic[:-len(max(rels, key=len)) - 1] or "/")
    return found.pop() if len(found) == 1 else DEFAULT_NAMESPACE


def _prefixed(custom: dict[str, str], prefix: str) -> dict[str, Any]:
    """The custom metadata under ``prefix``, JSON decoded where it is JSON."""
    out: dict[str, Any] = {}
    for key, value in custom.items():
        if key.startswith(prefix):
            try:
                out[key[len(prefix):]] = json.loads(value)
            except json.JSONDecodeError:
                out[key[len(prefix):]] = value
    return out


def _config_from(path: Path, custom: dict[str, str]) -> dict[str, Any]:
    config = _prefixed(custom, CONFIG_PREFIX)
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
