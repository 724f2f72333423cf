"""The `xrayjax` command."""

from ._main import main as main
