"""`paper_repro/table1.py` writes Table 1 equal to the paper's, Table 2 and the ablation."""

import importlib.util
import json
import pathlib

import numpy as np
import pytest

from xrayjax import active

PAPER_REPRO = pathlib.Path(__file__).resolve().parents[2] / "paper_repro"


@pytest.fixture(scope="module")
def table1():
    spec = importlib.util.spec_from_file_location("table1_under_test", PAPER_REPRO / "table1.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def markdown_table(text: str, heading: str) -> np.ndarray:
    """The numbers of the first Markdown table under `heading` (its row labels dropped)."""
    lines = [line.strip() for line in text.split(heading, 1)[1].splitlines()[1:]]
    first = next(k for k, line in enumerate(lines) if line.startswith("|"))
    table = []
    for line in lines[first + 2 :]:  # past the header and the separator
        if not line.startswith("|"):
            break
        table.append([float(c) for c in line.strip("|").split("|")[1:]])
    return np.array(table)


def test_table1_written_equals_the_paper(table1, tmp_path):
    assert table1.main(["--small", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "table1.json").read_text())
    assert report["package_versions"]["jax"]
    assert np.array_equal(np.asarray(report["table1"]["computed"]), active.PAPER_TABLE1)
    assert report["table1"]["array_equal"] and report["eq2_alpha1"]["array_equal"]
    assert report["policy_equals_table2"]
    assert report["route"] == {"states": ["DE1", "D1", "GP"], "rotations_deg": [-30.0, 60.0]}
    text = (tmp_path / "table1.md").read_text()
    computed = markdown_table(text, "## Table 1, computed")
    printed = markdown_table(text, "## Table 1, as printed in the paper")
    assert np.array_equal(computed, active.PAPER_TABLE1)
    assert np.array_equal(printed, active.PAPER_TABLE1)
    assert "Equal (`np.array_equal`): **True**" in text
    assert report["ablation"]["discounts"] == [k / 10 for k in range(11)]
    assert report["ablation"]["route_from_DE1"][-1] is None  # eta = 1: the policy cycles
    assert (tmp_path / "table1_eta.png").stat().st_size > 0
