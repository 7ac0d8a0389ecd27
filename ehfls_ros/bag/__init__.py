"""rosbag2 bags (format 9) written and read with the ``rosbags`` library; no ROS imports.

``writer`` keeps the serialized CDR exactly as received; to survive a SIGKILL it closes and
flushes an MCAP chunk (or commits the sqlite3 transaction) every ``flush_period`` seconds.
``signals`` reads an experiment bag into per-topic arrays; ``recovery`` turns what a killed
recorder left into a complete bag.
"""

from .base import RUN_FILE, BagError
from .recovery import Recovery, recover
from .signals import BagSignals, aligned, custom_data, open_reader, read_signals
from .writer import BagWriter, QosInfo

__all__ = ["RUN_FILE", "BagError", "BagSignals", "BagWriter", "QosInfo", "Recovery", "aligned",
           "custom_data", "open_reader", "read_signals", "recover"]
