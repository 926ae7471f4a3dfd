"""/walker/step of kw_sim_node as a real process: a request above max_step_request is refused
naming the bound, and while a long request is walked the node's other services still answer."""
from __future__ import annotations

import time

import pytest

pytestmark = pytest.mark.ros

START_TIMEOUT = 60.0
# The old node answered nothing else until all the steps were walked (minutes for 10,000);
# a few seconds is generous for a service call on a node that is walking as fast as it can.
RESPONSIVE = 5.0


def test_step_requests_are_bounded_and_do_not_block_the_other_services(processes, ros_client):
    from kw_msgs.msg import GaitEvent
    from kw_msgs.srv import StepWalker
    from rcl_interfaces.srv import GetParameters
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_srvs.srv import Trigger

    heels = []
    ros_client.node.create_subscription(
        GaitEvent, "/walker/events", lambda e: heels.append(e) if e.type == GaitEvent.HEEL_STRIKE else None,
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    sim = processes.start("kw_sim_node", "kw_sim_node")
    node = ros_client.node
    step = node.create_client(StepWalker, "/walker/step")
    pause = node.create_client(Trigger, "/walker/pause")
    reset = node.create_client(Trigger, "/walker/reset")
    get_params = node.create_client(GetParameters, "/kw_sim_node/get_parameters")
    assert ros_client.call(pause, Trigger.Request(), timeout=START_TIMEOUT).success
    bound = ros_client.call(get_params, GetParameters.Request(names=["max_step_request"])).values[0].integer_value
    assert bound == 10000

    # Above the bound (4e9 fits the uint32 field): refused at once, naming the bound.
    for steps in (4_000_000_000, bound + 1):
        refused = ros_client.call(step, StepWalker.Request(steps=steps))
        assert not refused.success
        assert f"max_step_request = {bound}" in refused.message and str(steps) in refused.message, refused.message

    # A long request: the walker walks it, and the other services answer meanwhile.
    ros_client.spin_for(0.5)
    heels.clear()
    long_request = step.call_async(StepWalker.Request(steps=bound))
    ros_client.spin_until(lambda: len(heels) >= 3, 60.0, "heel strikes of the long step request")
    for what, client, request in [("pause", pause, Trigger.Request()),
                                  ("get_parameters", get_params, GetParameters.Request(names=["publish_rate"])),
                                  ("a second step request", step, StepWalker.Request(steps=1))]:
        began = time.monotonic()
        answer = ros_client.call(client, request, timeout=30.0)
        waited = time.monotonic() - began
        assert waited < RESPONSIVE, f"{what} answered after {waited:.1f} s during a step request"
    assert not answer.success and "still running" in answer.message, answer.message
    assert not long_request.done()
    walked = len(heels)
    ros_client.spin_for(1.0)
    assert len(heels) > walked, "the pause stopped the step request"

    # A reset ends the request early, with the reason.
    assert ros_client.call(reset, Trigger.Request()).success
    ros_client.spin_until(long_request.done, 30.0, "the answer of the interrupted step request")
    ended = long_request.result()
    assert not ended.success and "interrupted by a reset" in ended.message, ended.message
    assert ended.step_index == 0
    # The walker is free again for a short request, answered at its last heel strike.
    heels.clear()
    short = ros_client.call(step, StepWalker.Request(steps=2), timeout=60.0)
    ros_client.spin_until(lambda: len(heels) >= 2, 30.0, "the two heel strikes")
    assert short.success and short.step_index == 2 and heels[-1].step_index + 1 == 2
    sim.stop_and_check()
