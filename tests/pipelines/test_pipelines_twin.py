"""The twin system: its recipe files, the detection settings its inspections see, and the
cache of its trained models."""

import dataclasses
import pathlib

import jax
import numpy as np
import pytest

import xrayjax
from xrayjax import detection, pipelines, sim
from xrayjax.detection import detect


def _distinct_keypoints(d) -> list[int]:
    return [np.unique(np.asarray(d.votes.features)[s]).size for s in d.support]


@pytest.fixture(scope="module")
def razor(tmp_path_factory):
    """The quick razor-blade system, trained into a cache folder of its own."""
    cache = tmp_path_factory.mktemp("xrayjax-cache") / "models"
    return pipelines.twin_system("razor_blade", quick=True, cache=cache), cache


def _fake_training(model, calls):
    def train(crops, config, negatives=None):
        calls.append(len(crops))
        return model

    return train


def _must_not_train(*args, **kwargs):
    raise AssertionError("the detector was trained")


def _same_model(a, b) -> bool:
    return a.config == b.config and all(
        np.array_equal(np.asarray(x), np.asarray(y))
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
    )


def test_bag_views_detect_with_the_systems_support_floor(razor):
    system, _ = razor
    floor = system.detect_config.min_support
    assert system.detect_config.threshold == 0.0  # the inspection applies system.threshold
    bag = sim.make_bag(jax.random.key(3105), threat="razor_blade", textures="procedural")
    views = pipelines.BagViews(system, bag, 3105)
    image, P, truth, d = views.get(170.0)
    assert image.shape == system.rig.image_shape and P.shape == (3, 4) and truth.shape == (4,)
    # Every detection an inspection sees has the floor's distinct supporting keypoints,
    # counted from its votes; without the floor, weaker modes are there.
    assert d.boxes.shape[0] and min(_distinct_keypoints(d)) >= floor
    np.testing.assert_array_equal(d.distinct_support(), _distinct_keypoints(d))
    free = detect(system.model, image, dataclasses.replace(system.detect_config, min_support=1))
    assert min(_distinct_keypoints(free)) < floor
    # The detections are those of `detect` with the system's settings, and cached per angle.
    again = detect(system.model, image, system.detect_config)
    np.testing.assert_allclose(d.boxes, again.boxes)
    np.testing.assert_allclose(d.scores, again.scores)
    assert views.get(170.0 + 360.0)[3] is d and views.angles == [170.0]


def test_twin_system_trains_and_detects_with_its_recipe(razor):
    system, _ = razor
    recipe = pipelines.twin_recipe("razor_blade", quick=True)
    assert system.model.config == recipe.train
    assert system.detect_config == recipe.detect
    assert system.references.library.max_distance == recipe.pose_max_distance
    assert system.threshold == recipe.score_threshold
    assert system.inspection == recipe.inspection


@pytest.mark.parametrize("kind", sim.THREATS)
def test_twin_recipes_are_the_shipped_files(kind):
    path = pipelines.recipe_path(f"twin-{kind}")
    data = pipelines.load_recipe(path)
    recipe = pipelines.twin_recipe(kind)
    assert data["kind"] == kind and recipe.score_threshold == data["score_threshold"]
    assert recipe.train.codebook_size == data["train"]["codebook_size"]
    assert recipe.clutter_seeds == tuple(data["clutter_seeds"])
    assert recipe.train.object_size is None  # written "none"
    assert pipelines.twin_recipe(kind, recipe=path) == recipe
    assert pipelines.twin_recipe(kind, recipe=f"twin-{kind}") == recipe
    # Each file says which scripts chose it on which bags, and what they reached there.
    assert set(data["chosen_by"]) == {"detector", "score_threshold", "inspection"}
    assert data["split"]["detector"]["development"] and data["development"]
    # The inspection's settings are the file's [inspection] table, its threshold the score
    # threshold; the reference poses cover both sides of the face-on pose.
    inspection = recipe.inspection
    assert inspection.threshold == data["score_threshold"]
    assert {k: getattr(inspection, k) for k in data["inspection"]} == data["inspection"]
    sides = {detection.pose_state(np.deg2rad(g), 0.7)[-1] for g in recipe.reference_gammas}
    assert sides == {"1", "2"}


def test_quick_recipe_trains_less_and_detects_the_same():
    for kind in sim.THREATS:
        full, quick = pipelines.twin_recipe(kind), pipelines.twin_recipe(kind, quick=True)
        assert quick.detect == full.detect
        assert quick.score_threshold == full.score_threshold
        assert full.train_poses[: len(quick.train_poses)] == quick.train_poses
        assert len(quick.train.rotations) < len(full.train.rotations)
        assert quick.train.codebook_size < full.train.codebook_size
        # The quick table replaces train fields one by one: the others are the file's.
        assert (
            dataclasses.replace(
                quick.train, rotations=full.train.rotations, codebook_size=full.train.codebook_size
            )
            == full.train
        )
        assert quick.clutter_seeds == quick.negative_seeds == ()
        assert full.clutter_seeds and full.negative_seeds


def test_twin_recipe_rejects_an_unknown_threat():
    with pytest.raises(ValueError, match="kind: expected one of"):
        pipelines.twin_recipe("knife")


def _edited(
    tmp_path, old: str, new: str, recipe: str = "twin-handgun", name: str = "edited.toml"
) -> pathlib.Path:
    """A copy of `recipe`'s file, named `name`, with its one `old` replaced by `new`."""
    text = pipelines.recipe_path(recipe).read_text()
    assert text.count(old) == 1, old
    path = tmp_path / name
    path.write_text(text.replace(old, new))
    return path


@pytest.mark.parametrize(
    "old, new, message",
    [
        (
            "codebook_size = 1500",
            "codebook_size = 1500.5",
            r"\[train\] codebook_size: expected an integer",
        ),
        ("flip = true", "flip = 1", r"\[train\] flip: expected true or false"),
        ("flip = true", "flip = true\nsize = 3", r"\[train\] size: not a TrainConfig field"),
        (
            "min_support = 1",
            "min_support = 1\nthreshold = 2.0",
            r"\[detect\] threshold: set by the twin system",
        ),
        (
            "scale_range = [0.75, 1.35]",
            "scale_range = [0.75]",
            r"\[detect\] scale_range: expected a list of 2",
        ),
        (
            "scale_range = [0.75, 1.35]",
            'scale_range = "none"',
            r"\[detect\] scale_range: expected a list",
        ),
        (
            "pose_max_distance = 0.7",
            "pose_max_distance = 0.0",
            "pose_max_distance: expected a number > 0",
        ),
        (
            "pose_max_distance = 0.7",
            "pose_max_distance = nan",
            "pose_max_distance: expected a number",
        ),
        ("score_threshold = 2.5", 'score_threshold = "high"', "score_threshold: expected a number"),
        ("score_threshold = 2.5\n", "", "missing score_threshold"),
        (
            "negative_seeds = [1000, 1001]",
            "negative_seeds = [1000, -1]",
            "negative_seeds: expected seeds >= 0",
        ),
        (
            "[45.0, 0.0], [0.0, 20.0]",
            "[45.0], [0.0, 20.0]",
            "train_poses: expected a non-empty list",
        ),
        (
            'kind = "handgun"',
            'kind = "handgun"\nthreshold = 2.0',
            "threshold: not a twin recipe key",
        ),
        ('kind = "handgun"', 'kind = "razor_blade"', "kind: expected 'handgun'"),
    ],
)
def test_twin_recipe_names_the_file_and_the_key_of_a_bad_value(tmp_path, old, new, message):
    path = _edited(tmp_path, old, new)
    with pytest.raises(ValueError, match=rf"recipe edited\.toml: .*{message}"):
        pipelines.twin_recipe("handgun", recipe=path)


def test_twin_recipe_checks_the_quick_table(tmp_path):
    path = _edited(tmp_path, "codebook_size = 500", "codebook_size = 5.5")
    pipelines.twin_recipe("handgun", recipe=path)  # the full recipe does not read it
    with pytest.raises(ValueError, match=r"recipe edited\.toml: \[train\] codebook_size: exp"):
        pipelines.twin_recipe("handgun", quick=True, recipe=path)
    path = _edited(tmp_path, "[quick]\n", "[quick]\nkind = 'razor_blade'\n")
    with pytest.raises(ValueError, match=r"\[quick\] kind: not a setting it can replace"):
        pipelines.twin_recipe("handgun", quick=True, recipe=path)
    with pytest.raises(FileNotFoundError, match="no such file"):
        pipelines.twin_recipe("handgun", recipe=tmp_path / "missing.toml")


def test_cache_key_follows_the_recipe_content_quick_flag_and_packages(tmp_path, monkeypatch):
    shipped = pipelines.recipe_path("twin-handgun")
    key = pipelines.twin_model_key("handgun")
    copy = tmp_path / "copy.toml"
    copy.write_bytes(shipped.read_bytes())
    assert pipelines.twin_model_key("handgun", recipe=copy) == key  # content, not path
    assert pipelines.twin_model_key("handgun", quick=True) != key
    edited = _edited(tmp_path, "pose_max_distance = 0.7", "pose_max_distance = 0.8")
    assert pipelines.twin_model_key("handgun", recipe=edited) != key
    versions = {**xrayjax.package_versions(), "numpy": "0.0"}
    monkeypatch.setattr(xrayjax, "package_versions", lambda: versions)
    assert pipelines.twin_model_key("handgun") != key


def test_cache_folder_comes_from_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("XRAYJAX_CACHE", str(tmp_path))
    assert pipelines.twin_cache_dir() == tmp_path / "models"
    monkeypatch.delenv("XRAYJAX_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "user"))
    assert pipelines.twin_cache_dir() == tmp_path / "user" / "xrayjax" / "models"


def _files(cache: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path]:
    """The model file and the views file of the quick razor-blade system in `cache`."""
    (views,) = cache.glob("twin-razor_blade-quick-*.views.npz")
    model = views.with_name(views.name.removesuffix(".views.npz") + ".npz")
    assert model.is_file() and len(list(cache.glob("*.npz"))) == 2
    return model, views


def _same_system(a, b) -> bool:
    return (
        _same_model(a.model, b.model)
        and np.array_equal(a.q, b.q)
        and a.references.states == b.references.states
        and all(
            np.array_equal(np.asarray(x), np.asarray(y))
            for x, y in zip(
                jax.tree.leaves(a.references), jax.tree.leaves(b.references), strict=True
            )
        )
        and np.array_equal(a.diagram.transitions, b.diagram.transitions)
        and (a.threshold, a.detect_config) == (b.threshold, b.detect_config)
    )


def test_a_second_system_reads_the_cache(razor, monkeypatch, capsys):
    system, cache = razor
    model, _ = _files(cache)
    assert pipelines.twin_model_key("razor_blade", quick=True) in model.name
    assert not list(cache.glob(".*.part"))  # written atomically: no temporary file left
    monkeypatch.setattr(detection, "train_aism", _must_not_train)
    again = pipelines.twin_system("razor_blade", quick=True, verbose=True, cache=cache)
    assert _same_system(again, system)
    err = capsys.readouterr().err
    assert err.count("from the cache") == 2 and "reference poses" not in err
    # Through the environment: the models of the user cache are in $XRAYJAX_CACHE/models.
    monkeypatch.setenv("XRAYJAX_CACHE", str(cache.parent))
    assert _same_system(pipelines.twin_system("razor_blade", quick=True), system)


def test_a_corrupt_cache_file_is_rebuilt(razor, tmp_path, monkeypatch, capsys):
    system, cache = razor
    model, views = _files(cache)
    calls = []
    monkeypatch.setattr(detection, "train_aism", _fake_training(system.model, calls))
    # A damaged views file: rendered again, the model read from the cache.
    for name in (model, views):
        (tmp_path / name.name).write_bytes(name.read_bytes())
    (tmp_path / views.name).write_bytes(views.read_bytes()[:-100])
    with pytest.warns(RuntimeWarning, match="unreadable"):
        again = pipelines.twin_system("razor_blade", quick=True, verbose=True, cache=tmp_path)
    assert calls == [] and _same_system(again, system)
    assert "reference poses" in capsys.readouterr().err
    # A damaged model file: trained again, and the file replaced by the new model.
    (tmp_path / model.name).write_bytes(model.read_bytes()[:1000])
    with pytest.warns(RuntimeWarning, match="unreadable"):
        again = pipelines.twin_system("razor_blade", quick=True, verbose=True, cache=tmp_path)
    assert calls == [3] and _same_system(again, system)
    assert _same_model(detection.load(tmp_path / model.name), system.model)
    err = capsys.readouterr().err
    assert "razor_blade alone" in err and "training on 3 crops" in err and "kept in" in err
    # retrain: trained although the cache holds the model; no cache: trained every time.
    pipelines.twin_system("razor_blade", quick=True, cache=tmp_path, retrain=True)
    assert calls == [3, 3]
    pipelines.twin_system("razor_blade", quick=True, cache=tmp_path)
    assert calls == [3, 3]
    pipelines.twin_system("razor_blade", quick=True, cache=False)
    assert calls == [3, 3, 3]


def test_good_views_against_brute_force():
    rng = np.random.default_rng(0)
    scan = np.arange(0.0, 360.0, 10.0)
    for _ in range(20):
        vis = rng.random(36)
        a, b = pipelines.good_views(vis, scan)
        gap = abs((scan[a] - scan[b] + 180) % 360 - 180)
        # The best view, then the best of those at least 60 degrees from it.
        assert a == int(np.argmax(vis)) and gap >= 60
        far = [i for i in range(36) if abs((scan[i] - scan[a] + 180) % 360 - 180) >= 60]
        assert b == max(far, key=lambda i: vis[i])
        assert pipelines.good_views(vis, scan, count=1, highest=False) == [int(np.argmin(vis))]


def _family_edited(tmp_path, old: str, new: str) -> pathlib.Path:
    return _edited(tmp_path, old, new, "twin-handgun-family", "family.toml")


def test_family_recipe_names_its_members():
    data = pipelines.load_recipe("twin-handgun-family")
    recipe = pipelines.twin_recipe("handgun", recipe="twin-handgun-family")
    assert (recipe.members, recipe.member_seed) == (data["members"], data["member_seed"])
    refs = recipe.reference_threats()
    assert len(refs) == data["reference_members"]
    # the references are the first training members: member i of seed member_seed + i
    for i, member in enumerate(refs):
        want = sim.draw_parameters("handgun", data["member_seed"] + i)
        np.testing.assert_array_equal(np.asarray(member.parameters), np.asarray(want))
    quick = pipelines.twin_recipe("handgun", quick=True, recipe="twin-handgun-family")
    assert quick.members < recipe.members and quick.member_seed == recipe.member_seed
    # the procedural threat's recipes have no members
    assert pipelines.twin_recipe("handgun").members == 0
    assert pipelines.twin_recipe("handgun").reference_threats() is None


@pytest.mark.parametrize(
    "old, new, message",
    [
        ("members = 24", "members = -1", "members: expected an integer >= 0"),
        ("members = 24", "members = 2.5", "members: expected an integer"),
        ("reference_members = 3", "reference_members = 30", "reference_members: expected at most"),
        ("member_seed = 60000", "member_seed = 'a'", "member_seed: expected an integer"),
    ],
)
def test_family_recipe_names_a_bad_member_count(tmp_path, old, new, message):
    path = _family_edited(tmp_path, old, new)
    with pytest.raises(ValueError, match=f"recipe family.toml: {message}"):
        pipelines.twin_recipe("handgun", recipe=path)


def test_family_bag_holds_the_member_of_its_seed():
    bag = pipelines.family_bag(21001, "handgun", family=True)
    plain = pipelines.family_bag(21001, "handgun")
    assert isinstance(bag.threat, sim.Assembly) and isinstance(plain.threat, sim.Slabs)
    assert bag.threat_name == "handgun"
    want = sim.draw_parameters("handgun", 21001)
    np.testing.assert_array_equal(np.asarray(bag.threat.parameters), np.asarray(want))
    other = pipelines.family_bag(21002, "handgun", family=True)
    assert not np.array_equal(np.asarray(other.threat.parameters), np.asarray(want))
    # a bag of one seed draws the same member every time
    again = pipelines.family_bag(21001, "handgun", family=True)
    np.testing.assert_array_equal(np.asarray(again.threat.parameters), np.asarray(want))
    assert pipelines.family_bag(27001, None, family=True).threat is None


def test_training_renders_of_a_family_recipe_are_its_members():
    spec = pipelines.twin_recipe("handgun", quick=True, recipe="twin-handgun-family")
    scenes = spec.threat_scenes()
    assert len(scenes) == spec.members
    for i, scene in enumerate(scenes):
        want = sim.draw_parameters("handgun", spec.member_seed + i)
        np.testing.assert_array_equal(np.asarray(scene.threat.parameters), np.asarray(want))
    (plain,) = pipelines.twin_recipe("handgun").threat_scenes()
    assert isinstance(plain.threat, sim.Slabs)


def _rig_fields(rig) -> dict[str, float]:
    return {name: float(getattr(rig, name)) for name in pipelines.RIG_FIELDS}


def test_a_recipes_rig_table_sets_the_rig_of_its_system():
    data = pipelines.load_recipe("twin-razor_blade-family")
    spec = pipelines.twin_recipe("razor_blade", recipe="twin-razor_blade-family")
    want = _rig_fields(sim.Rig()) | {k: float(v) for k, v in data["rig"].items()}
    assert _rig_fields(spec.make_rig()) == want
    assert float(spec.make_rig().energy_kev) != float(sim.Rig().energy_kev)
    # the quick variant keeps the file's rig; a recipe without [rig] has the default rig
    quick = pipelines.twin_recipe("razor_blade", quick=True, recipe="twin-razor_blade-family")
    assert _rig_fields(quick.make_rig()) == want
    for kind in sim.THREATS:
        assert _rig_fields(pipelines.twin_recipe(kind).make_rig()) == _rig_fields(sim.Rig())


def _rig_edited(tmp_path, old: str, new: str) -> pathlib.Path:
    return _edited(tmp_path, old, new, "twin-razor_blade-family", "rig.toml")


@pytest.mark.parametrize(
    "new, message",
    [
        ("energy_kev = 5.0", r"\[rig\]: not a valid rig \(energy_kev: expected a value in \[10"),
        ("energy_kev = 'low'", r"\[rig\] energy_kev: expected a finite number >= 0, got 'low'"),
        ("energy_kev = inf", r"\[rig\] energy_kev: expected a finite number"),
        ("binning = 2", r"\[rig\] binning: not a field of sim.Rig a recipe may set"),
        ("photons = 0.0", r"\[rig\]: not a valid rig \(photons: expected a positive"),
        ("blur_mm = -1.0", r"\[rig\] blur_mm: expected a finite number >= 0, got -1.0"),
    ],
)
def test_a_bad_rig_table_is_named(tmp_path, new, message):
    # a new value replaces the energy; another field joins it
    replaced = new if new.startswith("energy_kev") else f"energy_kev = 35.0\n{new}"
    path = _rig_edited(tmp_path, "energy_kev = 35.0", replaced)
    with pytest.raises(ValueError, match=f"recipe rig.toml: {message}"):
        pipelines.twin_recipe("razor_blade", recipe=path)


def test_the_quick_table_may_replace_rig_fields(tmp_path):
    path = _rig_edited(tmp_path, "[quick]\n", "[quick.rig]\nblur_mm = 0.3\n\n[quick]\n")
    full = pipelines.twin_recipe("razor_blade", recipe=path).make_rig()
    quick = pipelines.twin_recipe("razor_blade", quick=True, recipe=path).make_rig()
    assert float(quick.blur_mm) == 0.3 and float(full.blur_mm) == float(sim.Rig().blur_mm)
    assert float(quick.energy_kev) == float(full.energy_kev) == 35.0


def test_training_renders_use_the_recipes_rig(monkeypatch):
    spec = pipelines.twin_recipe("razor_blade", quick=True, recipe="twin-razor_blade-family")
    seen = []

    class Rendered(Exception):
        """Raised in place of training: the renders are all this test needs."""

    def train(crops, config, negatives=None):
        seen.extend(crops)
        raise Rendered

    monkeypatch.setattr(detection, "train_aism", train)
    with pytest.raises(Rendered):
        pipelines.twin_detector("razor_blade", quick=True, recipe="twin-razor_blade-family")
    # the first render: the first member face-on, noise key the first split of key(7)
    scene = spec.threat_scenes()[0]
    gamma, tilt = spec.train_poses[0]
    _, key = jax.random.split(jax.random.key(7))

    def crop(rig):
        image = np.asarray(
            sim.render(scene, rig, np.deg2rad(gamma), key, tilt=np.deg2rad(tilt), quantize=True)
        )
        box = np.asarray(sim.threat_box(scene, rig, np.deg2rad(gamma), np.deg2rad(tilt)))
        return detection.crop_around(image, box)

    assert len(seen) == spec.members * len(spec.train_poses)
    np.testing.assert_array_equal(seen[0], crop(spec.make_rig()))
    assert not np.array_equal(seen[0], crop(sim.Rig()))
