"""Writing rosbag2 bags (format 9) of raw CDR that stay recoverable, with ``rosbags``."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..interface import STORAGES
from .base import CONFIG_PREFIX, RESULT_PREFIX, RUN_FILE, BagError, typestore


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
        self._typestore = typestore()
        self._conns: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self.run_config = run_config or {}
        for key, value in self.run_config.items():
            self._writer.set_custom_data(f"{CONFIG_PREFIX}{key}", value if isinstance(value, str)
                                         else json.dumps(value))
        try:
            self._writer.open()
            (path / RUN_FILE).write_text(json.dumps(self.run_config, indent=1) + "\n")
        except OSError as exc:
            raise BagError(f"{path}: cannot be written ({exc.strerror or exc})") from None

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

    def set_result(self, key: str, value: Any) -> None:
        """A finding about the run, known only at its end (the plant's overload), into the
        bag's custom metadata as ``ehfls_result.KEY`` (JSON) when the bag is closed."""
        if self._writer is not None:
            self._writer.set_custom_data(f"{RESULT_PREFIX}{key}", json.dumps(value))

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None  # type: ignore[assignment]
