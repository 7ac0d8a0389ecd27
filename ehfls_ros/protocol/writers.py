"""One writer per per-sample topic, as a reader sees it (no ROS).

Every per-sample topic has one writer in the interface (interface.PUBLISHER): the plant's
sensors, the sources, the controller. A second writer (a stray test node, a bag played
into the live namespace, a second instance of a node) shows in two ways, and a reader
watches both:

- in its messages: a writer's stamps increase, so a message whose stamp is not newer than
  the newest this reader has accepted on that topic is a second writer's (or a repeat) and
  is rejected, as is a non-finite value; the first message of each stamp is kept;
- in the graph: more than one writer of the topic (the node's names, from discovery, which
  take a few tenths of a second to arrive).

Each is counted by topic and reported on ``status`` by the node (ros/writers.py); the
experiment goes on with the first writer's samples. A writer whose message of a stamp
arrives before the first writer's cannot be told apart by stamps: the graph check still
reports it. ``restart_ns``: a stamp older than the newest by more than this is a new run
(the controller outlives the plant's runs); None: one run only (monitor, recorder, plant).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .arbiter import UNKNOWN


@dataclass
class TopicWriters:
    """What a reader has seen of one topic's writers."""

    writers: tuple[str, ...] = ()  # in the graph now, by node name
    seen_writers: tuple[str, ...] = ()  # every one named in the graph this run
    rejected: int = 0  # messages not newer than the newest accepted
    nonfinite: int = 0  # messages with a NaN or an infinity
    conflicts: int = 0  # times a second writer showed in the graph where there was one
    first_rejected_ns: int | None = None  # the stamp of the first rejected message

    @property
    def in_conflict(self) -> bool:
        return len(self.writers) > 1

    def as_dict(self) -> dict[str, object]:
        return {"writers": list(self.writers), "seen_writers": list(self.seen_writers),
                "rejected": self.rejected,
                "nonfinite": self.nonfinite, "conflicts": self.conflicts,
                "first_rejected_ns": self.first_rejected_ns}


@dataclass
class SampleGuard:
    """Accepts each per-sample message or rejects it; counts by topic (``topics``)."""

    restart_ns: int | None = None
    topics: dict[str, TopicWriters] = field(default_factory=dict)
    _newest: dict[str, int] = field(default_factory=dict)

    def _of(self, topic: str) -> TopicWriters:
        t = self.topics.get(topic)
        if t is None:
            t = self.topics[topic] = TopicWriters()
        return t

    def accept(self, topic: str, stamp_ns: int, finite: bool = True) -> bool:
        """True: take the message. False: a repeat or older stamp, or a non-finite value."""
        if not finite:
            self._of(topic).nonfinite += 1
            return False
        newest = self._newest.get(topic)
        if newest is not None and stamp_ns <= newest and (
                self.restart_ns is None or newest - stamp_ns <= self.restart_ns):
            t = self._of(topic)
            t.rejected += 1
            if t.first_rejected_ns is None:
                t.first_rejected_ns = stamp_ns
            return False
        self._newest[topic] = stamp_ns
        return True

    def graph(self, topic: str, writers: list[str] | tuple[str, ...]) -> bool:
        """The topic's writers in the graph now; True when that starts a conflict (a second
        writer where there was at most one)."""
        t = self._of(topic)
        was = t.in_conflict
        t.writers = tuple(sorted(writers))
        t.seen_writers = tuple(sorted({*t.seen_writers, *(w for w in writers if w != UNKNOWN)}))
        if t.in_conflict and not was:
            t.conflicts += 1
            return True
        return False

    @property
    def conflicted(self) -> list[str]:
        """The topics with a second writer now, or with a message rejected in this run."""
        return [name for name, t in self.topics.items() if t.in_conflict or t.rejected]

    def report(self) -> dict[str, dict[str, object]]:
        return {name: t.as_dict() for name, t in self.topics.items()
                if t.in_conflict or t.rejected or t.nonfinite or len(t.seen_writers) > 1}
