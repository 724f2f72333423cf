"""`xrayjax simulate` checks the free disk space before any work: a series that cannot fit
is refused with one line naming `--views`, the space it needs and the space free."""

import collections
import re
import shutil

import jax.numpy as jnp
import numpy as np
import pytest

import xrayjax.sim
from xrayjax.cli import main
from xrayjax.data import series_size_bytes
from xrayjax.sim import Rig

Usage = collections.namedtuple("Usage", "total used free")


def _free(monkeypatch, free):
    """`shutil.disk_usage` reporting `free` bytes free, and the paths it was asked about."""
    asked = []

    def disk_usage(path):
        asked.append(path)
        return Usage(10 * free + 1, 9 * free, free)

    monkeypatch.setattr(shutil, "disk_usage", disk_usage)
    return asked


def _no_work(monkeypatch):
    def fail(*args, **kwargs):
        raise AssertionError("work began before the disk space was checked")

    monkeypatch.setattr(xrayjax.sim, "make_bag", fail)
    monkeypatch.setattr(xrayjax.sim, "render", fail)


def _noise_views(monkeypatch):
    """A stand-in renderer of uniform noise (what PNG compresses least) and bag."""
    rng = np.random.default_rng(0)
    monkeypatch.setattr(
        xrayjax.sim,
        "render",
        lambda scene, rig, gamma, key, quantize=False: jnp.asarray(
            rng.integers(0, 256, size=rig.image_shape, dtype=np.uint8)
        ),
    )
    monkeypatch.setattr(xrayjax.sim, "make_bag", lambda *a, **k: None)
    monkeypatch.setattr(
        xrayjax.sim, "threat_box", lambda scene, rig, gamma: jnp.asarray([1.0, 2, 30, 40])
    )


def test_huge_views_refused_before_any_work(tmp_path, capsys, monkeypatch):
    asked = _free(monkeypatch, 50 * 10**9)  # 50 GB free
    _no_work(monkeypatch)
    out = tmp_path / "Baggages"
    assert main(["simulate", "--views", "1000000", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith("xrayjax simulate: error: --views: 1000000 views of 672 x 552 px")
    assert err[0].endswith("has 50.0 GB free; give fewer or free some space")
    # 10^6 views of 672 x 552 px (binning 4) are 370.9 GB of raw 8-bit pixels.
    needed = float(re.search(r"needs up to ([0-9.]+) GB", err[0]).group(1))
    assert 370.9 <= needed <= 1.01 * 370.9
    assert asked == [tmp_path]  # the nearest existing folder of OUT/B9001
    assert not out.exists()


def test_estimate_bounds_a_written_series_of_incompressible_views(tmp_path, capsys, monkeypatch):
    """The estimate is an upper bound of what a series of noise images takes, and a tight
    one: within 1% per view of the PNG files cv2 writes."""
    _noise_views(monkeypatch)
    views, binning = 3, 16
    args = ["simulate", "--views", str(views), "--binning", str(binning), "--out", str(tmp_path)]
    assert main(args) == 0
    capsys.readouterr()
    files = list((tmp_path / "B9001").iterdir())
    pngs = [f.stat().st_size for f in files if f.suffix == ".png"]
    assert len(pngs) == views
    rows, cols = Rig(binning=binning).image_shape
    per_view = series_size_bytes(rows, cols, 1) - series_size_bytes(rows, cols, 0)
    assert max(pngs) <= per_view <= 1.01 * min(pngs) + 1024
    assert sum(f.stat().st_size for f in files) <= series_size_bytes(rows, cols, views)


@pytest.mark.parametrize("margin, status", [(0, 0), (-1, 2)])
def test_series_that_just_fits_runs(tmp_path, capsys, monkeypatch, margin, status):
    _noise_views(monkeypatch)
    rows, cols = Rig(binning=16).image_shape
    _free(monkeypatch, series_size_bytes(rows, cols, 2) + margin)
    args = ["simulate", "--views", "2", "--binning", "16", "--out", str(tmp_path)]
    assert main(args) == status
    err = capsys.readouterr().err
    assert ("--views: 2 views of 168 x 138 px needs up to" in err) == (status == 2)
    assert (tmp_path / "B9001").exists() == (status == 0)
