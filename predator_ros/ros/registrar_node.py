"""The `registrar` node. For now it subscribes to `points`, decodes each PointCloud2 and reports counts.

Keyframing and PREDATOR loop verification are not here yet: this node publishes nothing.
"""

from __future__ import annotations

import rclpy
import rclpy.logging
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from sensor_msgs.msg import PointCloud2

from predator_ros.ros.conversions import ConversionError, pointcloud2_to_array

_RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}


class RegistrarNode(Node):
    """Counts received clouds and points; malformed clouds are logged and skipped, never fatal."""

    def __init__(self, **node_kwargs):
        super().__init__("registrar", **node_kwargs)
        reliability = self.declare_parameter("reliability", "reliable", ParameterDescriptor(
            description="QoS reliability of the points subscription: 'reliable' or 'best_effort' "
                        "(a best_effort publisher, as many LiDAR drivers are, needs 'best_effort')",
            read_only=True)).value
        depth = self.declare_parameter("depth", 10, ParameterDescriptor(
            description="QoS history depth of the points subscription",
            integer_range=[IntegerRange(from_value=1, to_value=1000, step=1)], read_only=True)).value
        report_period_s = self.declare_parameter("report_period_s", 5.0, ParameterDescriptor(
            description="Seconds between count reports in the log",
            floating_point_range=[FloatingPointRange(from_value=0.1, to_value=3600.0, step=0.0)],
            read_only=True)).value
        if reliability not in _RELIABILITY:
            raise ValueError(f"parameter reliability must be one of {sorted(_RELIABILITY)}, got '{reliability}'")

        self.clouds_received = 0
        self.points_received = 0
        self.clouds_rejected = 0
        qos = QoSProfile(depth=depth, reliability=_RELIABILITY[reliability])
        self.create_subscription(PointCloud2, "points", self._on_points, qos,
                                 event_callbacks=SubscriptionEventCallbacks(incompatible_qos=self._on_bad_qos))
        self.create_timer(report_period_s, self.report)
        self.get_logger().info(f"listening on {self.resolve_topic_name('points')} ({reliability}, depth {depth})")

    def _on_points(self, msg: PointCloud2) -> None:
        try:
            xyz = pointcloud2_to_array(msg)
        except ConversionError as error:
            self.clouds_rejected += 1
            self.get_logger().warning(f"skipped a cloud from frame '{msg.header.frame_id}': {error}")
            return
        self.clouds_received += 1
        self.points_received += len(xyz)

    def _on_bad_qos(self, event) -> None:
        policy = event.last_policy_kind.name.removeprefix("RMW_QOS_POLICY_")
        hint = "; try reliability:=best_effort" if policy == "RELIABILITY" else ""
        self.get_logger().warning(
            f"a publisher on {self.resolve_topic_name('points')} has incompatible QoS (policy {policy}){hint}")

    def summary(self) -> str:
        return (f"received {self.clouds_received} clouds ({self.points_received} finite points), "
                f"skipped {self.clouds_rejected} malformed")

    def report(self) -> None:
        self.get_logger().info(self.summary())


def main(args=None) -> None:
    rclpy.init(args=args)  # also installs SIGINT/SIGTERM handlers that shut the context down
    try:
        node = RegistrarNode()
    except ValueError as error:  # a bad parameter value: say which, without a traceback
        rclpy.try_shutdown()
        raise SystemExit(f"registrar: {error}") from None
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        # A signal has already shut the context down: log the totals only once the node (and with
        # it the /rosout publisher of its logger) is gone, to the console alone.
        summary = node.summary()
        node.destroy_node()
        rclpy.logging.get_logger("registrar").info(summary)
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
