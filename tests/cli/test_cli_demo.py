"""`xrayjax demo`: an inspection of a twin bag, its detector trained once and then read from
the model cache."""

import pytest

from xrayjax import detection
from xrayjax.cli import main

DEMO = ["demo", "--quick", "--max-views", "3", "--start", "60"]


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """The xrayjax cache of these tests ($XRAYJAX_CACHE)."""
    return tmp_path_factory.mktemp("demo-cache")


def _must_not_train(*args, **kwargs):
    raise AssertionError("the detector was trained")


def test_demo_command(cache, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("XRAYJAX_CACHE", str(cache))
    out = tmp_path / "demo.png"
    code = main([*DEMO, "--out", str(out)])
    captured = capsys.readouterr()
    text = captured.out
    assert code == 0 and out.is_file() and out.stat().st_size > 10_000
    assert "| state | -60 deg" in text and "next best view:" in text
    assert "view 1: gamma    60.0 deg" in text
    assert ("THREAT" in text) or ("no threat found" in text)
    assert "handgun alone" in captured.err and "kept in" in captured.err
    assert "view at 60 deg: rendered and scored" in captured.err
    assert len(list(cache.glob("models/twin-handgun-quick-*.views.npz"))) == 1
    assert len(list(cache.glob("models/twin-handgun-quick-*.npz"))) == 2  # the model and its views


def test_second_demo_reads_the_cache_and_retrain_trains(cache, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("XRAYJAX_CACHE", str(cache))
    if not list(cache.glob("models/twin-handgun-quick-*.npz")):
        assert main([*DEMO, "--out", str(tmp_path / "first.png")]) == 0
    capsys.readouterr()
    monkeypatch.setattr(detection, "train_aism", _must_not_train)
    assert main([*DEMO, "--out", str(tmp_path / "again.png")]) == 0
    captured = capsys.readouterr()
    assert captured.err.count("from the cache") == 2 and "view 1: gamma    60.0 deg" in captured.out
    (views,) = cache.glob("models/twin-handgun-quick-*.views.npz")
    model, calls = detection.load(str(views).removesuffix(".views.npz") + ".npz"), []

    def counted(*args, **kwargs):
        calls.append(1)
        return model

    monkeypatch.setattr(detection, "train_aism", counted)
    assert main([*DEMO, "--retrain", "--out", str(tmp_path / "retrained.png")]) == 0
    assert calls == [1] and "kept in" in capsys.readouterr().err


def test_demo_names_a_bad_recipe(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('kind = "handgun"\n')
    with pytest.raises(SystemExit, match=r"--recipe: bad\.toml: missing train_poses"):
        main([*DEMO, "--recipe", str(bad)])
    with pytest.raises(SystemExit, match="--recipe: no recipe named 'nothing'"):
        main([*DEMO, "--recipe", "nothing"])
