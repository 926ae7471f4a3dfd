"""kw_interface: the message, service and action types installed, as ``ros2 interface``.

    kw_interface list [-m] [-s] [-a]                  every type, by kind
    kw_interface show TYPE [--all-comments | --no-comments]
                                                      a definition, nested types expanded

The definitions are read from the ament prefixes (kw_tools.interfaces), so the command needs no
ROS graph.
"""
from __future__ import annotations

import argparse
import sys
from typing import Sequence

from kw_tools.interfaces import InterfaceError, list_interfaces, show_interface

KIND_TITLES = (("msg", "Messages:"), ("srv", "Services:"), ("action", "Actions:"))


def list_text(kinds: Sequence[str]) -> str:
    """``ros2 interface list``'s text for ``kinds``: a title per kind, then ``    pkg/kind/Name`` lines."""
    found = list_interfaces()
    lines = []
    for kind, title in KIND_TITLES:
        if kind in kinds:
            lines += [title] + [f"    {name}" for name in found[kind]]
    return "\n".join(lines) + "\n"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of kw_interface."""
    parser = argparse.ArgumentParser(prog="kw_interface", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = sub.add_parser("list", help="list the interface types", description="list the interface types")
    p.add_argument("-m", "--only-msgs", action="store_true", help="only message types")
    p.add_argument("-s", "--only-srvs", action="store_true", help="only service types")
    p.add_argument("-a", "--only-actions", action="store_true", help="only action types")
    p = sub.add_parser("show", help="print a type's definition", description="print a type's definition")
    p.add_argument("type", help="e.g. kw_msgs/msg/GaitEvent, kw_msgs/srv/StepWalker")
    comments = p.add_mutually_exclusive_group()
    comments.add_argument("--all-comments", action="store_true", help="also the comments of nested types")
    comments.add_argument("--no-comments", action="store_true", help="no comments and no blank lines")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of kw_interface; exits 1 when a type is malformed or not installed."""
    args = build_parser().parse_args(argv)
    try:
        if args.command == "list":
            chosen = [k for k, flag in (("msg", args.only_msgs), ("srv", args.only_srvs), ("action", args.only_actions))
                      if flag]
            sys.stdout.write(list_text(chosen or ["msg", "srv", "action"]))
        else:
            sys.stdout.write(show_interface(args.type, comments=not args.no_comments, nested_comments=args.all_comments))
    except InterfaceError as error:
        print(f"kw_interface: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
