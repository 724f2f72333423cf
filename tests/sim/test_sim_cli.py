"""`xrayjax simulate` writes a GDXray-style series that the GDXray reader reads back."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from xrayjax import sim
from xrayjax.cli import main
from xrayjax.data import GDXray


def test_simulate_round_trip_through_the_gdxray_reader(tmp_path, capsys):
    args = ["simulate", "--views", "3", "--step-deg", "5", "--binning", "16", "--seed", "4"]
    args += ["--clutter", "2", "--textures", "procedural", "--series", "B9002"]
    assert main(args + ["--out", str(tmp_path / "Baggages")]) == 0
    captured = capsys.readouterr()
    assert "wrote 3 images" in captured.out
    assert "rendering" in captured.err and "3/3" in captured.err  # the progress bar (tqdm)
    data = GDXray(tmp_path)
    assert data.series("Baggages") == ["B9002"]
    assert data.image_numbers("B9002") == [1, 2, 3]
    # the same bag and noise, rendered directly
    rig = sim.Rig(binning=16)
    bag_key, noise_key = jax.random.split(jax.random.key(4))
    scene = sim.make_bag(bag_key, "handgun", n_clutter=2, rig=rig, textures="procedural")
    gammas = jnp.asarray(np.deg2rad([0.0, 5.0, 10.0]))
    images, boxes, P = sim.sequence(scene, rig, gammas, noise_key)
    truth = data.ground_truth("B9002")
    np.testing.assert_allclose(data.stage_angles("B9002"), np.deg2rad([0.0, 5.0, 10.0]))
    np.testing.assert_allclose(data.projections("B9002"), np.asarray(P), rtol=1e-6)
    for k in (1, 2, 3):
        np.testing.assert_array_equal(data.load_image("B9002", k), np.asarray(images[k - 1]))
        np.testing.assert_allclose(truth[k], np.asarray(boxes[k - 1])[None], atol=1e-4)


def test_simulate_rejects_bad_arguments(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        main(["simulate", "--views", "0", "--out", str(tmp_path)])
    assert stop.value.code == 2 and "--views: expected an integer >= 1" in capsys.readouterr().err
    assert main(["simulate", "--series", "bag1", "--out", str(tmp_path)]) == 2
    assert "--series: expected a name like B9001" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # nothing made
