"""Test configuration: float64, strict promotion, warnings as errors.

jaxtyping's run-time shape checks are switched on for the whole package by
`--jaxtyping-packages=xrayjax,beartype.beartype` in pyproject.toml.
"""

import os
import pathlib
from collections.abc import Iterator

import jax
import pytest

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")
jax.config.update("jax_numpy_dtype_promotion", "strict")


def _gdxray_root() -> pathlib.Path | None:
    root = os.environ.get("XRAYJAX_GDXRAY")
    if root and pathlib.Path(root).is_dir():
        return pathlib.Path(root)
    return None


@pytest.fixture(scope="session", autouse=True)
def model_cache(tmp_path_factory) -> Iterator[pathlib.Path]:
    """The trained-model cache of the twin system (`XRAYJAX_CACHE`): a temporary folder for
    the whole session, so that no test writes into the user's cache."""
    folder = tmp_path_factory.mktemp("model-cache")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("XRAYJAX_CACHE", str(folder))
        yield folder


@pytest.fixture
def gdxray_root() -> pathlib.Path:
    """The GDXray root from XRAYJAX_GDXRAY; skips the test when it is absent."""
    root = _gdxray_root()
    if root is None:
        pytest.skip("GDXray not available: set XRAYJAX_GDXRAY to a GDXray root to run this test")
    return root
