# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # The paper's experiment on the digital twin
#
# Sec. 4 of the paper: a bag with a threat is turned on the stage in 180 steps of 2 degrees,
# one image per position, and every image starts one inspection of the Fig. 2 loop: detect
# (AISM), estimate the pose state (eq. 1), stop at a good pose, otherwise rotate by the next
# best view of the state (C move, at most C_max = 4) or, with no detection, to a new position
# (D move, at most D_max = 3); with the geometric constraints G (eqs. 5 and 6) the candidates
# that correspond across views decide which one is tracked. Each inspection's final
# detection is scored by a_o (eq. 7) and Pr / Re / F1 (eq. 8) are taken over all starts.
#
# Here the bags are twin renders with exact projection matrices: a sequence is recorded
# once (detections and pose estimates of every view, `pipelines.twin_bag_sequence`) and every
# method and start is replayed on it (`pipelines.replay`). First one inspection step by step
# (the counterpart of the paper's Fig. 11), then the paper's tables and bar charts.
#
# `XRAYJAX_SMALL=1`: the quick detector, one reference pose per state, a bag with the threat
# and a threat-free one of 12 views 30 degrees apart (a check that the protocol runs, not a
# result; these are development bags, which notebook 06 reuses from the cache). The full
# tables come from `paper_repro/paper_experiment.py`, read below from its committed results.
# Without it: the recipe's detector, the paper's 100 reference poses and the test split's
# first two bags of 180 views plus its threat-free one (about eight minutes on two busy
# cores).

# %%
import hashlib
import json
import os
import pathlib

import jax
import matplotlib.pyplot as plt
import numpy as np

import xrayjax
from xrayjax import detection, pipelines, plot, sim

SMALL = os.environ.get("XRAYJAX_SMALL") == "1"
KIND = "handgun"
rig = sim.Rig()
protocol = pipelines.load_recipe("twin-paper-protocol")
settings = protocol[KIND]  # score thresholds, pose distance cut, d0 / d1 tolerances, centre
print(
    f"settings from {pathlib.Path(protocol['path']).name}: plain {settings['plain']}, G {settings['G']}"
)

# %% [markdown]
# ## The system: a twin-trained detector and the paper's pose database
# The AISM detector is trained on twin renders of the handgun (`pipelines.twin_detector`,
# its recipe `recipes/twin-handgun.toml`). The pose database of eq. 1 is the paper's: the
# threat alone at alpha in {120, ..., 240}, beta in {0, 30, 60, 90} and gamma in {120, ...,
# 240} degrees, each render labelled by its gamma group (D1 = 120, DE1 = 150, GP = 180,
# DE2 = 210, D2 = 240). It is built without a distance cut: the replay applies the recipe's.
#
# The trained model and the recorded sequences are kept in the xrayjax cache
# (`pipelines.twin_cache_dir()`: `$XRAYJAX_CACHE` or `~/.cache/xrayjax`), named by
# `pipelines.twin_model_key` (the recipe file and the package versions) and the sequence's
# settings, so that a second run and notebook 06 reuse them.

# %%
CACHE = pipelines.twin_cache_dir() / "notebooks"
MODEL_KEY = pipelines.twin_model_key(KIND, quick=SMALL)


def twin_model():
    path = CACHE / f"{KIND}{'-quick' if SMALL else ''}-{MODEL_KEY}.npz"
    if path.is_file():
        return detection.load(path)
    model = pipelines.twin_detector(KIND, quick=SMALL)
    path.parent.mkdir(parents=True, exist_ok=True)
    detection.save(path, model)
    return model


def recorded(seed, threat, n_views, step, grid, record):
    """The sequence `record(seed, threat)`, kept in the cache under its settings."""
    text = json.dumps([MODEL_KEY, seed, threat, n_views, step, grid], sort_keys=True)
    path = CACHE / f"sequence-{hashlib.sha1(text.encode()).hexdigest()[:16]}.npz"
    if path.is_file():
        return pipelines.RecordedSequence.load(path)
    seq = record(seed, threat)
    seq.save(path)
    return seq


model = twin_model()
detect_config = pipelines.twin_recipe(KIND, quick=SMALL).detect
grid = {"alphas": [180.0], "betas": [0.0]} if SMALL else {}  # small: one pose per state
references = None  # rendered only when a sequence has to be recorded

# %% [markdown]
# ## Recorded sequences
# One image per stage position, the detector run once per view; the recorded sequence keeps
# the five strongest candidates of each view with their boxes, scores, pose states and
# distances, their centres of mass, the projection matrices and the ground truth.

# %%
n_views, step = (12, 30.0) if SMALL else (180, 2.0)
# Small: the development split's 21001 and threat-free 27001; otherwise the test split's.
bags = [(21001, KIND), (27001, None)] if SMALL else [(21101, KIND), (21102, KIND), (27101, None)]
images = {}  # the first bag's images, for the figure of one inspection


def record(seed, threat):
    global references
    if references is None:
        references = pipelines.paper_reference_poses(KIND, rig, model, float("inf"), **grid)
        print(f"{len(references)} reference poses")

    def detector(image):
        if seed == bags[0][0]:
            images[len(images)] = np.asarray(image)
        return detection.detect(model, image, detect_config)

    return pipelines.twin_bag_sequence(
        model, references, seed, threat, detect_config, rig, n_views, step, detector=detector
    )


sequences = []
for seed, threat in bags:
    seq = recorded(seed, threat, n_views, step, grid, record)
    sequences.append(seq)
    print(
        f"{seq.name} ({threat or 'no threat'}): {len(seq)} views, {seq.seconds_per_view:.2f} s per view"
    )


scenes = {}


def image_of(i):
    """View i of the first bag: recorded above, or rendered again with the sequence's noise
    key (the bag's key folded with i, as `twin_bag_sequence` renders it)."""
    if i not in images:
        seed, threat = bags[0]
        if seed not in scenes:
            scenes[seed] = sim.make_bag(jax.random.key(seed), threat=threat, textures="procedural")
        key = jax.random.fold_in(jax.random.key(seed), i)
        gamma = np.deg2rad(sequences[0].positions_deg[i])
        images[i] = np.asarray(sim.render(scenes[seed], rig, gamma, key, quantize=True))
    return images[i]


# %% [markdown]
# ## One inspection step by step (the paper's Fig. 11)
# Q-active with G from the start where the inspection takes the most views before it ends on
# the threat. Each panel: the candidates kept (red: tracked, yellow: others, dashed: dropped
# by G), the ground truth (green), the epipolar line of the previous tracked centre (cyan,
# eq. 5) and the point transferred from the previous two (magenta, eq. 6).

# %%
policy = pipelines.paper_policy()  # Table 2 first, then the fall-backs of Table 1
print("next best views (degrees, best first):", policy)
q_g = pipelines.method_from_settings("Q-active + G", "q", True, settings)
first = sequences[0]
replayed = pipelines.replay([first], q_g, policy, progress=False)
runs, found = replayed.inspections[0], pipelines.outcomes([first], replayed)
good = [j for j in range(len(runs)) if found.overlap[0, j] > 0.3]
start = max(good or range(len(runs)), key=lambda j: (runs[j].n_views, -j))
inspection = runs[start]
print(inspection.summary())
fig = plot.inspection_views_figure(
    image_of, inspection, first.P, first.truth, title=f"Q-active + G from view {start}"
)

# %% [markdown]
# ## Tables 3 and 4 on the recorded sequences
# Every method from every start, on the same recorded detections; the rows of the paper's
# tables (single view, Q-active, R-active, and with G), at a_o > 0.3, 0.4 and 0.5, with a
# bootstrap interval of F1 (bags and starts resampled). A threat-free bag, when recorded,
# gives the false alarms per inspection.

# %%
ROWS = (
    ("single view", "single", False),
    ("Q-active", "q", False),
    ("R-active", "random", False),
    ("Q-active + G", "q", True),
    ("R-active + G", "random", True),
)
results = {}
for label, strategy, validate in ROWS:
    method = pipelines.method_from_settings(label, strategy, validate, settings)
    replayed = pipelines.replay(sequences, method, policy, progress=False)
    o = pipelines.outcomes(sequences, replayed)
    results[label] = {
        "replay": replayed,
        "outcomes": o,
        "prf": [pipelines.prf(o, theta) for theta in pipelines.THETAS],
        "f1_interval": pipelines.bootstrap_prf(o, 0.3, n=200 if SMALL else 1000)["f1"],
    }
print(f"{KIND}, {sum(s.truth is not None for s in sequences)} bag(s) with the threat:")
print(
    f"{'method':14s} | {'a_o > 0.3':24s} | {'a_o > 0.4':24s} | {'a_o > 0.5':24s} | "
    "F1 interval | false alarms per inspection, threat-free bag"
)
for label, r in results.items():
    cells = [f"{p['pr']:.3f} / {p['re']:.3f} / {p['f1']:.3f}" for p in r["prf"]]
    lo, hi = r["f1_interval"]
    print(
        f"{label:14s} | " + " | ".join(f"{c:24s}" for c in cells) + f" | {lo:.2f}-{hi:.2f}"
        f"   | {r['prf'][0]['false_alarms']:.2f}"
    )

# %% [markdown]
# ## The full run beside the paper (Figs. 10 and 12)
# `paper_repro/paper_experiment.py --bags 10` ran this protocol on ten test bags per threat
# (1800 inspections each) with the recipe's detectors; its results are committed in
# `paper_repro/results/`. The paper's figures (Tables 3 and 4 at a_o > 0.3) beside them:

# %%
PAPER = {  # Pr, Re, F1 at a_o > 0.3: the paper's Table 3 (handgun) and Table 4 (razor blade)
    "handgun": {
        "single view": (0.3300, 0.1850, 0.2371),
        "Q-active": (0.8250, 0.6650, 0.7364),
        "R-active": (0.5200, 0.4150, 0.4616),
    },
    "razor_blade": {
        "single view": (0.4750, 0.3250, 0.3859),
        "Q-active": (0.5550, 0.5300, 0.5422),
        "Q-active + G": (1.0000, 0.8150, 0.8981),
        "R-active + G": (0.9150, 0.6400, 0.7532),
    },
}


def results_folder():
    """paper_repro/results of the source tree this xrayjax runs from (or above the cwd)."""
    starts = [pathlib.Path(xrayjax.__file__).resolve().parent, pathlib.Path.cwd()]
    for start in starts:
        for folder in (start, *start.parents):
            if (folder / "paper_repro" / "results").is_dir():
                return folder / "paper_repro" / "results"
    return None


folder = results_folder()
committed = None
if folder is None or not (folder / "paper_experiment_10bags.json").is_file():
    print("skipped: paper_repro/results/paper_experiment_10bags.json is not here (an installed")
    print("package without the source tree); run paper_repro/paper_experiment.py --bags 10")
else:
    committed = json.loads((folder / "paper_experiment_10bags.json").read_text())
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    for ax, kind, number in zip(axes, PAPER, (10, 12), strict=True):
        rows = committed[kind]["rows"]
        labels = list(rows)
        x = np.arange(len(labels))
        for k, name in enumerate(("pr", "re", "f1")):
            ours = [rows[lab]["prf"][0][name] for lab in labels]
            paper = [PAPER[kind].get(lab, (np.nan,) * 3)[k] for lab in labels]
            ax.bar(x + 0.27 * (k - 1) - 0.06, paper, 0.12, color=f"C{k}", alpha=0.4)
            ax.bar(x + 0.27 * (k - 1) + 0.06, ours, 0.12, color=f"C{k}", label=name.title())
        ax.set_xticks(x, labels, fontsize=8)
        ax.set_ylim(0, 1.25)
        ax.set_title(f"{kind} (the paper's Fig. {number}): paper light, twin dark", fontsize=9)
        ax.legend(fontsize=8, ncol=3, loc="upper center")
        print(f"{kind}, {rows['Q-active']['prf'][0]['n_p']} inspections (a_o > 0.3, Pr / Re / F1):")
        for lab in labels:
            p = rows[lab]["prf"][0]
            ref = PAPER[kind].get(lab)
            ref = " / ".join(f"{v:.3f}" for v in ref) if ref else "-"
            print(f"  {lab:14s} twin {p['pr']:.3f} / {p['re']:.3f} / {p['f1']:.3f}   paper {ref}")
    fig.tight_layout()

# %% [markdown]
# In the committed run the twin's handgun detector is far stronger in a single view than the
# paper's (Pr near 1), and moving the stage raises recall as in the paper; the razor blade,
# thin and invisible edge-on, stays hard. G changes little on the twin, whose false alarms
# are few; in the paper G also decided which candidate was tracked and raised the razor
# blade's recall, which the twin does not reproduce. `paper_experiment_10bags.md` in the same
# folder has all rows, their intervals, the states met and how the inspections ended. (In
# the small run the quick detector's pose distances mostly exceed the recipe's cut, chosen for
# the full detector, so most of its detections are in state ND.)
#
# The check: every replayed inspection starts where it was asked to, its final detection is
# a candidate recorded in the view it comes from, and its a_o is eq. 7 against that view's
# ground truth (computed here by hand).

# %%
print(
    "states met by Q-active + G:",
    pipelines.state_counts(sequences, results["Q-active + G"]["replay"]),
)
for r in results.values():
    o = r["outcomes"]
    for b, (seq, row) in enumerate(zip(sequences, r["replay"].inspections, strict=True)):
        for j, ins in enumerate(row):
            assert ins.steps[0].index == r["replay"].starts[b][j]
            if ins.final_step is None:
                assert not o.detected[b, j]
                continue
            view = ins.steps[ins.final_step].index
            assert np.any(np.all(seq.views[view].boxes == ins.final_box, axis=1))
            if seq.truth is not None:
                box, t = ins.final_box, seq.truth[view]
                w = max(0.0, min(box[2], t[2]) - max(box[0], t[0]))
                h = max(0.0, min(box[3], t[3]) - max(box[1], t[1]))
                union = np.prod(box[2:] - box[:2]) + np.prod(t[2:] - t[:2]) - w * h
                assert abs(o.overlap[b, j] - w * h / union) < 1e-6
n = sum(len(row) for r in results.values() for row in r["replay"].inspections)
print(f"{n} replayed inspections consistent with the recorded views")
