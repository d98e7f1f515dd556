"""The bridge's parameters as ROS users write them, declared on a real rclpy node."""

import pytest
import rclpy
from dmr_common.node import ParameterError, declare_params
from rclpy.parameter import Parameter

from dmr_xbee_bridge.bridge_node import XBeeBridge


def declared(**overrides):
    context = rclpy.Context()
    context.init()
    try:
        node = rclpy.create_node(
            "bridge_params", context=context, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()]
        )
        try:
            return declare_params(node, XBeeBridge.PARAMS)
        finally:
            node.destroy_node()
    finally:
        context.shutdown()


@pytest.mark.parametrize("written,meant", [(2, "2"), (1, "1"), ("2", "2"), ("transparent", "transparent")])
def test_api_mode_as_an_integer_or_a_string(written, meant):
    # `-p api_mode:=2` arrives as an INTEGER parameter
    assert declared(api_mode=written)["api_mode"] == meant


def test_address_as_a_hex_integer():
    # `-p dest_address:=0x0013A200400A0127` arrives as an INTEGER too
    assert int(declared(dest_address=0x0013A200400A0127)["dest_address"], 0) == 0x0013A200400A0127


@pytest.mark.parametrize("value", [3, "3", 2.0, "two"])
def test_other_api_modes_are_refused_naming_the_parameter(value):
    with pytest.raises(ParameterError, match="'api_mode'.*1, 2 or transparent"):
        declared(api_mode=value)


def test_other_parameters_keep_their_type():
    with pytest.raises(ParameterError, match="'rate_hz'"):
        declared(rate_hz="fast")
