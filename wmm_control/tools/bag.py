"""`wmm bag`: bag maintenance. `wmm bag repair BAG` rebuilds a bag cut off by SIGKILL or a power loss
(:mod:`wmm_control.bag.repair`), or one that fails its MCAP CRCs (the intact chunks kept); exit 0 when the bag
is complete afterwards (or already was), 1 when messages were lost with damaged chunks (the report names them)."""

from __future__ import annotations

import argparse

__all__ = ["add_arguments", "main"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of `wmm bag`."""
    sub = p.add_subparsers(dest="bag_command", required=True, metavar="ACTION")
    rp = sub.add_parser("repair", help="rebuild the index and metadata.yaml of a bag cut off by a kill or crash",
                        description="Rebuild a complete MCAP and metadata.yaml from the whole records of a bag "
                                    "cut off by SIGKILL, a power loss or a full disk (what `ros2 bag reindex` is "
                                    "to rosbag2). At most the recorder's last open chunk (≤ 0.25 s) is lost.")
    rp.add_argument("bag", help="the bag folder (holding one .mcap file)")
    rp.add_argument("--keep-original", action="store_true",
                    help="keep the cut-off file as <name>.mcap.truncated (default: replaced; a file that failed "
                         "a CRC is always kept, as <name>.mcap.damaged)")


def main(args: argparse.Namespace) -> int:
    """Run the action; errors are BagError (one line, exit 2)."""
    from wmm_control.bag.repair import repair

    if args.bag_command == "repair":
        report = repair(args.bag, keep_original=args.keep_original)
        print(report.line())
        return 1 if report.incomplete else 0  # wmm_control.exits.INCOMPLETE: data was lost with damaged chunks
    return 0
