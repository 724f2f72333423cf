"""The paper's experiment (sec. 4, Tables 3 and 4, Figs. 10 and 12) on digital-twin recorded
sequences: per threat, bags turned in 180 steps of 2 degrees, every view starting one
inspection of the Fig. 2 loop (`xrayjax.active.paper_inspect`), the pose states of the paper's
groups (`paper_reference_poses`, eq. 1) and its Q-learned next best view (Table 1 / 2).

    python paper_repro/paper_experiment.py --choose          # development split -> recipe
    python paper_repro/paper_experiment.py [--bags N]        # test split -> tables
    python paper_repro/paper_experiment.py --small           # a quick run (CI)

`--choose` replays the development sequences over a grid of settings and writes the chosen
ones, with the split and the figures they reached, to recipes/twin-paper-protocol.toml; the
test run reads them from there (`--recipe`) and never chooses anything. Detections are
computed once per view and cached (`--cache`, default outputs/paper_experiment/), so that
every method and start replays on the same detections. Writes
paper_repro/results/paper_experiment{_small,_dev}.{md,json} and paper_experiment_bars.png.
Every image is a twin render (no GDXray pixel is involved).
"""

import argparse
import hashlib
import itertools
import json
import pathlib
import sys
import time

import jax
import numpy as np
from tqdm import tqdm

import xrayjax
from xrayjax import active, geometry as xg, pipelines, sim
from xrayjax.detection import load as load_model, save as save_model
from xrayjax.evaluation import confusion_matrix, iou_matrix

ROOT = pathlib.Path(__file__).resolve().parents[1]
RESULTS = ROOT / "paper_repro" / "results"
RECIPE = ROOT / "recipes" / "twin-paper-protocol.toml"
FAMILY_RECIPE = ROOT / "recipes" / "twin-paper-protocol-family.toml"
THREATS = ("handgun", "razor_blade")
# Bag seeds of the two splits, disjoint from every other script's bags (paper_repro/*.py use
# seeds below 10000).
SPLITS = {
    "dev": {"handgun": 21001, "razor_blade": 22001, None: 27001},
    "test": {"handgun": 21101, "razor_blade": 22101, None: 27101},
}
PAPER = {  # Tables 3 and 4 (Pr, Re, F1 at a_o > 0.3, 0.4, 0.5)
    "handgun": {
        "single view": [
            (0.3300, 0.1850, 0.2371),
            (0.2650, 0.1550, 0.1956),
            (0.0750, 0.0450, 0.0563),
        ],
        "Q-active": [(0.8250, 0.6650, 0.7364), (0.6050, 0.4900, 0.5415), (0.1750, 0.1400, 0.1556)],
        "R-active": [(0.5200, 0.4150, 0.4616), (0.4300, 0.2950, 0.3499), (0.1150, 0.0950, 0.1040)],
    },
    "razor_blade": {
        "single view": [
            (0.4750, 0.3250, 0.3859),
            (0.4650, 0.3200, 0.3791),
            (0.4350, 0.3000, 0.3551),
        ],
        "Q-active": [(0.5550, 0.5300, 0.5422), (0.5550, 0.5300, 0.5422), (0.5200, 0.4950, 0.5072)],
        "Q-active + G": [(1.0, 0.8150, 0.8981), (1.0, 0.8150, 0.8981), (0.9500, 0.7700, 0.8506)],
        "R-active + G": [
            (0.9150, 0.6400, 0.7532),
            (0.9150, 0.6400, 0.7532),
            (0.8500, 0.6100, 0.7103),
        ],
    },
}
# The quick run's reference poses: the face-on alpha and two betas of each gamma group.
SMALL_REFERENCES = {"alphas": (180.0,), "betas": (0.0, 60.0)}
# The D moves the development grid chooses from (PaperLoopConfig.nd_move), the paper's
# "arbitrary new position" first (a tie keeps it).
ND_MOVES = ("new", "spread")
PLAIN_KEYS = ("score_threshold", "pose_max_distance", "nd_move")
ROWS = (  # label, strategy, G
    ("single view", "single", False),
    ("Q-active", "q", False),
    ("R-active", "random", False),
    ("Q-active + G", "q", True),
    ("R-active + G", "random", True),
)


def log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def bags_of(split: str, kind: str, n_bags: int, n_free: int):
    seeds = SPLITS[split]
    return [(seeds[kind] + i, kind) for i in range(n_bags)] + [
        (seeds[None] + i, None) for i in range(n_free)
    ]


def detector_recipe_of(kind, args):
    """The detector's recipe name: `twin-<kind>` (None: the default), with --family
    `twin-<kind>-family`."""
    return f"twin-{kind}-family" if args.family else None


def cache_key(kind, seed, threat, args) -> str:
    """What a cached sequence depends on: the bag, the sequence, the run's size (quick
    detector and reference grid), the detector's recipe file (`twin_model_key`) and the
    package versions."""
    size = [args.small, SMALL_REFERENCES] if args.small else [args.small]
    size += ["family"] if args.family else []
    model = pipelines.twin_model_key(kind, quick=args.small, recipe=detector_recipe_of(kind, args))
    text = json.dumps(
        [kind, seed, threat, args.views, args.step, *size, model, xrayjax.package_versions()],
        sort_keys=True,
    )
    return hashlib.sha1(text.encode()).hexdigest()[:12]


class Sequences:
    """The twin system of a threat and its recorded sequences, trained and detected only
    when the cache does not hold them."""

    def __init__(self, kind, args):
        self.kind, self.args = kind, args
        self.model = self.references = self.detect_config = None
        self.recipe = pipelines.twin_recipe(
            kind, quick=args.small, recipe=detector_recipe_of(kind, args)
        )
        self.rig = self.recipe.make_rig()
        self.train_s = self.reference_s = 0.0
        self.cache = pathlib.Path(args.cache)
        self.cache.mkdir(parents=True, exist_ok=True)

    def _ensure_system(self):
        """The twin detector (trained once, then kept in the cache) and the paper's
        reference poses rendered for it (no distance cut: the replay applies it)."""
        if self.model is not None:
            return
        name = detector_recipe_of(self.kind, self.args)
        recipe = self.recipe
        path = self.cache / f"model_{self.kind}_{cache_key(self.kind, 0, None, self.args)}.npz"
        t0 = time.time()
        if path.is_file() and not self.args.fresh:
            self.model = load_model(path)
        else:
            self.model = pipelines.twin_detector(
                self.kind, quick=self.args.small, verbose=True, recipe=name
            )
            save_model(path, self.model)
        self.detect_config = recipe.detect
        self.train_s = time.time() - t0
        t0 = time.time()
        grid = SMALL_REFERENCES if self.args.small else {}
        self.references = pipelines.paper_reference_poses(
            self.kind,
            self.rig,
            self.model,
            float("inf"),
            **grid,
            threats=recipe.reference_threats(),
        )
        self.reference_s = time.time() - t0
        log(f"{self.kind}: {len(self.references)} paper reference poses, {self.reference_s:.0f} s")

    def get(self, seed, threat) -> pipelines.RecordedSequence:
        path = (
            self.cache / f"{self.kind}_{seed}_{cache_key(self.kind, seed, threat, self.args)}.npz"
        )
        if path.is_file() and not self.args.fresh:
            return pipelines.RecordedSequence.load(path)
        self._ensure_system()
        seq = pipelines.twin_bag_sequence(
            self.model,
            self.references,
            seed,
            threat,
            self.detect_config,
            self.rig,
            n_views=self.args.views,
            step_deg=self.args.step,
            family=self.args.family,
        )
        seq.save(path)
        return seq


def evaluate(seqs, settings, policy, rows=ROWS, thetas=pipelines.THETAS, boot=0):
    out = {}
    for label, strategy, validate in rows:
        m = pipelines.method_from_settings(label, strategy, validate, settings)
        r = pipelines.replay(seqs, m, policy, progress=False)
        o = pipelines.outcomes(seqs, r)
        out[label] = {
            "replay": r,
            "outcomes": o,
            "prf": [pipelines.prf(o, t) for t in thetas],
            "intervals": [pipelines.bootstrap_prf(o, t, n=boot) for t in thetas] if boot else None,
        }
    return out


def choose(seqs, policy, small):
    """Grid search on the development sequences (the only place settings are chosen): the
    score threshold, pose-distance cut and D move (`ND_MOVES`: after no detection, a new
    position drawn at random or the one farthest from those seen) by the F1 at a_o > 0.3 of
    Q-active; then, for the
    rows with G, the score threshold, d0 / d1 tolerances and the centre of mass by the F1 of
    Q-active + G. The F1 counts the final detections of the threat-free bags' inspections as
    false positives too (`f1_all`). Ties go to the earlier grid point (lower threshold,
    smaller tolerance)."""
    scores = np.concatenate([v.scores for s in seqs for v in s.views]) if seqs else np.zeros(0)
    dists = np.concatenate([v.distances for s in seqs for v in s.views])
    q = [0.0, 0.25, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95]
    thresholds = (
        sorted({0.0, *np.round(np.quantile(scores, q[1:]), 3).tolist()}) if scores.size else [0.0]
    )
    cuts = sorted(
        {*np.round(np.quantile(dists[np.isfinite(dists)], [0.5, 0.75, 0.9]), 3).tolist()}
    ) + [float("inf")]
    grid_plain = []
    base_g = {"eps0": 10.0, "eps1": 20.0, "center": "box"}
    for t, c, nd in itertools.product(thresholds, cuts, ND_MOVES):
        plain = {"score_threshold": t, "pose_max_distance": c, "nd_move": nd}
        settings = {"plain": plain, "G": {**base_g, **plain}}
        f1 = evaluate(seqs, settings, policy, rows=(("Q-active", "q", False),), thetas=(0.3,))[
            "Q-active"
        ]["prf"][0]
        grid_plain.append(
            {
                **plain,
                **{k: f1[k] for k in ("pr", "re", "f1", "f1_all", "false_alarms")},
            }
        )
    best_plain = max(grid_plain, key=lambda g: g["f1_all"])
    grid_g = []
    eps = [(5.0, 10.0), (10.0, 20.0), (20.0, 40.0), (40.0, 80.0)]
    centers = pipelines.CENTERS
    g_thresholds = sorted({*thresholds[::2], best_plain["score_threshold"]})
    for t, (e0, e1), ctr in itertools.product(g_thresholds, eps, centers):
        settings = {
            "plain": {k: best_plain[k] for k in PLAIN_KEYS},
            "G": {
                "score_threshold": t,
                "pose_max_distance": best_plain["pose_max_distance"],
                "nd_move": best_plain["nd_move"],
                "eps0": e0,
                "eps1": e1,
                "center": ctr,
            },
        }
        f1 = evaluate(seqs, settings, policy, rows=(("Q-active + G", "q", True),), thetas=(0.3,))[
            "Q-active + G"
        ]["prf"][0]
        grid_g.append(
            {
                "score_threshold": t,
                "eps0": e0,
                "eps1": e1,
                "center": ctr,
                **{k: f1[k] for k in ("pr", "re", "f1", "f1_all", "false_alarms")},
            }
        )
    best_g = max(grid_g, key=lambda g: g["f1_all"])
    settings = {
        "plain": {k: best_plain[k] for k in PLAIN_KEYS},
        "G": {
            "score_threshold": best_g["score_threshold"],
            "pose_max_distance": best_plain["pose_max_distance"],
            "nd_move": best_plain["nd_move"],
            "eps0": best_g["eps0"],
            "eps1": best_g["eps1"],
            "center": best_g["center"],
        },
    }
    return settings, {"plain": grid_plain, "G": grid_g, "best_plain": best_plain, "best_G": best_g}


def pair_separation(seqs, threshold, theta=0.3):
    """d0 (eq. 5) of every pair of detections (score >= threshold) of views 10 degrees apart
    and d1 (eq. 6) of every triple of such views, for each centre of mass, split into true
    pairs (all on the threat: a_o > theta) and pairs with a false alarm. The views are taken
    in disjoint runs of three (i, i + 10, i + 20 degrees)."""
    out = {
        c: {"d0_true": [], "d0_false": [], "d1_true": [], "d1_false": []} for c in pipelines.CENTERS
    }
    d0_of = jax.jit(jax.vmap(xg.epipolar_distance, in_axes=(None, 0, 0)))
    d1_of = jax.jit(jax.vmap(xg.transfer_point, in_axes=(None, 0, 0)))
    for seq in seqs:
        n = len(seq)
        step = max(1, int(round(10.0 / float(seq.positions_deg[1] - seq.positions_deg[0]))))
        for i in range(0, n - 2 * step, 3 * step):
            idx = [i, i + step, i + 2 * step]
            views = [seq.views[j] for j in idx]
            keep = [v.scores >= threshold for v in views]
            if not all(k.any() for k in keep):
                continue
            real = []
            for j, v, k in zip(idx, views, keep, strict=True):
                if seq.truth is None:
                    real.append(np.zeros(int(k.sum()), bool))
                else:
                    a_o = np.asarray(iou_matrix(v.boxes[k], seq.truth[j][None]))[:, 0]
                    real.append(a_o > theta)
            pairs = list(itertools.product(*(range(int(k.sum())) for k in keep[:2])))
            triples = list(itertools.product(*(range(int(k.sum())) for k in keep)))
            F = xg.fundamental_from_projections(seq.P[idx[0]], seq.P[idx[1]])
            T = xg.trifocal_from_projections(seq.P[idx[0]], seq.P[idx[1]], seq.P[idx[2]])
            for c in pipelines.CENTERS:
                m = [v.centers[c][k] for v, k in zip(views, keep, strict=True)]
                a, b = (np.array(x) for x in zip(*pairs, strict=True))
                d0 = np.asarray(d0_of(F, m[0][a], m[1][b]))
                for d, x, y in zip(d0, a, b, strict=True):
                    out[c]["d0_true" if real[0][x] and real[1][y] else "d0_false"].append(float(d))
                a, b, e = (np.array(x) for x in zip(*triples, strict=True))
                x3 = np.asarray(d1_of(T, m[0][a], m[1][b]))
                d1 = np.linalg.norm(x3 - m[2][e], axis=1)
                for d, x, y, z in zip(d1, a, b, e, strict=True):
                    ok = real[0][x] and real[1][y] and real[2][z]
                    out[c]["d1_true" if ok else "d1_false"].append(float(d))
    return out


# The scan of the half turn on which each bag's threat is measured (views_found): 10 degree
# steps (the quick run: 30).
EXPOSURE_STEP_DEG = {False: 10.0, True: 30.0}
GOOD_VISIBILITY = 0.8


def exposure(seed, kind, rig, step_deg=10.0, family=False):
    """How much of the threat of bag `seed` a view can show, over a scan of the half turn in
    `step_deg` steps (the family's member with `family`): the views of visibility >= GOOD_VISIBILITY (projected
    area, near face-on) and the threat's contrast in them (`sim.threat_contrast`: the median
    gray-level change over its footprint; a threat behind dense clutter changes the image
    little even face-on)."""
    bag = pipelines.family_bag(seed, kind, family)
    vis, contrast = [], []
    for g in np.deg2rad(np.arange(0.0, 180.0, step_deg)):
        v, c = sim.threat_exposure(bag, rig, g)
        vis.append(float(v))
        contrast.append(float(c))
    good = np.asarray(vis) >= GOOD_VISIBILITY
    c = np.asarray(contrast)[good]
    return {
        "good_views": int(good.sum()),
        "scan_views": int(good.size),
        "contrast_median": float(np.median(c)) if c.size else 0.0,
        "contrast_max": float(c.max()) if c.size else 0.0,
    }


def views_found(seqs, threshold, theta=0.3, exposures=None):
    """Per bag with the threat, what the detector gives the loop: the share of views whose
    strongest candidate (score >= threshold) overlaps the ground truth with a_o > theta, the
    share with any candidate, and the span of stage angles (degrees modulo 180: a view and
    the view half a turn away see the bag along the same lines) covered by the found views."""
    out = []
    for seq in seqs:
        if seq.truth is None:
            continue
        found, any_ = [], []
        for i, v in enumerate(seq.views):
            keep = v.scores >= threshold
            any_.append(bool(keep.any()))
            found.append(
                bool(keep.any())
                and float(np.asarray(iou_matrix(v.boxes[keep][:1], seq.truth[i][None]))[0, 0])
                > theta
            )
        step = float(seq.positions_deg[1] - seq.positions_deg[0])
        half = {
            round(float(g) % 180.0 / step)
            for g, f in zip(seq.positions_deg, found, strict=True)
            if f
        }
        out.append(
            {
                "bag": seq.name,
                "found": float(np.mean(found)),
                "any": float(np.mean(any_)),
                "span_mod_180_deg": step * len(half),
                **(exposures or {}).get(seq.name, {}),
            }
        )
    return out


def pose_confusion(seqs, threshold, cut):
    true, est = [], []
    for seq in seqs:
        if seq.true_states is None:
            continue
        for i in range(len(seq)):
            v = seq.observe(i, "box", cut)
            ok = v.scores >= threshold
            true.append(seq.true_states[i])
            est.append(v.states[int(np.argmax(ok))] if ok.any() else "ND")
    labels = active.PAPER_STATES
    return labels, np.asarray(confusion_matrix(true, est, labels))


def fmt(p):
    return f"{p['pr']:.4f} / {p['re']:.4f} / {p['f1']:.4f}"


def run_kind(kind, args, report, recipe):
    t0 = time.time()
    source = Sequences(kind, args)
    n_bags = args.bags or (1 if args.small else 2)
    n_free = 1
    bags = bags_of(args.split, kind, n_bags, n_free)
    seqs = []
    for seed, threat in bags:
        seqs.append(source.get(seed, threat))
        log(f"{kind}: bag {seed} ({threat or 'no threat'}) recorded, {time.time() - t0:.0f} s")
    detect_s = float(np.mean([s.seconds_per_view for s in seqs]))
    policy = pipelines.paper_policy()
    entry = {
        "bags": [b for b, _ in bags],
        "n_views": args.views,
        "step_deg": args.step,
        "train_s": source.train_s,
        "seconds_per_view": detect_s,
    }
    if args.choose:
        settings, grid = choose(seqs, policy, args.small)
        entry["grid"] = grid
    else:
        settings = {"plain": dict(recipe[kind]["plain"]), "G": dict(recipe[kind]["G"])}
    res = evaluate(seqs, settings, policy, boot=0 if args.choose else args.bootstrap)
    entry["settings"] = settings
    entry["rows"] = {}
    for label, r in res.items():
        views = r["outcomes"].views[r["outcomes"].valid & r["outcomes"].threat]
        entry["rows"][label] = {
            "prf": r["prf"],
            "intervals": r["intervals"],
            "mean_views": float(views.mean()) if views.size else 0.0,
            "loop_s_per_inspection": r["replay"].seconds / max(1, r["outcomes"].valid.sum()),
            "seconds_per_inspection": detect_s * (float(views.mean()) if views.size else 1.0)
            + r["replay"].seconds / max(1, r["outcomes"].valid.sum()),
            "states": pipelines.state_counts(seqs, r["replay"]),
            "stops": {
                k: int(v)
                for k, v in zip(
                    *np.unique(
                        [ins.stop for row in r["replay"].inspections for ins in row],
                        return_counts=True,
                    ),
                    strict=True,
                )
            },
        }
    labels, cm = pose_confusion(
        seqs, settings["plain"]["score_threshold"], settings["plain"]["pose_max_distance"]
    )
    entry["confusion"] = {"labels": list(labels), "matrix": cm.tolist()}
    entry["separation"] = pair_separation(seqs, 0.0)
    exposures = {
        f"bag {seed}": exposure(
            seed, threat, source.rig, EXPOSURE_STEP_DEG[args.small], args.family
        )
        for seed, threat in tqdm(bags, desc=f"{kind}: exposure", unit="bag", leave=False)
        if threat is not None
    }
    entry["views_found"] = views_found(
        seqs, settings["plain"]["score_threshold"], exposures=exposures
    )
    entry["runtime_s"] = time.time() - t0
    entry["family"] = bool(args.family)
    entry["packages"] = xrayjax.package_versions()
    report[kind] = entry
    return settings, entry


def family_change(kind, entry, plain_json) -> list[str]:
    """With --family: the same bags and methods with the procedural threat (the plain run's
    results file, when it holds this threat), F1 at a_o > 0.3 side by side."""
    if not entry.get("family") or not plain_json.is_file():
        return []
    plain = json.loads(plain_json.read_text()).get(kind)
    if plain is None or plain.get("bags") != entry["bags"]:
        return []
    lines = [
        "",
        f"How the table changes from the procedural {kind.replace('_', ' ')} "
        f"(`{plain_json.name}`: the bags of the same seeds and the same starts, the threat the "
        "one shape the procedural detector was trained on; a bag's clutter is drawn from its "
        "seed but placed around its own threat) to a family member per bag; F1 at a_o > 0.3 "
        "(95% interval):",
        "",
        "| method | procedural threat | family member per bag |",
        "|---|---|---|",
    ]
    for label, r in entry["rows"].items():
        q = plain["rows"].get(label)
        if q is None:
            continue
        cell = lambda x: (
            f"{x['prf'][0]['f1']:.3f}"
            + (
                f" ({x['intervals'][0]['f1'][0]:.3f}-{x['intervals'][0]['f1'][1]:.3f})"
                if x["intervals"]
                else ""
            )
        )
        lines.append(f"| {label} | {cell(q)} | {cell(r)} |")
    return lines


def pct(v, q):
    return f"{np.percentile(v, q):.1f}" if len(v) else "-"


def keep_other_threats(report, path) -> list[str]:
    """The threats the file at `path` (an earlier run's JSON of the same tables) holds and
    this run did not inspect, copied into `report` (so that a run of one threat keeps the
    other's tables): their names."""
    if not path.is_file():
        return []
    earlier = json.loads(path.read_text())
    kept = [k for k in THREATS if k not in report and k in earlier]
    for kind in kept:
        report[kind] = earlier[kind] | {
            "packages": earlier[kind].get("packages", earlier.get("packages"))
        }
    return kept


def keep_other_recipe_threats(data, path, kinds) -> list[str]:
    """The threats the protocol recipe at `path` holds and a `--choose` run for `kinds` did
    not choose for: their settings, figures and splits copied into `data` (the recipe about
    to be written), so that they stay as they are; their names."""
    if not pathlib.Path(path).is_file():
        return []
    earlier = pipelines.load_recipe(path)
    kept = [k for k in THREATS if k in earlier and k not in kinds]
    for kind in kept:
        data[kind] = earlier[kind]
        for part in ("development", "test"):
            data["split"][part][kind] = earlier["split"][part][kind]
    return kept


def write(report, args):
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    suffix = (
        ("_family" if args.family else "")
        + ("_small" if args.small else "")
        + ("_dev" if args.split == "dev" else "")
    )
    if args.bags and not args.small and args.split == "test" and args.bags != 2:
        suffix += f"_{args.bags}bags"
    kept = keep_other_threats(report, out / f"paper_experiment{suffix}.json")
    L = [
        f"# The paper's experiment on digital-twin recorded sequences ({args.split} split)",
        "",
        f"Written by `paper_repro/paper_experiment.py`{' --small' if args.small else ''}"
        f"{' --choose' if args.choose else ''}{' --family' if args.family else ''}; "
        f"settings from `{report['recipe']}`. "
        + (
            "Every bag holds another member of the threat's family (`sim.draw_threat` of the "
            "bag's seed), none of them a training member; the detector is "
            "`recipes/twin-<threat>-family.toml`'s, trained on renders of other members, and "
            "the reference poses are renders of some of its training members. "
            if args.family
            else ""
        )
        + f"Per threat: bags turned in {args.views} steps of {args.step:g} degrees, every view starts one "
        "inspection (Fig. 2: stop at a good pose, at most C_max = 4 moves after a detection not "
        "in GP and D_max = 3 moves without detection, never to a position seen), poses against "
        "the paper's reference groups (eq. 1), the next best view from Table 1 (Table 2), "
        "R-active drawing Table 2's rotations. Each inspection's final detection is scored "
        "against its view's ground truth (eq. 7); an inspection ending with no detection is a "
        "miss. Pr / Re / F1 (eq. 8) with bootstrap 95% intervals over bags and starts.",
        "",
        f"Packages: {', '.join(f'{k} {v}' for k, v in report['packages'].items())}. "
        f"Machine: {report['machine']}.",
        "",
    ]
    for kind in THREATS:
        if kind not in report:
            continue
        e = report[kind]
        n_p = e["rows"]["Q-active"]["prf"][0]["n_p"]
        L += [
            f"## {kind}: {len(e['bags']) - 1} bags with the threat ({n_p} inspections), 1 threat-free bag",
            "",
        ]
        if kind in kept:
            L += [
                f"Kept from this file's earlier run (this run did not inspect the {kind}); "
                f"packages of that run: {', '.join(f'{k} {v}' for k, v in e['packages'].items())}.",
                "",
            ]
        L += [
            "| method | a_o > 0.3 (Pr / Re / F1) | a_o > 0.4 | a_o > 0.5 | paper, a_o > 0.3 | 95% interval of F1 (0.3) | false alarms per inspection, threat-free bag | mean views |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for label, r in e["rows"].items():
            paper = PAPER[kind].get(label)
            ptxt = " / ".join(f"{v:.4f}" for v in paper[0]) if paper else "-"
            iv = r["intervals"][0]["f1"] if r["intervals"] else None
            ivt = f"{iv[0]:.3f}-{iv[1]:.3f}" if iv else "-"
            L.append(
                f"| {label} | {fmt(r['prf'][0])} | {fmt(r['prf'][1])} | {fmt(r['prf'][2])} | {ptxt} | {ivt} | "
                f"{r['prf'][0]['false_alarms']:.3f} | {r['mean_views']:.2f} |"
            )
        L += family_change(kind, e, out / f"paper_experiment{suffix.replace('_family', '')}.json")
        s = e["settings"]
        L += [
            "",
            f"Settings: score threshold {s['plain']['score_threshold']:g} (with G {s['G']['score_threshold']:g}), "
            f"pose distance cut {s['plain']['pose_max_distance']:g}, d0 < {s['G']['eps0']:g} px, "
            f"d1 < {s['G']['eps1']:g} px, centre of mass: {s['G']['center']}, move after no "
            f"detection: {s['plain'].get('nd_move', 'new')} (with G {s['G'].get('nd_move', 'new')}). "
            "Detection and pose "
            f"estimation {e['seconds_per_view']:.2f} s per view; time per inspection (views x that + loop): "
            + ", ".join(f"{k} {r['seconds_per_inspection']:.2f} s" for k, r in e["rows"].items())
            + " (paper: at most 70-80 s).",
            "",
            "States in the logged steps (all inspections of the bags with the threat and without): "
            + "; ".join(
                f"{k}: " + ", ".join(f"{s} {n}" for s, n in sorted(r["states"].items()))
                for k, r in e["rows"].items()
                if k in ("Q-active", "Q-active + G")
            ),
            "",
            "How the inspections ended: "
            + "; ".join(
                f"{k}: " + ", ".join(f"{s} {n}" for s, n in r["stops"].items())
                for k, r in e["rows"].items()
            ),
            "",
            "Pose states of the strongest detection of every view (rows: the threat's true state, columns: estimated; ND = no detection above threshold or no pose within the cut):",
            "",
            "| true \\ estimated | " + " | ".join(e["confusion"]["labels"]) + " |",
            "|---" * (len(e["confusion"]["labels"]) + 1) + "|",
        ]
        for lab, row in zip(e["confusion"]["labels"], e["confusion"]["matrix"], strict=True):
            L.append(f"| {lab} | " + " | ".join(str(v) for v in row) + " |")
        L += [
            "",
            "What the detector gives the loop, per bag with the threat (score threshold of the rows "
            "without G): views whose strongest detection is the threat (a_o > 0.3), views with "
            "any detection, and the stage angles (modulo 180 degrees) those true views cover. "
            "An inspection sees at most 1 + D_max = 4 views before its first detection, so a "
            "bag whose true views span little of the half turn is missed from most starts. "
            "Beside them, what the bag lets a view show: of a scan of the half turn in "
            f"{EXPOSURE_STEP_DEG[args.small]:g} degree steps, "
            f"the views where the threat is near face-on (visibility >= {GOOD_VISIBILITY:g}), and "
            "the threat's contrast in those views (`sim.threat_contrast`, noise-free: the median "
            "gray-level change over its footprint; a threat behind dense clutter changes the "
            "image little however it is turned):",
            "",
            "| bag | true views | views with a detection | span of the true views (deg, mod 180) "
            "| near face-on views of the scan | threat contrast there (gray levels, median / max) |",
            "|---|---|---|---|---|---|",
        ]
        for f in e["views_found"]:
            shown = (
                f"{f['good_views']} of {f['scan_views']} | "
                f"{f['contrast_median']:.1f} / {f['contrast_max']:.1f}"
                if "good_views" in f
                else "- | -"
            )
            L.append(
                f"| {f['bag']} | {100 * f['found']:.1f}% | {100 * f['any']:.1f}% | "
                f"{f['span_mod_180_deg']:g} | {shown} |"
            )
        L += [
            "",
            "d0 / d1 (px) of all recorded candidates (up to 5 per view, any score) in views 10 / 20 degrees apart, by centre of mass (10th / 50th / 90th percentile; true: all on the threat, a_o > 0.3):",
            "",
            "| centre | d0 true | d0 with a false alarm | d1 true | d1 with a false alarm |",
            "|---|---|---|---|---|",
        ]
        for c, d in e["separation"].items():
            cell = lambda v: f"{pct(v, 10)} / {pct(v, 50)} / {pct(v, 90)} (n = {len(v)})"
            L.append(
                f"| {c} | {cell(d['d0_true'])} | {cell(d['d0_false'])} | {cell(d['d1_true'])} | {cell(d['d1_false'])} |"
            )
        L.append("")
    md = out / f"paper_experiment{suffix}.md"
    md.write_text("\n".join(L))
    slim = {k: v for k, v in report.items()}
    (out / f"paper_experiment{suffix}.json").write_text(json.dumps(slim, indent=1, default=float))
    log(f"wrote {md}")
    if not args.small and args.split == "test":
        bars(report, out / f"paper_experiment_bars{suffix.replace('_test', '')}.png")


def bars(report, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    for ax, kind, fig_no in zip(axes, THREATS, (10, 12), strict=True):
        if kind not in report:
            continue
        labels = list(PAPER[kind])
        x = np.arange(len(labels))
        for k, (name, off) in enumerate((("Pr", -0.3), ("Re", -0.1), ("F1", 0.1))):
            paper = [PAPER[kind][lab][0][k] for lab in labels]
            ours = [report[kind]["rows"][lab]["prf"][0][name.lower()] for lab in labels]
            ax.bar(
                x + off,
                paper,
                0.1,
                color=f"C{k}",
                alpha=0.45,
                label=f"{name} paper" if True else None,
            )
            ax.bar(x + off + 0.1, ours, 0.1, color=f"C{k}", label=f"{name} xrayjax")
        ax.set_xticks(x, labels)
        ax.set_ylim(0, 1.05)
        ax.set_title(f"{kind} (cf. the paper's Fig. {fig_no}), a_o > 0.3")
        ax.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--small", action="store_true", help="quick detectors, 36 views, 1 bag")
    parser.add_argument(
        "--choose", action="store_true", help="choose the settings on the development split"
    )
    parser.add_argument("--bags", type=int, default=None, help="bags with the threat per threat")
    parser.add_argument("--threat", choices=(*THREATS, "both"), default="both")
    parser.add_argument("--recipe", default=str(RECIPE), help="recipe name or path (test runs)")
    parser.add_argument("--cache", default=str(ROOT / "outputs" / "paper_experiment"))
    parser.add_argument("--fresh", action="store_true", help="ignore cached sequences")
    parser.add_argument("--bootstrap", type=int, default=1000, help="bootstrap replicates")
    parser.add_argument("--out", default=str(RESULTS), help="results folder")
    parser.add_argument(
        "--record-only", action="store_true", help="only record (and cache) the sequences"
    )
    parser.add_argument(
        "--family",
        action="store_true",
        help="every bag holds the member of the threat family of its seed; the detector of "
        "recipes/twin-<threat>-family.toml, the settings of twin-paper-protocol-family.toml",
    )
    args = parser.parse_args(argv)
    args.split = "dev" if args.choose else "test"
    args.protocol = FAMILY_RECIPE if args.family else RECIPE
    if args.family and args.recipe == str(RECIPE):
        args.recipe = str(FAMILY_RECIPE)
    args.views, args.step = (36, 10.0) if args.small else (180, 2.0)
    if args.bags is not None and args.bags < 1:
        parser.error(f"--bags: expected >= 1, got {args.bags}")
    kinds = THREATS if args.threat == "both" else (args.threat,)
    if args.family:
        missing = [k for k in kinds if not (ROOT / "recipes" / f"twin-{k}-family.toml").is_file()]
        if missing:
            parser.error(f"--family: no recipes/twin-<threat>-family.toml for {', '.join(missing)}")
    if args.record_only:
        for kind in kinds:
            source = Sequences(kind, args)
            for seed, threat in bags_of(args.split, kind, args.bags or (1 if args.small else 2), 1):
                source.get(seed, threat)
                log(f"{kind}: bag {seed} ({threat or 'no threat'}) recorded")
        return 0
    recipe = None
    if not args.choose:
        recipe = pipelines.load_recipe(args.recipe)
        for kind in kinds:
            if kind not in recipe:
                parser.error(
                    f"--recipe: {recipe['path']} has no [{kind}] settings; run --choose first"
                )
    import platform

    report = {
        "packages": xrayjax.package_versions(),
        "machine": f"{platform.machine()}, {__import__('os').cpu_count()} cores, {platform.python_implementation()} {platform.python_version()}",
        "recipe": "chosen by this run" if args.choose else pathlib.Path(recipe["path"]).name,
        "small": args.small,
        "split": args.split,
    }
    chosen = {}
    for kind in kinds:
        settings, entry = run_kind(kind, args, report, recipe)
        chosen[kind] = (settings, entry)
    write(report, args)
    if args.choose and not args.small:
        data = {
            "name": args.protocol.stem,
            "chosen_by": "paper_repro/paper_experiment.py --choose",
            "n_views": args.views,
            "step_deg": args.step,
            "split": {
                "development": {
                    k: [b for b, _ in bags_of("dev", k, args.bags or 2, 1)] for k in kinds
                },
                "test": {k: [b for b, _ in bags_of("test", k, 10, 1)] for k in kinds},
            },
        }
        keep_other_recipe_threats(data, args.protocol, kinds)
        for kind, (settings, entry) in chosen.items():
            data[kind] = {
                "plain": settings["plain"],
                "G": settings["G"],
                "development": {
                    label: {k: r["prf"][0][k] for k in ("pr", "re", "f1", "false_alarms", "f1_all")}
                    for label, r in entry["rows"].items()
                },
            }
        pipelines.write_recipe(
            args.protocol,
            data,
            "The paper's protocol on digital-twin recorded sequences: the inspection's settings,\n"
            "chosen on the development split below by paper_repro/paper_experiment.py --choose\n"
            "(grid search; F1 at a_o > 0.3 of Q-active, and of Q-active + G for the G settings,\n"
            "counting the threat-free bag's final detections as false alarms: f1_all).\n"
            "`development` holds the figures (a_o > 0.3) they reached there. Packages: "
            + ", ".join(f"{k} {v}" for k, v in report["packages"].items()),
        )
        log(f"wrote {args.protocol}")


if __name__ == "__main__":
    main()
