"""The names of every topic and service the stack's processes share, and each topic's QoS.

Names are relative, as in ros2/demos: a node resolves them in its namespace, so
``--ros-args -r __ns:=/walker_a`` moves a whole stack to ``/walker_a/joint_states``,
``/walker_a/board/switches``, ..., and ``-r joint_states:=...`` remaps one name. Two names stay
absolute on purpose, and so do tf's two:

- ``/clock``: rclpy's time source (``use_sim_time``) subscribes to ``/clock`` and nothing else,
  so a simulated clock published anywhere else would reach no node;
- ``/diagnostics``: by ROS convention one topic for the whole system, where an aggregator reads
  every node's status (each status names its node, namespace included);
- ``/tf``, ``/tf_static``: tf2's listeners (RViz, Foxglove, tf2_ros) read these two names, and
  frames are global to them. A stack moved to a namespace keeps publishing there unless remapped
  (``-r /tf:=tf -r /tf_static:=tf_static`` puts them in its namespace, as multi-robot setups do).

A topic's QoS is written here once, and every publisher and subscriber of the stack uses it
(:func:`kw_contract.qos.qos`): reliable, keep last ``depth``; ``latched`` topics (states that a
late joiner needs) are transient local. The streams are shallow (a slow subscriber loses old
samples, it never slows the publisher), the events deep (none is lost).

Nothing here imports ROS: the pure cores and the tests read these names too.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "Topic", "JOINT_STATES", "WALKER_STATE", "WALKER_EVENTS", "CLOCK", "ROBOT_DESCRIPTION", "BOARD_SWITCHES",
    "BOARD_CLUTCH_STATE", "CONTROLLER_STATE", "CONTROLLER_CLUTCH_COMMAND", "DIAGNOSTICS", "MOCAP_REPLAY_STATUS",
    "MOCAP_PLANAR", "MOCAP_JOINT_STATES", "TF", "TF_STATIC", "WALKER_MARKERS", "TOPICS", "WALKER_RESET", "WALKER_SET_STATE", "WALKER_PAUSE",
    "WALKER_RESUME", "WALKER_STEP", "CONTROLLER_ARM", "CONTROLLER_DISARM", "CONTROLLER_RESET", "EMULATOR_STALL",
    "EMULATOR_RESET", "MOCAP_ESTIMATE", "SERVICES", "resolve",
]


@dataclass(frozen=True)
class Topic:
    """A topic of the stack: its name (relative unless it must be absolute) and its QoS."""

    name: str
    depth: int
    """History depth (keep last); every topic of the stack is reliable."""
    latched: bool = False
    """Transient local: a subscriber that joins late still gets the last message."""


JOINT_STATES = Topic("joint_states", 10)
"""sensor_msgs/JointState from kw_sim_node: the robot's four joints (:mod:`kw_contract.joints`)."""
WALKER_STATE = Topic("walker/state", 10)
"""kw_msgs/WalkerState from kw_sim_node: the model state, energies, step index."""
WALKER_EVENTS = Topic("walker/events", 1000)
"""kw_msgs/GaitEvent from kw_sim_node: knee strikes, heel strikes, falls, scuffs."""
CLOCK = Topic("/clock", 10)
"""rosgraph_msgs/Clock from kw_sim_node: the simulation time (absolute: see the module's docstring)."""
ROBOT_DESCRIPTION = Topic("robot_description", 1, latched=True)
"""std_msgs/String from kw_sim_node: the URDF, as robot_state_publisher names it."""
BOARD_SWITCHES = Topic("board/switches", 100)
"""kw_msgs/SwitchEvent from kw_sim_node: what the robot's four switches report."""
BOARD_CLUTCH_STATE = Topic("board/clutch_state", 1, latched=True)
"""kw_msgs/ClutchState from the board (kw_board_emulator, or kw_controller_node with board sim)."""
CONTROLLER_STATE = Topic("controller/state", 1, latched=True)
"""kw_msgs/ControllerState from kw_controller_node."""
CONTROLLER_CLUTCH_COMMAND = Topic("controller/clutch_command", 100)
"""kw_msgs/ClutchCommand from kw_controller_node: every command written to the board."""
DIAGNOSTICS = Topic("/diagnostics", 10)
"""diagnostic_msgs/DiagnosticArray from kw_controller_node and kw_mocap_node (absolute: see above)."""
MOCAP_REPLAY_STATUS = "kw_mocap_node: replay"
"""The name of kw_mocap_node's status on ``/diagnostics`` at the end of each pass (kw_bringup reads it)."""
MOCAP_PLANAR = Topic("mocap/planar", 1000)
"""kw_msgs/PlanarKinematics from kw_mocap_node: every frame of a replay, once."""
MOCAP_JOINT_STATES = Topic("mocap/joint_states", 1000)
"""sensor_msgs/JointState from kw_mocap_node: the same frames, the simulator's joint names."""

TF = Topic("/tf", 100)
"""tf2_msgs/TFMessage from kw_sim_node and kw_mocap_node: the walker's moving frames (:mod:`kw_contract.frames`);
tf2's QoS for it (its TransformBroadcaster's: reliable, volatile, keep last 100)."""
TF_STATIC = Topic("/tf_static", 1, latched=True)
"""tf2_msgs/TFMessage from kw_sim_node and kw_mocap_node: the frames that never move, all in one message;
tf2's QoS for it (its StaticTransformBroadcaster's: reliable, transient local, keep last 1)."""
WALKER_MARKERS = Topic("walker/markers", 1, latched=True)
"""visualization_msgs/MarkerArray from kw_sim_node and kw_mocap_node: slope, links, point masses, footprints."""

TOPICS: tuple[Topic, ...] = (JOINT_STATES, WALKER_STATE, WALKER_EVENTS, CLOCK, ROBOT_DESCRIPTION, BOARD_SWITCHES,
                             BOARD_CLUTCH_STATE, CONTROLLER_STATE, CONTROLLER_CLUTCH_COMMAND, DIAGNOSTICS,
                             MOCAP_PLANAR, MOCAP_JOINT_STATES, TF, TF_STATIC, WALKER_MARKERS)

# Services: std_srvs/Trigger unless said otherwise.
WALKER_RESET = "walker/reset"
WALKER_SET_STATE = "walker/set_state"  # kw_msgs/SetWalkerState
WALKER_PAUSE = "walker/pause"
WALKER_RESUME = "walker/resume"
WALKER_STEP = "walker/step"  # kw_msgs/StepWalker
CONTROLLER_ARM = "controller/arm"
CONTROLLER_DISARM = "controller/disarm"
CONTROLLER_RESET = "controller/reset"
# The emulator's fault injection belongs to the emulator node itself: private names (~ is the node).
EMULATOR_STALL = "~/stall"
EMULATOR_RESET = "~/reset"
MOCAP_ESTIMATE = "mocap/estimate"  # kw_msgs/EstimateParameters

SERVICES: tuple[str, ...] = (WALKER_RESET, WALKER_SET_STATE, WALKER_PAUSE, WALKER_RESUME, WALKER_STEP,
                             CONTROLLER_ARM, CONTROLLER_DISARM, CONTROLLER_RESET, EMULATOR_STALL, EMULATOR_RESET,
                             MOCAP_ESTIMATE)


def resolve(name: str, namespace: str = "/", node: str | None = None) -> str:
    """The fully qualified name that ``name`` has for a node in ``namespace`` (named ``node``, which
    a private ``~`` name needs), as rcl expands it (no remapping): what a client outside that
    namespace, or a reader of a recording, uses. ValueError for a private name without a node."""
    if not namespace.startswith("/"):
        raise ValueError(f"namespace {namespace!r}: expected an absolute namespace such as '/' or '/walker_a'")
    if name.startswith("/"):
        return name
    base = namespace.rstrip("/")
    if name.startswith("~"):
        if not node:
            raise ValueError(f"{name!r} is private to a node: give the node's name")
        return f"{base}/{node}{name[1:]}"
    return f"{base}/{name}"
