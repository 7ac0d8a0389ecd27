"""The node process's way out: its reliable writers' last messages are acknowledged by their
readers before the nodes are destroyed (runner.deliver), within a bound. End to end:
test_overload's halted run, whose bag holds the plant's last status."""

from __future__ import annotations

import time

from ehfls_ros.ros import runner


class _Pub:
    def __init__(self, acked: bool, takes: float = 0.0, topic: str = "/ehfls/status",
                 fails: bool = False):
        self.acked, self.takes, self.topic_name, self.fails = acked, takes, topic, fails
        self.asked: list[float] = []

    def wait_for_all_acked(self, timeout):  # type: ignore[no-untyped-def]
        self.asked.append(timeout.nanoseconds / 1e9)
        if self.fails:
            raise RuntimeError("the middleware refused")
        time.sleep(min(self.takes, timeout.nanoseconds / 1e9))
        return self.acked


class _Node:
    def __init__(self, *pubs: _Pub):
        self.publishers = list(pubs)


def test_every_publisher_is_asked_within_one_deadline_and_a_slow_reader_says_false():
    slow, after = _Pub(False, takes=10.0), _Pub(True)
    t0 = time.monotonic()
    assert not runner.deliver([_Node(_Pub(True), slow), _Node(after)], 0.2)
    assert time.monotonic() - t0 < 0.5  # the bound is for all of them, not each
    assert slow.asked and 0.15 < slow.asked[0] <= 0.2
    assert after.asked == [0.0]  # still asked (already acknowledged ones answer at once)
    assert runner.deliver([_Node(_Pub(True), _Pub(True))], 0.2)


def test_a_publisher_that_fails_on_the_way_out_is_said_and_the_rest_still_asked(capsys,
                                                                                monkeypatch):
    monkeypatch.setattr(runner.rclpy.utilities, "ok", lambda: True)  # a running node process
    broken, after = _Pub(True, topic="/ehfls/force", fails=True), _Pub(True)
    assert not runner.deliver([_Node(broken, after)], 0.2)  # no raise: it runs in a finally
    assert after.asked
    assert capsys.readouterr().err == (
        "ehfls: not acknowledged by every reader within 0.2 s: /ehfls/force\n")
