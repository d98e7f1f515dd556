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
