"""Every notebook runs top to bottom (with XRAYJAX_SMALL=1) and ends with an assertion; each
.ipynb holds the same cells as its jupytext percent script and no outputs; the notebooks are
numbered in reading order (`NN_name`) and use xrayjax only through its public names."""

import ast
import pathlib
import re

import jupytext
import nbclient
import pytest

NOTEBOOKS = sorted((pathlib.Path(__file__).resolve().parents[2] / "notebooks").glob("*.py"))
NUMBERED = re.compile(r"\d\d_[a-z0-9]+(?:_[a-z0-9]+)*")


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def private_uses(source: str) -> list[str]:
    """Every use of a private xrayjax module or name in `source` (Python code): imports of a
    private module of the package or of a private name from it, and private attributes
    `x._attr` of the names that the code binds to something imported from the package."""
    tree = ast.parse(source)
    found, bound = [], set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] != "xrayjax":
                    continue
                if any(_private(part) for part in alias.name.split(".")):
                    found.append(f"import {alias.name}")
                bound.add((alias.asname or alias.name).split(".")[0])
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "xrayjax":
            if any(_private(part) for part in node.module.split(".")):
                found.append(f"from {node.module} import ...")
            for alias in node.names:
                if _private(alias.name):
                    found.append(f"from {node.module} import {alias.name}")
                bound.add(alias.asname or alias.name)
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and _private(node.attr):
            root = node.value
            while isinstance(root, ast.Attribute):
                root = root.value
            if isinstance(root, ast.Name) and root.id in bound:
                found.append(f"{ast.unparse(node)}")
    return sorted(set(found))


def test_notebooks_exist():
    assert len(NOTEBOOKS) >= 5


def test_notebooks_are_numbered_in_reading_order():
    stems = [p.stem for p in NOTEBOOKS]
    assert [s for s in stems if not NUMBERED.fullmatch(s)] == [], "expected NN_name.py"
    numbers = [s[:2] for s in stems]
    assert len(set(numbers)) == len(numbers), f"two notebooks share a number: {stems}"


def test_private_use_finder():
    # PKG stands for the package name, so that this file itself holds no private import.
    source = """
import numpy as np
import PKG.active._paper
import PKG.plot as xplot
from PKG import active, geometry as xg, __version__
from PKG.sim import _render
from PKG.pipelines._twin import twin_system
from PKG.detection import detect
active._paper.PAPER_EDGES
xg._epipolar.epipolar_distance(F, a, b)
xplot.plot_q_matrix._cache
detect._cache_size()
np._core, self._x, active.PAPER_STATES, __version__.__doc__
""".replace("PKG", "xrayjax")
    expected = [
        "active._paper",
        "detect._cache_size",
        "from PKG.pipelines._twin import ...",
        "from PKG.sim import _render",
        "import PKG.active._paper",
        "xg._epipolar",
        "xplot.plot_q_matrix._cache",
    ]
    assert private_uses(source) == [e.replace("PKG", "xrayjax") for e in expected]


@pytest.mark.parametrize("script", NOTEBOOKS, ids=lambda p: p.stem)
def test_no_private_xrayjax_names(script):
    assert private_uses(script.read_text(encoding="utf-8")) == []


@pytest.mark.parametrize("script", NOTEBOOKS, ids=lambda p: p.stem)
def test_ends_with_an_assertion(script):
    code = [c for c in jupytext.read(script).cells if c.cell_type == "code"]
    assert code, "no code cell"
    last = ast.parse(code[-1].source)
    assert any(isinstance(n, ast.Assert) for n in ast.walk(last)), "the last cell asserts nothing"


@pytest.mark.parametrize("script", NOTEBOOKS, ids=lambda p: p.stem)
def test_pair_in_sync(script):
    ipynb = script.with_suffix(".ipynb")
    assert ipynb.is_file(), f"{ipynb.name} missing: run jupytext --to ipynb {script.name}"
    a, b = jupytext.read(script), jupytext.read(ipynb)
    assert [(c.cell_type, c.source) for c in a.cells] == [(c.cell_type, c.source) for c in b.cells]
    assert not any(c.get("outputs") for c in b.cells if c.cell_type == "code"), "outputs committed"


@pytest.fixture(scope="session")
def xrayjax_cache(tmp_path_factory):
    """One fresh xrayjax cache for the session's notebooks: what one notebook trains or
    records (kept under its settings and package versions) the next one reuses, and nothing
    comes from an earlier run of other code."""
    return tmp_path_factory.mktemp("xrayjax_cache")


@pytest.mark.parametrize("script", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs(script, tmp_path, monkeypatch, xrayjax_cache):
    monkeypatch.setenv("XRAYJAX_SMALL", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.setenv("XRAYJAX_CACHE", str(xrayjax_cache))
    nb = jupytext.read(script)
    client = nbclient.NotebookClient(
        nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    client.execute()  # raises CellExecutionError with the failing cell's traceback
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(c.execution_count for c in code)
    printed = "".join(
        o.get("text", "") for c in code for o in c.outputs if o.get("output_type") == "stream"
    )
    assert printed.strip(), "the notebook printed nothing"
