"""What the bag modules share: the subsystem's error, the run file, the type store."""

from __future__ import annotations

from typing import Any

from ..core.errors import EhflsError

RUN_FILE = "ehfls_run.json"  # the run's configuration, also kept beside the storage file
CONFIG_PREFIX = "ehfls."  # custom metadata: the run's configuration, known at its start
RESULT_PREFIX = "ehfls_result."  # custom metadata: findings known at its end (overload)


class BagError(EhflsError):
    """A bag cannot be written, read or recovered; the message names the file and the problem."""


def typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


STORAGE_SUFFIXES = (".mcap", ".db3")  # a bag's storage file (a bag is its directory)
