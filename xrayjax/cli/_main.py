"""Entry point of the `xrayjax` command.

Each subcommand lives in its own private module `_cmd_<name>.py` that defines
`NAME`, `HELP`, `add_arguments(parser)` and `run(args) -> int`; they are found at start-up,
so adding a subcommand touches no other file.

One error path for every subcommand (`main`): a bad argument or input (a `UsageError`, a
`ValueError`, a missing or unreadable file) prints one line `xrayjax <command>: error:
<what>` and exits with status 2; an interrupt prints one line and exits with 130; any other
failure prints one line and a hint to rerun with `--debug`, which shows the traceback,
and exits with 1.
"""

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence

# A user error: the command was given something it cannot use.
_USER_ERRORS = (
    ValueError,
    FileNotFoundError,
    NotADirectoryError,
    IsADirectoryError,
    PermissionError,
)
EXIT_USAGE = 2
EXIT_FAILURE = 1
EXIT_INTERRUPTED = 130


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error: `xrayjax <command>: error: <flag>: <message>`."""

    def error(self, message: str):
        message = " ".join(message.split())
        if message.startswith("argument "):
            message = message.removeprefix("argument ")
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _subcommand_modules():
    package = importlib.import_module("xrayjax.cli")
    names = sorted(
        info.name
        for info in pkgutil.iter_modules(package.__path__)
        if info.name.startswith("_cmd_")
    )
    return [importlib.import_module(f"xrayjax.cli.{name}") for name in names]


_DEBUG_HELP = "on an unexpected failure, show the whole traceback"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand registered."""
    from xrayjax import __version__

    parser = _Parser(
        prog="xrayjax",
        description="Active-vision threat detection in X-ray images (JAX).",
    )
    parser.add_argument("--version", action="version", version=f"xrayjax {__version__}")
    parser.add_argument("--debug", action="store_true", help=_DEBUG_HELP)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in _subcommand_modules():
        p = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        # Also after the command (`xrayjax detect ... --debug`); absent, it keeps the global.
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=_DEBUG_HELP)
        p.set_defaults(_run=module.run, _parser=p)
    return parser


def _one_line(error: BaseException) -> str:
    text = " ".join(str(error).split())
    if isinstance(error, OSError) and error.filename is not None and error.strerror:
        text = f"{error.filename}: {error.strerror}"
    return text or type(error).__name__


def main(argv: Sequence[str] | None = None) -> int:
    """Run the `xrayjax` command; returns the exit status (0 success, 1 failure, 2 bad
    argument or input, 130 interrupted).

    argparse's own errors (an unknown flag, a value of the wrong type) raise `SystemExit`
    with status 2 after printing their one line, as argparse does.
    """
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if getattr(args, "_run", None) is None:
        if extra:
            parser.error(f"unrecognized arguments: {' '.join(extra)}")
        parser.print_help()
        return EXIT_USAGE
    if extra:  # named by the subcommand's parser: `xrayjax detect: error: ...`
        args._parser.error(f"unrecognized arguments: {' '.join(extra)}")
    prog = f"xrayjax {args.command}"
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        if args.debug:
            raise
        print(
            f"{prog}: interrupted (each output file is replaced only when complete; a series "
            "being written stays marked incomplete)",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    except SystemExit as stop:
        # A command that stops with a message (`raise SystemExit("--flag: ...")`).
        if isinstance(stop.code, int | None):
            raise
        print(f"{prog}: error: {' '.join(str(stop.code).split())}", file=sys.stderr)
        return EXIT_USAGE
    except _USER_ERRORS as error:
        if args.debug:
            raise
        print(f"{prog}: error: {_one_line(error)}", file=sys.stderr)
        return EXIT_USAGE
    except Exception as error:  # noqa: BLE001 - every other failure: one line and a hint
        if args.debug:
            raise
        print(
            f"{prog}: failed: {type(error).__name__}: {_one_line(error)} (rerun with "
            "--debug for the traceback)",
            file=sys.stderr,
        )
        return EXIT_FAILURE


if __name__ == "__main__":
    sys.exit(main())
