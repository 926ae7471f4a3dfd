"""kw_node: the nodes of the graph, as ``ros2 node`` lists and describes them.

    kw_node list [-a] [-c]        full node names (hidden ones too; only their count)
    kw_node info NODE             the node's subscribers, publishers, service servers and
                                  clients, action servers and clients, in ros2cli's layout
"""
from __future__ import annotations

import argparse
import sys
from typing import Sequence

from rclpy.node import Node

from kw_tools.graph import GraphError, add_verb, node_names, normalize_topic, run_tool, settled

# An action exists in the graph as hidden services; its goal service names it.
ACTION_SEND_GOAL = "/_action/send_goal"


def _is_hidden(name: str) -> bool:
    # rclpy's topic_or_service_is_hidden: a part of the name starts with '_'.
    return any(part.startswith("_") for part in name.split("/"))


def cmd_list(node: Node, args: argparse.Namespace) -> int:
    """Print the full name of every node, sorted, hidden ones (leading '_') left out unless -a."""
    names = settled(node, lambda: node_names(node, args.all), args.spin_time)
    if args.count_nodes:
        print(len(names))
    elif names:
        print("\n".join(names))
    return 0


def format_names_and_types(title: str, names_and_types: Sequence[tuple[str, Sequence[str]]]) -> list[str]:
    """One section of ``ros2 node info``: its title, then ``    name: type, type`` lines, sorted."""
    return [f"  {title}:"] + [f"    {name}: {', '.join(types)}" for name, types in sorted(names_and_types)]


def node_info_lines(name: str, subscribers, publishers, servers, clients) -> list[str]:
    """``ros2 node info``'s text for a node from what the graph says of it (lists of (name, types));
    hidden names are left out, as ros2cli does without --include-hidden, and actions, which exist
    in the graph as their hidden services and topics, are listed under Action Servers/Clients."""
    def visible(entries):
        return [(n, t) for n, t in entries if not _is_hidden(n)]

    def actions(entries):
        return [(n[:-len(ACTION_SEND_GOAL)], [t.replace("_SendGoal", "") for t in types])
                for n, types in entries if n.endswith(ACTION_SEND_GOAL)]

    return [name,
            *format_names_and_types("Subscribers", visible(subscribers)),
            *format_names_and_types("Publishers", visible(publishers)),
            *format_names_and_types("Service Servers", visible(servers)),
            *format_names_and_types("Service Clients", visible(clients)),
            *format_names_and_types("Action Servers", actions(servers)),
            *format_names_and_types("Action Clients", actions(clients))]


def cmd_info(node: Node, args: argparse.Namespace) -> int:
    """Print what a node subscribes to, publishes, serves and calls."""
    wanted = normalize_topic(args.node_name)
    names = settled(node, lambda: node_names(node, include_hidden=True), args.spin_time)
    if wanted not in names:
        raise GraphError(f"unable to find node {wanted!r}")
    namespace, _, name = wanted.rpartition("/")
    namespace = namespace or "/"
    lines = node_info_lines(
        wanted,
        node.get_subscriber_names_and_types_by_node(name, namespace),
        node.get_publisher_names_and_types_by_node(name, namespace),
        node.get_service_names_and_types_by_node(name, namespace),
        node.get_client_names_and_types_by_node(name, namespace),
    )
    print("\n".join(lines))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of kw_node."""
    parser = argparse.ArgumentParser(prog="kw_node", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = add_verb(sub, "list", cmd_list, "list the nodes")
    p.add_argument("-a", "--all", action="store_true", help="also hidden nodes (names starting with '_')")
    p.add_argument("-c", "--count-nodes", action="store_true", help="print only the number of nodes")
    p = add_verb(sub, "info", cmd_info, "print what a node publishes, subscribes, serves and calls")
    p.add_argument("node_name", help="the node's full name, e.g. /kw_sim_node")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of kw_node; exits 1 when the node is not found."""
    return run_tool("kw_node", build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
