"""The `xrayjax` command."""

from ._checks import UsageError as UsageError
from ._main import main as main
