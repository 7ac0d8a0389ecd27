"""The monitor's accounting without ROS: samples missing from a per-sample topic."""

from __future__ import annotations

from typing import Any


class StampGaps:
    """Samples missing from one per-sample topic: gaps between consecutive stamps (a reader
    gets a writer's samples in order) and, when sample 0's stamp is known (lockstep: 0),
    the samples before the first one received."""

    def __init__(self, period_ns: int, first_ns: int | None):
        self.period_ns = period_ns
        self.last_ns = None if first_ns is None else first_ns - period_ns
        self.missing = 0

    def seen(self, ns: int) -> None:
        if self.last_ns is not None and 2 * (ns - self.last_ns) > 3 * self.period_ns:
            self.missing += round((ns - self.last_ns) / self.period_ns) - 1
        if self.last_ns is None or ns > self.last_ns:
            self.last_ns = ns


class LawSwitches:
    """The laws that computed the commands (their ``frame_id``), as the monitor reports them.

    A new name counts as a swap once it has held for ``confirm`` commands in a row, and the
    swap is dated at its first command. Two writers interleaving on ``valve_command`` never
    hold that long: their changes of name are counted (``flips``), not reported one by one (a
    log line per command starved the host's process, and its monitor and recorder lost
    samples)."""

    def __init__(self, confirm: int = 20):
        self.confirm = confirm
        self.current = ""
        self.switches: list[tuple[float, str]] = []
        self.flips = 0
        self._candidate = ""
        self._since = 0.0
        self._run = 0

    def command(self, frame_id: str, t: float) -> tuple[float, str] | None:
        """A command of ``frame_id`` at time ``t`` (s); the swap it completes, if any."""
        if frame_id == self.current:
            if self._candidate:
                self.flips += 1
                self._candidate = ""
            return None
        if not self.current:
            self.current = frame_id
            self.switches.append((t, frame_id))
            return t, frame_id
        if frame_id != self._candidate:
            if self._candidate:
                self.flips += 1
            self._candidate, self._since, self._run = frame_id, t, 0
        self._run += 1
        if self._run < self.confirm:
            return None
        self.current, self._candidate = frame_id, ""
        self.switches.append((self._since, frame_id))
        return self._since, frame_id


class SignalLog:
    """The monitor's paired signals, one row of ``columns`` floats a sample, held in memory a
    chunk at a time and appended to ``path`` (raw float64, row-major) when a chunk fills, so
    the process's memory does not grow with the run (a rig runs for hours: a Python list of
    floats a signal was 128 bytes a sample, 460 MB an hour at 1 kHz). :meth:`arrays` reads the
    whole log back (memory-mapped) once the run is over."""

    def __init__(self, path: str, columns: int, chunk: int = 1 << 15):
        import numpy as np

        self.path = path
        self.columns = columns
        self._buf = np.empty((chunk, columns))
        self._n = 0  # rows in the buffer
        self.written = 0  # rows on disk
        self.last = [0.0] * columns
        with open(path, "wb"):
            pass

    def __len__(self) -> int:
        return self.written + self._n

    def append(self, *row: float) -> None:
        self._buf[self._n] = row
        self.last = list(row)
        self._n += 1
        if self._n == self._buf.shape[0]:
            self._spill()

    def _spill(self) -> None:
        with open(self.path, "ab") as f:
            self._buf[:self._n].tofile(f)
        self.written += self._n
        self._n = 0

    def arrays(self) -> list[Any]:
        """The columns, whole (disk-backed), after the last append."""
        import numpy as np

        self._spill()
        if not self.written:
            return [np.empty(0) for _ in range(self.columns)]
        rows = np.memmap(self.path, dtype=np.float64, mode="r", shape=(self.written, self.columns))
        return [rows[:, i] for i in range(self.columns)]

    def remove(self) -> None:
        import contextlib
        import os

        with contextlib.suppress(OSError):
            os.remove(self.path)
