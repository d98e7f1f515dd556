"""The bridge's timing and safety rules, with made-up times (no rclpy, no serial port)."""

from dmr_xbee_bridge.command_policy import CommandPolicy

T = 0.1  # period


def policy():
    return CommandPolicy(period=T, command_timeout=0.3)


def test_a_command_goes_out_at_once_unless_a_frame_just_left():
    p = policy()
    assert p.on_command(1.0, ((0.01, 0.01), (0.0, 0.0)))
    p.sent(1.0)
    assert not p.on_command(1.04, ((0.02, 0.02), (0.0, 0.0)))  # 40 ms after the last frame: the next one carries it
    assert p.on_command(1.05, ((0.02, 0.02), (0.0, 0.0)))  # half a period: out


def test_keepalive_stays_out_of_the_way_of_a_streaming_controller():
    p = policy()
    for k in range(5):  # the controller streams at the period; every command went out on arrival
        p.on_command(1.0 + k * T, ((0.01, 0.01), (0.0, 0.0)))
        p.sent(1.0 + k * T)
        assert not p.on_keepalive(1.0 + k * T + 0.09)  # just before the next command: no doubled rate
    assert p.on_keepalive(1.4 + 1.6 * T)  # the controller went quiet: the keep-alive repeats


def test_no_command_rejected_stale_or_zero_means_motors_off():
    p = policy()
    assert p.output(0.0) is None and p.reason == "no command yet"
    p.on_command(1.0, None)  # rejected (the bridge set the reason)
    assert p.output(1.0) is None
    p.on_command(2.0, ((0.01, -0.01), (3.0, 2.0)))
    assert p.output(2.3) == ((0.01, -0.01), (3.0, 2.0))
    assert p.output(2.31) is None and "older than 0.3 s" in p.reason
    p.on_command(3.0, ((0.0, 0.0), (3.0, 2.0)))
    assert p.output(3.0) is None and "stop" in p.reason
