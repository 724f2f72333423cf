"""Recipes: settings chosen on data, kept as TOML files with the split that chose them and the
figures they reached (the repository's `recipes/` folder; read with the standard library)."""

import dataclasses
import math
import os
import pathlib
import re
import tomllib
import types
import typing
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


class _Reader:
    """Values of one recipe file, each checked as it is read: a bad value is a `ValueError`
    naming the file, the key, what was expected and what the file holds.

    `path` is the file (its name starts every message; None: no file, for a table given
    directly); a `key` is spelled as the file has it: `score_threshold`, `[train] flip`,
    `[[looks]] 2 min_support`.
    """

    def __init__(self, path: str | os.PathLike | None = None):
        self.name = None if path is None else pathlib.Path(path).name

    def where(self, key: str) -> str:
        return key if self.name is None else f"recipe {self.name}: {key}"

    def error(self, key: str, message: str) -> ValueError:
        return ValueError(f"{self.where(key)}: {message}" if key else self.where(message))

    def fail(self, key: str, expected: str, value: Any):
        raise self.error(key, f"expected {expected}, got {value!r}")

    def keys(self, table: str, values: dict, known: tuple[str, ...], what: str) -> None:
        """Every key of `values` (the table `table`, "" for the file's top level) is `known`."""
        for key in values:
            if key not in known:
                raise self.error(
                    f"{table} {key}".lstrip(), f"not {what} (known: {', '.join(known)})"
                )

    def table(self, key: str, value: Any, what: str = "a table") -> dict:
        if not isinstance(value, dict):
            self.fail(key, what, value)
        return value

    def number(
        self,
        key: str,
        value: Any,
        low: float = -math.inf,
        high: float = math.inf,
        above: bool = False,
        finite: bool = False,
    ) -> float:
        """A number (an integer or a float, never NaN) in [low, high] (> low if `above`;
        not infinite if `finite`), as a float."""
        expected = "a finite number" if finite else "a number"
        if above:
            expected += f" > {low:g}"
        elif low > -math.inf and high < math.inf:
            expected += f" in [{low:g}, {high:g}]"
        elif low > -math.inf:
            expected += f" >= {low:g}"
        elif high < math.inf:
            expected += f" <= {high:g}"
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(key, expected, value)
        if math.isnan(value):
            self.fail(key, f"{expected} (not NaN)", value)
        within = low < value <= high if above else low <= value <= high
        if not within or (finite and math.isinf(value)):
            self.fail(key, expected, value)
        return float(value)

    def integer(self, key: str, value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(key, "an integer", value)
        return int(value)

    def boolean(self, key: str, value: Any) -> bool:
        if not isinstance(value, bool):
            self.fail(key, "true or false", value)
        return value

    def text(self, key: str, value: Any) -> str:
        if not isinstance(value, str) or not value:
            self.fail(key, "a non-empty string", value)
        return value

    def listed(self, key: str, value: Any) -> list:
        if not isinstance(value, list):
            self.fail(key, "a list", value)
        return value

    def seeds(self, key: str, value: Any) -> tuple[int, ...]:
        seeds = tuple(self.integer(key, s) for s in self.listed(key, value))
        if any(s < 0 for s in seeds):
            self.fail(key, "seeds >= 0", value)
        return seeds

    def angles(self, key: str, value: Any) -> tuple[float, ...]:
        if not self.listed(key, value):
            self.fail(key, "a non-empty list of angles (degrees)", value)
        return tuple(self.number(key, a) for a in value)

    def poses(self, key: str, value: Any) -> tuple[tuple[float, float], ...]:
        pairs = self.listed(key, value)
        if not pairs or any(not isinstance(p, list) or len(p) != 2 for p in pairs):
            self.fail(key, "a non-empty list of [stage angle, tilt] pairs (degrees)", value)
        return tuple((self.number(key, g), self.number(key, t)) for g, t in pairs)

    def field(self, key: str, hint: Any, value: Any) -> Any:
        """A value of a configuration field of type `hint`: "none" for None (TOML has no
        null), a list for a tuple, an integer for a float."""
        args = typing.get_args(hint)
        if typing.get_origin(hint) in (typing.Union, types.UnionType) and type(None) in args:
            if value == "none":
                return None
            (inner,) = (a for a in args if a is not type(None))
            return self.field(key, inner, value)
        if hint is bool:
            return self.boolean(key, value)
        if hint is int:
            return self.integer(key, value)
        if hint is float:
            return self.number(key, value)
        if hint is str:
            if not isinstance(value, str):
                self.fail(key, "a string", value)
            return value
        if typing.get_origin(hint) is tuple:
            items = self.listed(key, value)
            if len(args) == 2 and args[1] is Ellipsis:
                return tuple(self.field(key, args[0], v) for v in items)
            if len(items) != len(args):
                self.fail(key, f"a list of {len(args)} values", value)
            return tuple(self.field(key, a, v) for a, v in zip(args, items, strict=True))
        raise TypeError(f"{self.where(key)}: cannot read a {hint} from a recipe")

    def config(
        self,
        table: str,
        cls: type,
        values: Any,
        fixed: dict[str, Any] | None = None,
        fixed_by: str = "the caller",
    ) -> Any:
        """`cls(**values, **fixed)` for the table `table` of `cls` fields, every value checked
        against the field's type (`field`), then by `cls` itself; a field of `fixed` is set
        by `fixed_by` and may not be in the table."""
        fixed = {} if fixed is None else fixed
        self.table(table, values, f"a table of {cls.__name__} fields")
        hints = typing.get_type_hints(cls)
        fields = tuple(sorted(f.name for f in dataclasses.fields(cls)))
        self.keys(table, values, fields, f"a {cls.__name__} field")
        for key in values:
            if key in fixed:
                raise self.error(
                    f"{table} {key}".lstrip(),
                    f"set by {fixed_by} ({key} = {fixed[key]!r}); leave it out",
                )
        kwargs = {k: self.field(f"{table} {k}".lstrip(), hints[k], v) for k, v in values.items()}
        try:
            return cls(**kwargs, **fixed)
        except (ValueError, TypeError) as error:
            raise ValueError(f"{self.where(table)} {error}".lstrip()) from None


def config_from_table(cls: type, table: Any, where: str = "") -> Any:
    """`cls(**table)` for a TOML table of configuration fields (`TrainConfig`,
    `DetectConfig`, `InspectionConfig`, ...): lists for tuples, the string "none" for `None`
    (TOML has no null), integers for floats. A value of the wrong type, an unknown field or
    a value `cls` rejects is a `ValueError` naming `where` (e.g. "recipe r.toml: [train]")
    and the field."""
    return _Reader().config(where, cls, table)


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
