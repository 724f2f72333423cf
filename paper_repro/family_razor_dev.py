"""Detector settings for the razor-blade family (`recipes/twin-razor_blade-family.toml`),
compared on development bags only.

Each variant is the recipe with some settings replaced; its detector is trained as the
recipe's (`pipelines.twin_detector`: renders of the training members alone, training bags in
clutter, threat-free negatives) with the recipe's rig. Development bags: family bags (the
member of each bag's seed, `pipelines.family_bag`) of the protocol's development seeds
22001-22002 and of paper_repro/aism_twin.py's development seeds 3001-3004, and threat-free
bags 27001, 7101 and 7102; no bag of any table. Each bag is seen at 18 stage angles, 20 degrees
apart (noise key: the seed folded with the view's index).

The measure: the score threshold that lets at most one detection through on the threat-free
views (just above their second-highest score), then the views of the threat bags whose
strongest detection at or above it is the blade (a_o > 0.3: true views), and those whose
strongest is not (false alarms). Writes `family_razor_dev.{md,json}` into the results folder.
"""

import argparse
import json
import pathlib
import sys
import tempfile
import time

import jax
import numpy as np
from tqdm import tqdm

import xrayjax
from xrayjax import evaluation, pipelines, sim
from xrayjax.detection import detect

ROOT = pathlib.Path(__file__).resolve().parents[1]
RESULTS = ROOT / "paper_repro" / "results"
RECIPE = "twin-razor_blade-family"
THREAT_BAGS = (22001, 22002, 3001, 3002, 3003, 3004)
FREE_BAGS = (27001, 7101, 7102)
VIEWS_DEG = np.arange(0.0, 360.0, 20.0)
# name: settings replaced (top-level keys, or "train.<field>" / "detect.<field>").
VARIANTS = {
    "recipe": {},
    "min_support 2": {"detect.min_support": 2},
    "72 members": {"members": 72},
    "optical density": {"train.optical_density": True},
    "contrast threshold 0.01": {"train.contrast_threshold": 0.01},
    "codebook 3000 words": {"train.codebook_size": 3000},
}


def log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def variant_recipe(changes: dict, folder: pathlib.Path, name: str) -> pathlib.Path:
    data = pipelines.load_recipe(RECIPE)
    data.pop("path")
    for key, value in changes.items():
        table, _, field = key.rpartition(".")
        (data[table] if table else data)[field] = value
    path = folder / f"{name.replace(' ', '_')}.toml"
    pipelines.write_recipe(path, data)
    return path


def views(rig):
    """(seed, has threat, image, true box or None) of every development view."""
    out = []
    bags = [(s, "razor_blade") for s in THREAT_BAGS] + [(s, None) for s in FREE_BAGS]
    for seed, threat in tqdm(bags, desc="development views", unit="bag"):
        bag = pipelines.family_bag(seed, threat, family=True)
        for i, g in enumerate(np.deg2rad(VIEWS_DEG)):
            key = jax.random.fold_in(jax.random.key(seed), i)
            image = np.asarray(sim.render(bag, rig, g, key, quantize=True))
            box = None if threat is None else np.asarray(sim.threat_box(bag, rig, g), float)
            out.append((seed, threat is not None, image, box))
    return out


def score(model, config, dev_views) -> dict:
    free, top = [], []
    for seed, has_threat, image, box in tqdm(dev_views, desc="detecting", unit="view", leave=False):
        d = detect(model, image, config)
        scores, boxes = np.asarray(d.scores, float), np.asarray(d.boxes, float)
        if not has_threat:
            free += list(scores)
            continue
        if not scores.size:
            top.append((seed, -np.inf, False))
            continue
        k = int(np.argmax(scores))
        a_o = float(evaluation.box_overlaps(boxes[k : k + 1], box[None]).iou[0, 0])
        top.append((seed, float(scores[k]), a_o > 0.3))
    free = sorted(free, reverse=True)
    threshold = np.nextafter(free[1], np.inf) if len(free) >= 2 else 0.0
    kept = [(s, true) for s, value, true in top if value >= threshold]
    per_bag = {str(b): sum(true for s, true in kept if s == b) for b in THREAT_BAGS}
    return {
        "threshold": float(threshold),
        "true_views": sum(true for _, true in kept),
        "false_alarms": sum(not true for _, true in kept),
        "threat_views": len(top),
        "per_bag": per_bag,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=pathlib.Path, default=RESULTS, help="results folder")
    parser.add_argument("--only", nargs="*", default=None, help="variants to run (names)")
    args = parser.parse_args(argv)
    names = list(VARIANTS) if args.only is None else args.only
    unknown = [n for n in names if n not in VARIANTS]
    if unknown:
        parser.error(f"--only: unknown variants {unknown}; known: {list(VARIANTS)}")
    t0 = time.time()
    spec = pipelines.twin_recipe("razor_blade", recipe=RECIPE)
    dev_views = views(spec.make_rig())
    results = {}
    with tempfile.TemporaryDirectory() as folder:
        for name in names:
            t1 = time.time()
            path = variant_recipe(VARIANTS[name], pathlib.Path(folder), name)
            model = pipelines.twin_detector("razor_blade", recipe=path)
            config = pipelines.twin_recipe("razor_blade", recipe=path).detect
            results[name] = score(model, config, dev_views) | {"seconds": time.time() - t1}
            log(f"{name}: {results[name]}")
    n_threat = len(THREAT_BAGS) * len(VIEWS_DEG)
    n_free = len(FREE_BAGS) * len(VIEWS_DEG)
    lines = [
        "# Razor-blade family detector: settings on the development bags",
        "",
        f"Written by `paper_repro/family_razor_dev.py` (module docstring: bags and measure); "
        f"base recipe `recipes/{RECIPE}.toml`. {n_threat} views of {len(THREAT_BAGS)} family "
        f"bags with the blade, {n_free} threat-free views; the threshold lets at most one "
        "detection through on the threat-free views.",
        "",
        "| variant | threshold | true views | false alarms in threat bags | true views per bag "
        f"({', '.join(str(b) for b in THREAT_BAGS)}) | seconds |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in results.items():
        lines.append(
            f"| {name} | {r['threshold']:.3g} | {r['true_views']} of {r['threat_views']} | "
            f"{r['false_alarms']} | {' / '.join(str(v) for v in r['per_bag'].values())} | "
            f"{r['seconds']:.0f} |"
        )
    versions = xrayjax.package_versions()
    lines += [
        "",
        f"Runtime {time.time() - t0:.0f} s. Packages: "
        + ", ".join(f"{k} {v}" for k, v in versions.items())
        + ".",
        "",
    ]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "family_razor_dev.md").write_text("\n".join(lines))
    report = {"variants": {n: VARIANTS[n] for n in names}, "results": results}
    (args.out / "family_razor_dev.json").write_text(
        json.dumps(report | {"packages": versions}, indent=1)
    )
    log(f"wrote {args.out / 'family_razor_dev.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
