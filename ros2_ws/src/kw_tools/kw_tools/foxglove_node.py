"""kw_foxglove: the graph's topics, live, on a Foxglove WebSocket server (foxglove-sdk).

Open Foxglove (2.0 or later), "Open connection", Foxglove WebSocket, ``ws://127.0.0.1:8765``,
and import the layout ``docs/foxglove/kw_walker.json``; or start it beside a stack with
``kw_bringup PROFILE --foxglove``.

Every topic of the graph that has a publisher and passes ``include`` and ``exclude`` is
advertised as a channel with message encoding ``cdr`` and a ``ros2msg`` schema, the type's full
definition with its dependencies (as rosbag2 stores it, :func:`kw_tools.interfaces.message_definition`),
so any message type installed here is served, the project's and ROS's alike. The graph is looked
at every ``refresh_period``: a topic that appears is advertised, one whose last publisher left is
removed, one whose type or publishers' QoS changed is advertised anew. A topic whose type has no
definition here, or that has two types, is not served, with the reason in the log (once).

A topic is subscribed in ROS only while a viewer subscribes to its channel, raw (the CDR bytes
as they arrived are what is sent: nothing is decoded or encoded again), with a QoS that matches
all of its publishers (:func:`kw_tools.graph.matching_qos`, as kw_record chooses it: reliable if
all are, transient local if all are, so the project's topics get their kw_contract profile and a
latched topic such as robot_description or /tf_static its last message). The server keeps no
message, so for a latched topic the node keeps the last message of each publisher and sends it
again when another viewer subscribes.

Stamps: each message is logged with the time it was received here (the middleware's receive
time, ns since the epoch), which orders every topic on one clock; the simulator stamps its
headers with simulation time (from 0 at its start), which Foxglove's plots can use instead
(timestamp method "header stamp").

The server binds ``host``, 127.0.0.1 by default: only this machine's viewers reach it, as DDS
stays on loopback; ``host:=0.0.0.0`` opens it to other hosts, deliberately. A port that cannot be
had (in use) ends the node at start with the reason and exit code 2.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Optional, Sequence

import foxglove
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription

from kw_contract.node_support import Inbox, Param, add_parameter_callbacks, declare_all, spin_node
from kw_tools.graph import describe_qos, matching_qos
from kw_tools.interfaces import InterfaceError, import_type, message_definition
from kw_tools.live import DEFAULT_PORT, LatchedMessages, TopicFilter, changes

NODE_NAME = "kw_foxglove"
# Keep-last depth of the node's subscriptions: a burst of events fits, a stalled viewer gets the
# newest samples rather than a backlog.
SUBSCRIPTION_DEPTH = 100

PARAMETERS = (
    Param("host", "127.0.0.1", "address the WebSocket server binds: 127.0.0.1 serves this machine only, "
          "0.0.0.0 every interface (other hosts too)", read_only=True),
    Param("port", DEFAULT_PORT, "TCP port of the WebSocket server (0: a free port, logged)", limits=(0, 65535),
          read_only=True),
    Param("include", "*", "comma-separated glob patterns of the absolute topic names served ('*' matches '/' too, "
          "e.g. '/joint_states,/walker/*')"),
    Param("exclude", "", "comma-separated glob patterns of topics not served even if included (e.g. '/clock')"),
    Param("refresh_period", 0.5, "s between looks at the graph for topics that appeared or vanished",
          limits=(0.05, 10.0), read_only=True),
)
_DEFAULTS = {p.name: p.default for p in PARAMETERS}

# A topic's key: what, once changed, makes it served anew (its types, the QoS its subscription needs).
Key = tuple[tuple[str, ...], ReliabilityPolicy, DurabilityPolicy]


@dataclass
class _Served:
    """A topic on the server: its channel, and its ROS subscription while viewers watch it."""

    name: str
    key: Key
    msg_class: type
    qos: QoSProfile
    channel: foxglove.Channel
    latched: Optional[LatchedMessages]
    subscription: Optional[Subscription] = None
    viewers: int = 0


class _Viewers:
    """The server's listener: subscriptions of viewers to channels, handed to the node's executor
    (the server calls it on its own threads)."""

    def __init__(self, put: Callable[[tuple[str, int]], None]) -> None:
        """Hand each event, ``(kind, channel id)``, to ``put``."""
        self._put = put

    def on_subscribe(self, client: Any, channel: Any) -> None:
        """A viewer subscribed to a channel."""
        self._put(("subscribe", channel.id))

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        """A viewer unsubscribed, left, or the channel was closed."""
        self._put(("unsubscribe", channel.id))


class FoxgloveNode(Node):
    """The graph's topics on a Foxglove WebSocket server."""

    def __init__(self) -> None:
        """Declare the parameters, start the server, serve the topics there are and look for more."""
        super().__init__(NODE_NAME)
        self._server: Optional[foxglove.WebSocketServer] = None
        self._sdk_context = foxglove.Context()
        self._served: dict[str, _Served] = {}
        self._by_channel: dict[int, _Served] = {}
        self._refused: dict[str, Key] = {}  # topics not served, with the key they were refused with
        self._filter = TopicFilter.parse(_DEFAULTS["include"], _DEFAULTS["exclude"])
        add_parameter_callbacks(self, PARAMETERS, self._check_parameters, self._apply_parameters)
        declare_all(self, PARAMETERS)
        self._viewer_events: Inbox[tuple[str, int]] = Inbox(self, self._on_viewer_event)
        host, port = self._value("host"), self._value("port")
        try:
            self._server = foxglove.start_server(name=self.get_fully_qualified_name(), host=host, port=port,
                                                 server_listener=_Viewers(self._viewer_events.put),
                                                 context=self._sdk_context)
        except RuntimeError as error:  # the SDK's FoxgloveError: the address cannot be had
            reason = str(error).removeprefix("FoxgloveError: ")
            raise OSError(f"parameters host, port: cannot serve on ws://{host}:{port}: {reason}"
                          + (f" (is another server on port {port}? choose another with -p port:=...)"
                             if "in use" in reason else "")) from None
        self.get_logger().info(f"serving the graph's topics on ws://{host}:{self._server.port} "
                               "(Foxglove: open connection, Foxglove WebSocket)")
        self._refresh()
        self.create_timer(self._value("refresh_period"), self._refresh)

    def close(self) -> None:
        """Stop the server (spin_node calls this before destroying the node)."""
        if self._server is not None:
            self._server.stop()
            self._server = None

    # -- parameters ------------------------------------------------------------------------------
    def _value(self, name: str) -> Any:
        return self.get_parameter(name).value

    def _value_after(self, parameters: Sequence[Parameter], name: str) -> Any:
        """``name``'s value once ``parameters`` are set (its default while it is being declared)."""
        for parameter in parameters:
            if parameter.name == name:
                return parameter.value
        return self._value(name) if self.has_parameter(name) else _DEFAULTS[name]

    def _check_parameters(self, parameters: Sequence[Parameter]) -> Optional[str]:
        """The reason a change is refused: patterns that are not absolute, or no include pattern."""
        try:
            TopicFilter.parse(self._value_after(parameters, "include"), self._value_after(parameters, "exclude"))
        except ValueError as error:
            return str(error)
        return None

    def _apply_parameters(self, parameters: Sequence[Parameter]) -> None:
        """New patterns: the served topics follow them at once (once the server runs)."""
        if {p.name for p in parameters} & {"include", "exclude"}:
            self._filter = TopicFilter.parse(self._value_after(parameters, "include"),
                                             self._value_after(parameters, "exclude"))
            if self._server is not None:
                self._refresh()

    # -- the graph ---------------------------------------------------------------------------------
    def _graph(self) -> dict[str, tuple[Key, QoSProfile]]:
        """The wanted topics that have publishers: each one's key, and the QoS that matches them."""
        graph: dict[str, tuple[Key, QoSProfile]] = {}
        for name, _types in self.get_topic_names_and_types():
            if not self._filter.wants(name):
                continue
            publishers = self.get_publishers_info_by_topic(name)
            if not publishers:
                continue  # subscribers alone: nothing to show, nor which QoS would match
            qos = matching_qos([p.qos_profile for p in publishers], SUBSCRIPTION_DEPTH)
            graph[name] = ((tuple(sorted({p.topic_type for p in publishers})), qos.reliability, qos.durability), qos)
        return graph

    def _refresh(self) -> None:
        """Serve the topics that appeared, remove those that vanished, renew those that changed."""
        graph = self._graph()
        todo = changes({t: key for t, (key, _) in graph.items() if self._refused.get(t) != key},
                       {t: s.key for t, s in self._served.items()})
        for name in todo.removed + todo.changed:
            self._unserve(name, "no publisher left" if name not in graph else "its type or QoS changed")
        for name in todo.added + todo.changed:
            self._serve(name, *graph[name])
        self._refused = {t: key for t, key in self._refused.items() if t in graph}

    def _serve(self, name: str, key: Key, qos: QoSProfile) -> None:
        types = key[0]
        try:
            if len(types) != 1:
                raise InterfaceError(f"its publishers have {len(types)} types: {', '.join(types)}")
            msg_class = import_type(types[0])
            definition = message_definition(types[0])
        except InterfaceError as error:
            self._refused[name] = key
            self.get_logger().warning(f"not serving {name}: {error}")
            return
        schema = foxglove.Schema(name=types[0], encoding="ros2msg", data=definition.encode())
        channel = foxglove.Channel(name, schema=schema, message_encoding="cdr", context=self._sdk_context)
        latched = LatchedMessages() if qos.durability == DurabilityPolicy.TRANSIENT_LOCAL else None
        served = _Served(name, key, msg_class, qos, channel, latched)
        self._served[name] = served
        self._by_channel[channel.id()] = served
        self.get_logger().info(f"serving {name} [{types[0]}] ({describe_qos(qos)})")

    def _unserve(self, name: str, why: str) -> None:
        served = self._served.pop(name)
        del self._by_channel[served.channel.id()]
        self._unsubscribe(served)
        served.channel.close()  # the server unadvertises it
        self.get_logger().info(f"no longer serving {name}: {why}")

    # -- viewers -----------------------------------------------------------------------------------
    def _on_viewer_event(self, event: tuple[str, int]) -> None:
        """A viewer (un)subscribed: subscribe in ROS while one watches; a latched topic's last
        messages again for a viewer that joins an existing subscription."""
        kind, channel_id = event
        served = self._by_channel.get(channel_id)
        if served is None:
            return  # the channel was closed meanwhile
        if kind == "subscribe":
            served.viewers += 1
            if served.subscription is None:
                # A new transient-local subscription receives the publishers' history itself.
                served.subscription = self.create_subscription(
                    served.msg_class, served.name, lambda data, info: self._on_message(served, data, info),
                    served.qos, raw=True)
            elif served.latched is not None:
                for data, log_time in served.latched.messages():
                    served.channel.log(data, log_time=log_time)
        else:
            served.viewers = max(served.viewers - 1, 0)
            if served.viewers == 0:
                self._unsubscribe(served)

    def _unsubscribe(self, served: _Served) -> None:
        if served.subscription is not None:
            self.destroy_subscription(served.subscription)
            served.subscription = None
        if served.latched is not None:
            served.latched.clear()  # a new subscription gets the history from the publishers again

    def _on_message(self, served: _Served, data: bytes, info: dict) -> None:
        log_time = info["received_timestamp"]
        if served.latched is not None:
            gid = info.get("publisher_gid")
            served.latched.keep(bytes(gid["data"]) if gid else b"", data, log_time)
        served.channel.log(data, log_time=log_time)


def main(args: Optional[list[str]] = None) -> int:
    """Run the node until SIGINT (exit 0); a refused parameter or a port in use exits 2 with the reason."""
    return spin_node(FoxgloveNode, NODE_NAME, args)


if __name__ == "__main__":
    raise SystemExit(main())
