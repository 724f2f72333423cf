"""Recipes: settings chosen on data, kept as TOML files with the split that chose them and the
figures they reached (the repository's `recipes/` folder; read with the standard library)."""

import math
import os
import pathlib
import re
import tomllib
from typing import Any

_HERE = pathlib.Path(__file__).resolve().parent


def recipe_dirs() -> tuple[pathlib.Path, ...]:
    """Where named recipes are looked for: `$XRAYJAX_RECIPES` (if set), the recipes shipped
    with the package, and the `recipes/` folder of a source checkout."""
    dirs = []
    if os.environ.get("XRAYJAX_RECIPES"):
        dirs.append(pathlib.Path(os.environ["XRAYJAX_RECIPES"]))
    dirs += [_HERE.parent / "_recipes", _HERE.parent.parent / "recipes"]
    return tuple(d for d in dirs if d.is_dir())


def recipe_names() -> tuple[str, ...]:
    """The names of the recipes found in `recipe_dirs()`."""
    return tuple(sorted({p.stem for d in recipe_dirs() for p in d.glob("*.toml")}))


def recipe_path(recipe: str | os.PathLike) -> pathlib.Path:
    """The file of a recipe given by name (e.g. "twin-paper-protocol") or path."""
    path = pathlib.Path(recipe)
    if path.suffix == ".toml" or path.is_file():
        if not path.is_file():
            raise FileNotFoundError(f"recipe: no such file {str(path)!r}")
        return path
    for d in recipe_dirs():
        if (d / f"{recipe}.toml").is_file():
            return d / f"{recipe}.toml"
    raise ValueError(f"recipe: no recipe named {str(recipe)!r}; known: {', '.join(recipe_names())}")


def load_recipe(recipe: str | os.PathLike) -> dict[str, Any]:
    """A recipe's settings (a dict of the TOML file's tables), with its `path` added."""
    path = recipe_path(recipe)
    with open(path, "rb") as f:
        try:
            data = tomllib.load(f)
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"recipe: {path.name} is not valid TOML ({e})") from None
    data["path"] = str(path)
    return data


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        if math.isnan(v):
            raise ValueError("recipe values must not be NaN")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(f"recipe values: cannot write {type(v).__name__}")


def _key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else _value(str(k))


def dumps_recipe(data: dict[str, Any], header: str = "") -> str:
    """TOML text of nested dicts of numbers, strings, booleans and lists (tables after
    plain keys), with `header` as leading comment lines."""
    lines = [f"# {line}".rstrip() for line in header.splitlines()]

    def table(prefix: str, d: dict[str, Any]):
        plain = {k: v for k, v in d.items() if not isinstance(v, dict)}
        if prefix and plain:
            lines.extend(["", f"[{prefix}]"])
        for k, v in plain.items():
            lines.append(f"{_key(k)} = {_value(v)}")
        for k, v in d.items():
            if isinstance(v, dict):
                table(f"{prefix}.{_key(k)}" if prefix else _key(k), v)

    table("", {k: v for k, v in data.items() if k != "path"})
    return "\n".join(lines) + "\n"


def write_recipe(path: str | os.PathLike, data: dict[str, Any], header: str = "") -> None:
    """Write a recipe (`dumps_recipe`) atomically: a temporary file, then renamed. The text
    is read back with `tomllib` before the rename, so a file that would not load is never
    written."""
    path = pathlib.Path(path)
    text = dumps_recipe(data, header)
    tomllib.loads(text)
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(text)
    tmp.replace(path)
