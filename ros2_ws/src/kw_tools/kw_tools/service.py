"""kw_service: the services of the graph, as ``ros2 service`` lists, types and calls them.

    kw_service list [-t] [-c]                   services (with their types; only their count)
    kw_service type SERVICE                     the service's type
    kw_service call SERVICE TYPE ['VALUES'] [-r HZ]
                                                call with a request built from YAML, print the
                                                request and the response as ros2cli does

Pause, step and reset the simulated walker, arm the controller:

    kw_service call /walker/pause std_srvs/srv/Trigger
    kw_service call /walker/step kw_msgs/srv/StepWalker '{steps: 3}'
    kw_service call /controller/arm std_srvs/srv/Trigger

A response with ``success: false`` (the std_srvs/Trigger convention, and kw_msgs' services)
exits with code 2 after printing it, so that a script sees a refused call.
"""
from __future__ import annotations

import argparse
import sys
import time
from typing import Sequence

from rclpy.node import Node

from kw_tools.graph import GraphError, add_verb, call_service, normalize_topic, run_tool, service_type, settled
from kw_tools.interfaces import InterfaceError, import_type, message_from_yaml

# A refused request (success false) in the exit code; 1 stays for errors of the tool's input.
EXIT_REFUSED = 2


def cmd_list(node: Node, args: argparse.Namespace) -> int:
    """Print every service, sorted, optionally with its type."""
    services = sorted(settled(node, node.get_service_names_and_types, args.spin_time))
    services = [(n, t) for n, t in services if args.all or not any(p.startswith("_") for p in n.split("/"))]
    if args.count_services:
        print(len(services))
    for name, types in [] if args.count_services else services:
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def cmd_type(node: Node, args: argparse.Namespace) -> int:
    """Print the type of a service."""
    print(service_type(node, normalize_topic(args.service_name), args.timeout))
    return 0


def service_class(type_name: str) -> type:
    """The class of a service type ``pkg/srv/Name``; InterfaceError if it names no service."""
    srv_class = import_type(_full_type(type_name))
    if not hasattr(srv_class, "Request") or not hasattr(srv_class, "Response"):
        raise InterfaceError(f"{type_name} is not a service type")
    return srv_class


def cmd_call(node: Node, args: argparse.Namespace) -> int:
    """Call a service once (or at --rate until Ctrl-C) and print request and response."""
    service = normalize_topic(args.service_name)
    srv_class = service_class(args.service_type)
    request = message_from_yaml(srv_class.Request, args.values, "VALUES")
    # The graph's type must be the one asked for (else the call would never match a server).
    known = service_type(node, service, args.timeout)
    if known != _full_type(args.service_type):
        raise GraphError(f"service {service} is of type {known}, not {args.service_type}")
    refused = False
    while True:
        began = time.monotonic()
        print(f"requester: making request: {request!r}\n", flush=True)
        response = call_service(node, srv_class, service, request, args.timeout)
        print(f"response:\n{response!r}\n", flush=True)
        refused = refused or getattr(response, "success", True) is False
        if args.rate is None:
            break
        time.sleep(max(0.0, began + 1.0 / args.rate - time.monotonic()))
    return EXIT_REFUSED if refused else 0


def _full_type(type_name: str) -> str:
    return type_name if type_name.count("/") == 2 else type_name.replace("/", "/srv/", 1)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of kw_service."""
    parser = argparse.ArgumentParser(prog="kw_service", description=__doc__.split("\n\n")[0],
                                     epilog=__doc__.split("\n\n", 2)[2], formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = add_verb(sub, "list", cmd_list, "list the services")
    p.add_argument("-t", "--show-types", action="store_true", help="also print each service's type")
    p.add_argument("-c", "--count-services", action="store_true", help="print only the number of services")
    p.add_argument("-a", "--all", action="store_true", help="also hidden services (a part starting with '_')")
    p = add_verb(sub, "type", cmd_type, "print a service's type")
    p.add_argument("service_name")
    p.add_argument("--timeout", type=float, default=5.0, help="s to wait for the service (default 5)")
    p = add_verb(sub, "call", cmd_call, "call a service with a request built from YAML values")
    p.add_argument("service_name", help="e.g. /walker/step")
    p.add_argument("service_type", help="e.g. kw_msgs/srv/StepWalker")
    p.add_argument("values", nargs="?", default="{}", help="the request's fields in YAML, e.g. '{steps: 3}'")
    p.add_argument("-r", "--rate", type=float, default=None, metavar="HZ", help="repeat the call at HZ until Ctrl-C")
    p.add_argument("--timeout", type=float, default=10.0,
                   help="s to wait for the service, and again for its answer (default 10)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of kw_service; 1 for a wrong service, type or value, 2 for a refused request."""
    return run_tool("kw_service", build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())
