"""Command implementations behind `wmm` (one module per subcommand: add_arguments(parser), main(args) -> int)."""

from __future__ import annotations

import argparse

__all__ = ["scenario_overrides"]


def scenario_overrides(args: argparse.Namespace) -> list[str]:
    """The `--set` items of a command plus its `--plant` / `--controller` shortcuts, in that order."""
    overrides = list(args.set)
    if getattr(args, "plant", None):
        overrides.append(f"sim.plant={args.plant}")
    if getattr(args, "controller", None):
        overrides.append(f"controller.controller={args.controller}")
    return overrides
