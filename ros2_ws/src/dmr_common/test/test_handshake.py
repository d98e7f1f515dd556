from dmr_common.handshake import IN, OUT, gaps, parse, report


def test_both_sides_of_every_topic_must_have_matched():
    parties = {
        "sim": {(OUT, "/truth"): 1, (IN, "/start"): 1},
        "vicon": {(IN, "/truth"): 1, (OUT, "/pose"): 1, (IN, "/start"): 1},
        "estimator": {(IN, "/pose"): 0},  # its reader has not matched vicon's writer yet
        "(starter)": {(OUT, "/start"): 2},
    }
    assert gaps(parties) == ["estimator: 0 of 1 publishers on /pose"]
    parties["estimator"][(IN, "/pose")] = 1
    assert gaps(parties) == []
    parties["(starter)"][(OUT, "/start")] = 1  # the writer side lags: vicon's reader alone is not enough
    assert gaps(parties) == ["(starter): 1 of 2 subscribers on /start"]


def test_a_topic_only_outsiders_publish_asks_for_nothing():
    # hardware: the mocap driver is not a party; the estimator's count is checked by messages instead
    assert gaps({"estimator": {(IN, "/vrpn_mocap/leader/pose"): 0}}) == []


def test_a_report_survives_its_message():
    matched = {(IN, "/clock"): 1, (OUT, "/dmr/wheel_torque_cmd"): 2}
    assert parse(report("controller", matched)) == matched


def test_the_starters_every_publisher_and_subscription_is_a_party(ros):
    """The starter's own entities count, whenever they were made: a subscription the launcher
    made and the handshake did not count (its reader of the bridge's voltage) matched in the
    bridge's writer count in place of the estimator's, and period 0's voltage went to the
    launcher but not to the estimator. Here a party publishes /dmr_test/late and its writer has
    matched one reader; the starter's reader on it, made after the handshake, has matched none."""
    from diagnostic_msgs.msg import DiagnosticStatus
    from dmr_common.handshake import Handshake

    handshake = Handshake(ros)
    ros.create_subscription(DiagnosticStatus, "/dmr_test/late", lambda _: None, 1)
    handshake.reports["bridge"] = {(OUT, "/dmr_test/late"): 1}
    assert "(starter): 0 of 1 publishers on /dmr_test/late" in handshake.unmatched(["bridge"])
    ros.create_publisher(DiagnosticStatus, "/dmr_test/start", 1)  # and its publishers: nobody subscribes yet
    handshake.reports["sim"] = {(IN, "/dmr_test/start"): 1}
    assert "(starter): 0 of 1 subscribers on /dmr_test/start" in handshake.unmatched(["bridge", "sim"])


def test_a_respawned_node_is_back_when_its_peers_count_it_besides_the_dead_one(ros):
    """After a kill, the dead node's endpoints stay matched at its peers until Fast DDS's lease
    runs out (20 s): a peer's count at the kill holds the dead one, so the same count after the
    respawn does not say the new node is matched. Back: the new node's own report has matched
    everything, and each peer counts one more than at the kill, or, if its count fell
    meanwhile (the lease ran out), as many as at the kill."""
    from dmr_common.handshake import Handshake

    handshake = Handshake(ros)
    for name, matched in (
        ("controller", {(IN, "/dmr_test/estimate"): 1, (OUT, "/dmr_test/torque"): 1}),
        ("estimator", {(OUT, "/dmr_test/estimate"): 2}),  # the controller and the recorder
        ("bridge", {(IN, "/dmr_test/torque"): 1}),
    ):
        handshake._on(report(name, matched))
    handshake.forget(["controller"])
    assert "controller" not in handshake.reports
    assert handshake.rejoined(["controller"]) == [
        "controller: no report yet",
        "estimator: 2 of 3 subscribers on /dmr_test/estimate (the dead one's still counted)",
        "bridge: 1 of 2 publishers on /dmr_test/torque (the dead one's still counted)",
    ]
    handshake._on(report("controller", {(IN, "/dmr_test/estimate"): 1, (OUT, "/dmr_test/torque"): 1}))  # the new one's side
    assert handshake.rejoined(["controller"]) == [
        "estimator: 2 of 3 subscribers on /dmr_test/estimate (the dead one's still counted)",
        "bridge: 1 of 2 publishers on /dmr_test/torque (the dead one's still counted)",
    ]
    handshake._on(report("estimator", {(OUT, "/dmr_test/estimate"): 3}))  # the new reader matched, the dead still in
    handshake._on(report("bridge", {(IN, "/dmr_test/torque"): 0}))  # the dead writer's lease ran out ...
    assert handshake.rejoined(["controller"]) == ["bridge: 0 of 1 publishers on /dmr_test/torque (the dead one's lease ran out)"]
    handshake._on(report("bridge", {(IN, "/dmr_test/torque"): 1}))  # ... and the new one matched
    assert handshake.rejoined(["controller"]) == []


def test_a_second_death_before_the_first_is_back_keeps_the_first_ones_counts(ros):
    """The controller is killed; the bridge dies before the respawned controller is back. The
    second forget keeps what the first kept on the estimator's writer (the dead controller still
    in it), drops what the bridge itself kept as the controller's peer (it is dead now), and both
    must be back before the run goes on; then the kept counts go."""
    from dmr_common.handshake import Handshake

    handshake = Handshake(ros)
    for name, matched in (
        ("controller", {(IN, "/dmr_test/estimate"): 1, (OUT, "/dmr_test/torque"): 1}),
        ("estimator", {(OUT, "/dmr_test/estimate"): 1}),
        ("bridge", {(IN, "/dmr_test/torque"): 1, (OUT, "/dmr_test/voltage"): 1}),
        ("recorder", {(IN, "/dmr_test/voltage"): 1}),
    ):
        handshake._on(report(name, matched))
    handshake.forget(["controller"])
    handshake.forget(["bridge"])
    assert handshake.rejoined(["controller", "bridge"]) == [
        "controller: no report yet",
        "bridge: no report yet",
        "estimator: 1 of 2 subscribers on /dmr_test/estimate (the dead one's still counted)",
        "recorder: 1 of 2 publishers on /dmr_test/voltage (the dead one's still counted)",
    ]
    handshake._on(report("controller", {(IN, "/dmr_test/estimate"): 1, (OUT, "/dmr_test/torque"): 1}))
    handshake._on(report("bridge", {(IN, "/dmr_test/torque"): 1, (OUT, "/dmr_test/voltage"): 1}))
    handshake._on(report("estimator", {(OUT, "/dmr_test/estimate"): 2}))
    handshake._on(report("recorder", {(IN, "/dmr_test/voltage"): 2}))
    assert handshake.rejoined(["controller", "bridge"]) == []
    assert handshake._peers == {}
