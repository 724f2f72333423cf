"""Entry point of the `xrayjax` command.

Each subcommand lives in its own private module `_cmd_<name>.py` that defines
`NAME`, `HELP`, `add_arguments(parser)` and `run(args) -> int`; they are found at start-up,
so adding a subcommand touches no other file.
"""

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence


def _subcommand_modules():
    package = importlib.import_module("xrayjax.cli")
    names = sorted(
        info.name
        for info in pkgutil.iter_modules(package.__path__)
        if info.name.startswith("_cmd_")
    )
    return [importlib.import_module(f"xrayjax.cli.{name}") for name in names]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered."""
    from xrayjax import __version__

    parser = argparse.ArgumentParser(
        prog="xrayjax",
        description="Active-vision threat detection in X-ray images (JAX).",
    )
    parser.add_argument("--version", action="version", version=f"xrayjax {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in _subcommand_modules():
        p = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the `xrayjax` command; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "_run", None) is None:
        parser.print_help()
        return 2
    return int(args._run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
