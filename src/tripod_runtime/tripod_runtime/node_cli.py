"""The command lines of tripod-record, tripod-view and tripod-play, pure (argparse only).

Each turns its own options into the ROS parameters of one node and passes what follows
``--ros-args`` through, so the shell's ``cli_main`` only runs the node on what this returns.
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence

from tripod_runtime.version import add_version_argument


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """(the tool's own arguments, ``--ros-args`` and everything after it)."""
    argv = list(argv)
    ros_args = argv[argv.index("--ros-args"):] if "--ros-args" in argv else []
    return argv[:len(argv) - len(ros_args)], ros_args


def node_argv(prog: str, params: Sequence[str], ros_args: Sequence[str]) -> list[str]:
    """The node's argv: ``prog --ros-args -p NAME:=VALUE ...`` then the user's ROS arguments."""
    return [prog, "--ros-args"] + [x for q in params for x in ("-p", q)] + list(ros_args[1:])


def _list(values: Sequence[str], *, quoted: bool = False) -> str:
    return "[" + ",".join(f"'{v}'" if quoted else v for v in values) + "]"


def record_argv(argv: Sequence[str], *, description: str = "") -> list[str] | tuple[str, str]:
    """``tripod-record OUT.mcap [--topics T ...] [--run-info k=v ...] [--ros-args ...]``: the
    recorder node's argv; ``--recover CUT FIXED``: the pair (cut, fixed) to rewrite instead."""
    own, ros_args = split_ros_args(argv)
    p = argparse.ArgumentParser(prog="tripod-record", description=description)
    add_version_argument(p)
    p.add_argument("output", nargs="?", help="MCAP file to write")
    p.add_argument("--topics", nargs="+", help="topics to record (default: all of the contract)")
    p.add_argument("--run-info", nargs="+", default=[], metavar="KEY=VALUE")
    p.add_argument("--recover", nargs=2, metavar=("CUT", "FIXED"),
                   help="rewrite the readable part of a cut-off recording as a complete file")
    a = p.parse_args(own)
    if a.recover:
        return tuple(a.recover)
    if not a.output:
        p.error("give the output file (or --recover CUT FIXED)")
    params = [f"output:={a.output}"]
    if a.topics:
        params.append(f"topics:={_list(a.topics)}")
    if a.run_info:
        params.append(f"run_info:={_list(a.run_info, quoted=True)}")
    return node_argv("tripod-record", params, ros_args)


def view_argv(argv: Sequence[str], *, host: str, port: int, description: str = "") -> list[str]:
    """``tripod-view [--host H] [--port P] [--topics T ...] [--ros-args ...]``; ``host`` and
    ``port`` the defaults (ViewConfig's)."""
    own, ros_args = split_ros_args(argv)
    p = argparse.ArgumentParser(prog="tripod-view", description=description)
    p.add_argument("--host", default=host,
                   help="address to listen on (default 127.0.0.1; 0.0.0.0 for other machines)")
    p.add_argument("--port", type=int, default=port,
                   help="WebSocket port (default 8765, Foxglove's; 0: any free port)")
    p.add_argument("--topics", nargs="+", help="topics to serve (default: all of the contract)")
    a = p.parse_args(own)
    params = [f"host:={a.host}", f"port:={a.port}"]
    if a.topics:
        params.append(f"topics:={_list(a.topics)}")
    return node_argv("tripod-view", params, ros_args)


def play_argv(argv: Sequence[str], *, description: str = "") -> list[str]:
    """``tripod-play FILE.mcap [--rate R] [--topics T ...] [--remap /a:=/b ...] [--no-clock]
    [--start-delay S] [--ros-args ...]``."""
    own, ros_args = split_ros_args(argv)
    p = argparse.ArgumentParser(prog="tripod-play", description=description)
    add_version_argument(p)
    p.add_argument("file", help="MCAP recording")
    p.add_argument("--rate", type=float, default=1.0, help="speed factor, 0: as fast as possible")
    p.add_argument("--topics", nargs="+", default=[], help="recorded topics to replay")
    p.add_argument("--remap", nargs="+", default=[], metavar="/FROM:=/TO")
    p.add_argument("--no-clock", action="store_true", help="do not replay /clock")
    p.add_argument("--start-delay", type=float, default=0.5, metavar="S")
    a = p.parse_args(own)
    params = [f"file:={a.file}", f"rate:={a.rate!r}", f"clock:={str(not a.no_clock).lower()}",
              f"start_delay_s:={a.start_delay!r}"]
    if a.topics:
        params.append(f"topics:={_list(a.topics)}")
    if a.remap:
        params.append(f"remap:={_list(a.remap, quoted=True)}")
    return node_argv("tripod-play", params, ros_args)
