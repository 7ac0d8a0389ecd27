"""The machine's speed at the hour a figure is taken: a pure-Python loop of 2e7 additions
(the floor the developers' brief quotes, 1.2-4.4 s on this VM from hour to hour). A speed
figure is read against the floor measured in the same run."""

from __future__ import annotations

import time


def python_loop_s(n: int = 20_000_000) -> float:
    """Wall seconds of ``s += i`` over range(n) in this interpreter."""
    t0 = time.perf_counter()
    s = 0
    for i in range(n):
        s += i
    return time.perf_counter() - t0
