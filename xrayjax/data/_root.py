"""Where the GDXray data set lives."""

import os
import pathlib


def default_gdxray_root(root: str | os.PathLike | None = None) -> pathlib.Path:
    """The GDXray root: `root` if given, else `$XRAYJAX_GDXRAY`, else `~/GDXray`.

    The folder is not required to exist; readers check and say what is missing.
    """
    if root is not None:
        return pathlib.Path(root).expanduser()
    env = os.environ.get("XRAYJAX_GDXRAY")
    if env:
        return pathlib.Path(env).expanduser()
    return pathlib.Path("~/GDXray").expanduser()
