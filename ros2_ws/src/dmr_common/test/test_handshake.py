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
