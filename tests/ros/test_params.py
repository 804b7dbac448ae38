"""ConfigParameters: the node-config dataclass from ROS parameters, validated at start, fixed afterwards."""

from __future__ import annotations

import pytest

rclpy = pytest.importorskip("rclpy")
pytestmark = pytest.mark.ros
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from skillformer_core.errors import ConfigError  # noqa: E402
from skillformer_core.live.node_config import SyncNodeConfig  # noqa: E402
from skillformer_ros.params import ConfigParameters  # noqa: E402


@pytest.fixture(scope="module")
def context():
    context = rclpy.context.Context()
    rclpy.init(context=context)
    yield context
    rclpy.shutdown(context=context)


def test_parameters_give_the_config_and_refuse_changes(context) -> None:
    node = Node("params_under_test", context=context,
                parameter_overrides=[Parameter("slop_ms", value=12.5), Parameter("rgb_topic", value="/cam/image")])
    try:
        params = ConfigParameters(node, SyncNodeConfig)
        assert params.config.slop_ms == 12.5 and params.config.rgb_topic == "/cam/image"
        assert params.config.age_penalty == SyncNodeConfig().age_penalty  # undeclared: the dataclass default
        [result] = node.set_parameters([Parameter("slop_ms", value=30.0)])
        assert not result.successful and "['slop_ms'] are fixed at start: restart the node" in result.reason
        assert node.get_parameter("slop_ms").value == 12.5 and params.config.slop_ms == 12.5
    finally:
        node.destroy_node()


def test_a_bad_start_value_names_the_field(context) -> None:
    node = Node("params_bad", context=context, parameter_overrides=[Parameter("slop_ms", value=-1.0)])
    try:
        with pytest.raises(ConfigError, match=r"slop_ms must be in \(0, 10000\], got -1.0"):
            ConfigParameters(node, SyncNodeConfig)
    finally:
        node.destroy_node()
