"""Tests, benchmarks, paper_repro scripts and notebooks use xrayjax as its users do: through
the names each package's `__init__.py` re-exports, never a private module (`_rig`) or a
private name (`_residuals`), nor a private attribute of what they import from xrayjax
(`active._paper`, `cast_votes._cache_size`).

The check reads the source text: imports `from xrayjax... import ...` (also parenthesised
over several lines), `import xrayjax...`, dotted paths `xrayjax.pkg._mod` anywhere (strings
for `monkeypatch` included), and attributes `name._attr` of the names a file imports from
xrayjax.
"""

import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCANNED = ("tests/**/*.py", "benchmarks/**/*.py", "paper_repro/**/*.py", "notebooks/*.py")

PRIVATE = re.compile(r"_(?!_)\w*")  # `_rig`, not `__version__`
DOTTED = re.compile(r"\bxrayjax(?:\.\w+)*\._(?!_)\w*")
FROM_IMPORT = re.compile(
    r"^[ \t]*from[ \t]+(xrayjax(?:\.\w+)*)[ \t]+import[ \t]+(\([^)]*\)|.*)$", re.M
)
IMPORT = re.compile(r"^[ \t]*import[ \t]+(.*)$", re.M)


def _names(clause: str) -> list[tuple[str, str]]:
    """`(name, bound name)` of an import clause `a, b as c` (parentheses, comments allowed)."""
    clause = "\n".join(line.split("#")[0] for line in clause.strip("()").splitlines())
    out = []
    for item in clause.replace("\n", " ").split(","):
        parts = item.split()
        if parts:
            out.append((parts[0], parts[-1] if len(parts) == 3 and parts[1] == "as" else parts[0]))
    return out


def private_uses(source: str) -> list[tuple[int, str]]:
    """`(line, text)` of every use of a private xrayjax module or name in `source`."""
    hits = [(m.start(), m.group(0)) for m in DOTTED.finditer(source)]
    imported = set()  # names bound to what the file imports from xrayjax
    for m in FROM_IMPORT.finditer(source):
        module = m.group(1)
        for name, bound in _names(m.group(2)):
            if PRIVATE.fullmatch(name):
                hits.append((m.start(), f"from {module} import {name}"))
            elif not name.startswith("__"):
                imported.add(bound)
    for m in IMPORT.finditer(source):
        for name, bound in _names(m.group(1)):
            if name.startswith("xrayjax.") and bound != name:
                imported.add(bound)
    for name in imported:
        for m in re.finditer(rf"(?<![\w.]){re.escape(name)}\._(?!_)\w*", source):
            hits.append((m.start(), m.group(0)))
    return sorted({(source.count("\n", 0, start) + 1, text) for start, text in hits})


def test_the_scanner_finds_private_uses():
    # PKG stands for the package name, so that this file itself holds no private import.
    source = """
from PKG.active import _paper
from PKG.calibration._rig import rig_solver
from PKG.calibration import (
    StageRig,
    _refine,  # a comment
)
import PKG.sim._render as render
import PKG.active as act
from PKG import active, geometry as g
from PKG import __version__
from PKG.detection import cast_votes, detect as run
monkeypatch.setattr("PKG.pipelines._twin.render", None)
active._qlearning._value_iteration
g._epipolar.x, act._loop, PKG.__file__, active.PAPER_STATES, self._cache
cast_votes._cache_size(), run.__wrapped__, __version__._x, fig._suptitle
""".replace("PKG", "xrayjax")
    found = [text for _, text in private_uses(source)]
    assert found == [
        "from xrayjax.active import _paper",
        "xrayjax.calibration._rig",
        "from xrayjax.calibration import _refine",
        "xrayjax.sim._render",
        "xrayjax.pipelines._twin",
        "active._qlearning",
        "act._loop",
        "g._epipolar",
        "cast_votes._cache_size",
    ]


def test_no_private_xrayjax_imports_outside_the_package():
    this = pathlib.Path(__file__).resolve()
    found = []
    for pattern in SCANNED:
        for path in sorted(ROOT.glob(pattern)):
            if path.resolve() == this:
                continue
            for line, text in private_uses(path.read_text(encoding="utf-8")):
                found.append(f"{path.relative_to(ROOT)}:{line}: {text}")
    assert not found, "private xrayjax modules or names in use:\n" + "\n".join(found)
