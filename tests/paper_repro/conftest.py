"""The paper_repro scripts, loaded as modules for their tests."""

import importlib.util
import pathlib

import pytest

PAPER_REPRO = pathlib.Path(__file__).resolve().parents[2] / "paper_repro"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"{name}_under_test", PAPER_REPRO / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def aism_gdxray():
    return _load("aism_gdxray")


@pytest.fixture(scope="module")
def aism_twin():
    return _load("aism_twin")


@pytest.fixture(scope="module")
def paper_experiment():
    return _load("paper_experiment")


@pytest.fixture(scope="module")
def active_twin():
    return _load("active_twin")


@pytest.fixture(scope="module")
def pose_confusion():
    return _load("pose_confusion")


@pytest.fixture(scope="module")
def threat_realism():
    return _load("threat_realism")


@pytest.fixture(scope="module")
def family_razor_dev():
    return _load("family_razor_dev")
