"""A separate process for the kw_msgs round-trip test.

It subscribes to /roundtrip/out/<Type> for every kw_msgs message and publishes what it receives,
unchanged, on /roundtrip/back/<Type>; it serves /roundtrip/<Srv> for every kw_msgs service,
answering with the sample response of the seed, and success = whether the request it received
equals the sample request of the seed (message = the fields that differ).
"""
from __future__ import annotations

import sys
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from samples import differences, sample_message  # noqa: E402

MESSAGES = ["WalkerState", "GaitEvent", "SwitchEvent", "ClutchCommand", "ClutchState", "ControllerState", "PlanarKinematics"]
SERVICES = ["SetWalkerState", "StepWalker", "EstimateParameters"]
SERVICE_SEED = 1000

RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)


class RoundTripPeer(Node):
    """Echoes every kw_msgs message and answers every kw_msgs service."""

    def __init__(self) -> None:
        super().__init__("roundtrip_peer")
        import kw_msgs.msg
        import kw_msgs.srv

        self._keep = []
        for name in MESSAGES:
            cls = getattr(kw_msgs.msg, name)
            pub = self.create_publisher(cls, f"/roundtrip/back/{name}", RELIABLE)
            self._keep.append(self.create_subscription(cls, f"/roundtrip/out/{name}", pub.publish, RELIABLE))
        for index, name in enumerate(SERVICES):
            srv = getattr(kw_msgs.srv, name)
            self._keep.append(self.create_service(srv, f"/roundtrip/{name}", self._answer(srv, SERVICE_SEED + index)))

    @staticmethod
    def _answer(srv, seed: int):
        def handle(request, response):
            sample = sample_message(srv.Response, seed + 500)
            for field in sample.get_fields_and_field_types():
                setattr(response, field, getattr(sample, field))
            diffs = differences(sample_message(srv.Request, seed), request)
            response.success = not diffs
            response.message = "; ".join(diffs)
            return response

        return handle


def main() -> int:
    rclpy.init()
    node = RoundTripPeer()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
