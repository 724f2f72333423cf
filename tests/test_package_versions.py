"""`xrayjax.package_versions`: what a results file records about the run's packages."""

import cv2
import jax
import numpy as np
import skimage

import xrayjax


def test_package_versions_are_those_imported():
    versions = xrayjax.package_versions()
    assert versions["xrayjax"] == xrayjax.__version__
    assert versions["jax"] == jax.__version__
    assert versions["numpy"] == np.__version__
    assert versions["scikit-image"] == skimage.__version__
    # The wheel's version carries a build number after OpenCV's own.
    assert versions["opencv-python-headless"].startswith(cv2.__version__)


def test_package_versions_names_a_missing_package_none(monkeypatch):
    monkeypatch.setattr(xrayjax, "_RESULT_PACKAGES", ("jax", "no-such-package-xyz"))
    assert xrayjax.package_versions() == {"jax": jax.__version__, "no-such-package-xyz": None}
