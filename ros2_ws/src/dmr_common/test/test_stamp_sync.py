"""StampSync without rclpy: order independence, give-up rules, real-time freshness."""

import itertools

from dmr_common.stamp_sync import StampSync


def lockstep():
    return StampSync("estimate", same=("leader", "follower"), previous=("voltage",), exact=True, patience=2)


def feed(sync, events):
    steps = []
    for name, stamp, value in events:
        steps += sync.add(name, stamp, value)
    return steps


PERIOD = [("leader", 0.0, "L0"), ("follower", 0.0, "F0"), ("estimate", 0.0, "E0")]
PERIOD2 = [("voltage", 0.0, "V0"), ("leader", 0.1, "L1"), ("follower", 0.1, "F1"), ("estimate", 0.1, "E1")]


def test_any_arrival_order_gives_the_same_steps():
    results = set()
    for first in itertools.permutations(PERIOD):
        for second in itertools.permutations(PERIOD2):
            steps = feed(lockstep(), [*first, *second])
            results.add(tuple((s.stamp, s.trigger, tuple(sorted(s.inputs.items()))) for s in steps))
    assert results == {
        (
            (0.0, "E0", (("follower", "F0"), ("leader", "L0"), ("voltage", None))),
            (0.1, "E1", (("follower", "F1"), ("leader", "L1"), ("voltage", "V0"))),
        )
    }


def test_waits_for_a_missing_input_then_gives_up_when_it_has_moved_on():
    sync = lockstep()
    assert feed(sync, [("estimate", 0.0, "E0"), ("leader", 0.0, "L0")]) == []  # follower 0.0 on its way
    steps = feed(sync, [("follower", 0.1, "F1")])  # the follower delivered a newer stamp: 0.0 is lost
    assert [(s.stamp, s.inputs["follower"], s.inputs["leader"]) for s in steps] == [(0.0, None, "L0")]
    assert sync.incomplete == 1


def test_gives_up_when_patience_newer_triggers_wait():
    sync = lockstep()
    assert feed(sync, [("estimate", 0.0, "E0"), ("estimate", 0.1, "E1")]) == []
    steps = feed(sync, [("estimate", 0.2, "E2")])  # two newer waiting: 0.0 goes out incomplete
    assert [s.stamp for s in steps] == [0.0]
    assert steps[0].inputs == {"leader": None, "follower": None, "voltage": None}


def test_real_time_uses_the_newest_within_the_timeout():
    sync = StampSync("leader", same=("follower",), previous=("voltage",), timeouts={"follower": 0.5})
    assert feed(sync, [("leader", 1.0, "L")])[0].inputs == {"follower": None, "voltage": None}
    feed(sync, [("follower", 1.0, "F1"), ("voltage", 0.9, "V")])
    assert feed(sync, [("leader", 1.2, "L")])[0].inputs == {"follower": "F1", "voltage": "V"}
    assert feed(sync, [("leader", 1.6, "L")])[0].inputs["follower"] is None  # 0.6 s old: stale
