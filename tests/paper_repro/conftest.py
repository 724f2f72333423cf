"""The paper_repro scripts, loaded as modules for their tests."""

import importlib.util

import pytest

from xrayjax.cli._cmd_repro import paper_repro_dir


def _load(name: str):
    spec = importlib.util.spec_from_file_location(
        f"{name}_under_test", paper_repro_dir() / f"{name}.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def aism_gdxray():
    return _load("aism_gdxray")


@pytest.fixture(scope="module")
def aism_twin():
    return _load("aism_twin")
