"""Realism of the twin's threats: the same statistics on twin renders of the threat families
(`sim.draw_threat`), on twin renders of the single procedural threat of each kind
(`sim.procedural_threat`), and on GDXray's threat crops.

    python paper_repro/threat_realism.py [--small] [--members N] [--crops N] [--out DIR]

Real sets (read in place from $XRAYJAX_GDXRAY; a set whose files are absent is left out):
handguns B0049 (training crops on a flat background) and B0079 (crops cut from cluttered
bags), the handguns of the shared baggage scenes (B0009, B0011, B0014, B0016, B0017: their
ground-truth boxes); razor blades B0051 (flat background). B0050 is GDXray's shuriken
series, not razor blades; B0081 (blades in clutter) is left out: a blade is not separable
from the clutter around it by gray level.

Statistics per image, on the object's mask, the image scaled so that the square root of the
mask's area (holes filled) is MATCHED_SIDE pixels: SIFT keypoints (`detection.sift`) per
10^4 object pixels; outline complexity (isoperimetric ratio perimeter^2 / (4 pi area) of
the filled mask, its solidity area / convex hull area, its holes: openings of at least 0.5%
of its area); the displayed attenuation `-log(gray / background)` inside the mask (at the
image's own resolution); across a set, the 5th over the 95th percentile of the objects'
areas (mm^2, for sets of known pixel size: edge-on against face-on in a series that turns
the object); for the twin, the projected area edge-on against face-on (`sim.visibility`:
the threat alone, turned about the vertical to edge-on, against it facing the source); and
the Jensen-Shannon divergence (base 2) between the sets' SIFT codebook histograms (k-means
on the real reference set's descriptors), beside that between two halves of the reference
set. Masks: on a flat background, the pixels at least 7% darker than the background; in
clutter (B0079, the scenes), the near-opaque pixels (displayed
attenuation above 1.6), which only steel reaches; the twin's renders are measured both ways.
The blade family is also rendered with the rig's effective energy at 40, 35 and 30 keV instead
of 60 keV, and at 40 keV with a detector blur of 0.15 mm instead of 0.6 mm (a sensitivity: a
thin blade's contrast depends on the beam's spectrum, which the twin's single-energy rig does
not model, and its small features on the blur; `recipes/twin-razor_blade-family.toml` takes
its rig's energy from these figures).

Writes `threat_realism{_small}.{md,json}` and a figure of twin members
`threat_realism_members{_small}.png` into the results folder. Only twin images are written:
GDXray pixels never leave the process. A measurement; the one setting taken from it (the
razor-blade family's rig energy, from the blades' attenuation against B0051's, GDXray
training crops) is recorded, with these figures, in the recipe that uses it.
"""

import argparse
import json
import math
import pathlib
import sys
import time

import jax
import numpy as np

import xrayjax
from xrayjax import detection, sim
from xrayjax.data import GDXray

RESULTS = pathlib.Path(__file__).resolve().parent / "results"
MATCHED_SIDE = 128
"""Square root of the object's area (pixels) every image is scaled to before SIFT."""
CODEBOOK = 32
ATTENUATION_BINS = np.linspace(0.0, 6.0, 25)
OPAQUE = 1.6  # displayed attenuation above which a pixel is near-opaque (steel)
ISOLATED_CAP = 0.93  # an isolated object's pixels are at least 7% darker than the background
SCENES = ("B0009", "B0011", "B0014", "B0016", "B0017")
REAL = {"handgun": ("B0049", "B0079", "scenes"), "razor_blade": ("B0051",)}
REFERENCE = {"handgun": "B0049", "razor_blade": "B0051"}
RULE = {"B0049": "isolated", "B0051": "isolated", "B0079": "opaque", "scenes": "opaque"}
# Twin renders: pixels binned (the handgun's 0.27 mm, the blade's 0.14 mm at the stage axis),
# the paper-pose ranges drawn (degrees): tilt about the horizontal, in-plane turn, turn about
# the vertical (180: face-on, 90 / 270: edge-on).
BINNING = {"handgun": 2, "razor_blade": 1}
POSES = {"alpha": (150.0, 210.0), "beta": (-180.0, 180.0), "gamma": (90.0, 270.0)}
SEED = {"handgun": 41000, "razor_blade": 42000}
# Sensitivity of a blade's contrast and detail to the rig: the family also rendered with the
# rig's effective energy lowered (keV) and its detector blur narrowed (mm; None: the rig's);
# the library's rig stays as it is (60 keV, 0.6 mm).
SENSITIVITY = {"razor_blade": ((40.0, None), (35.0, None), (30.0, None), (40.0, 0.15))}
WITHIN = 1.5


def log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- statistics


def background(gray: np.ndarray) -> float:
    """The crop's background level: the median of its two-pixel border (`detection`)."""
    return max(detection.background_level(gray), 1.0)


def _largest_parts(mask: np.ndarray, share: float = 0.15) -> np.ndarray:
    import cv2

    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n <= 1:
        return np.zeros(mask.shape, bool)
    areas = stats[1:, cv2.CC_STAT_AREA]
    keep = np.zeros(n, bool)
    keep[1:] = areas >= share * areas.max()
    return keep[labels]


def object_mask(gray: np.ndarray, rule: str) -> np.ndarray:
    """The object's pixels (holes kept) in the crop blurred over 5 x 5 pixels: `rule`
    "isolated" (flat background: darker than ISOLATED_CAP of the background level) or
    "opaque" (displayed attenuation above OPAQUE); the largest region and every region of
    at least 15% of its area."""
    import cv2

    gray = np.asarray(gray, np.uint8)
    blur = cv2.GaussianBlur(gray, (5, 5), 0)
    bg = background(blur)
    if rule == "opaque":
        return _largest_parts(blur < bg * math.exp(-OPAQUE))
    if rule != "isolated":
        raise ValueError(f"rule: expected 'isolated' or 'opaque', got {rule!r}")
    return _largest_parts(blur < ISOLATED_CAP * bg)


def filled(mask: np.ndarray) -> np.ndarray:
    """`mask` with its holes filled (background not reachable from the border)."""
    from scipy import ndimage

    return ndimage.binary_fill_holes(mask)


def outline(mask: np.ndarray) -> dict:
    """Isoperimetric ratio, solidity and holes (at least 0.5% of the area) of a mask."""
    import cv2

    full = filled(mask)
    contours, _ = cv2.findContours(full.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    # perimeter and areas of the polygons through the boundary pixels' centres
    perimeter = sum(cv2.arcLength(c, True) for c in contours)
    area = sum(cv2.contourArea(c) for c in contours)
    hull = sum(cv2.contourArea(cv2.convexHull(c)) for c in contours)
    holes = full & ~mask
    n, _, stats, _ = cv2.connectedComponentsWithStats(holes.astype(np.uint8), connectivity=4)
    big = int(np.sum(stats[1:, cv2.CC_STAT_AREA] >= 0.005 * full.sum())) if n > 1 else 0
    return {
        "isoperimetric": perimeter**2 / (4 * math.pi * max(area, 1.0)),
        "solidity": area / max(hull, 1.0),
        "holes": big,
    }


def image_statistics(gray: np.ndarray, rule: str, mm_per_pixel: float | None = None) -> dict:
    """Every per-image statistic of an object crop (see the module's docstring), or None
    when no object is found. `descriptors` are its SIFT descriptors at the matched scale."""
    import cv2

    gray = np.asarray(gray, np.uint8)
    mask = object_mask(gray, rule)
    area = int(filled(mask).sum())
    if area < 64:
        return None
    bg = background(gray)
    atten = -np.log(np.maximum(gray[mask].astype(float), 0.5) / bg)
    hist, _ = np.histogram(atten, bins=ATTENUATION_BINS)
    s = MATCHED_SIDE / math.sqrt(area)
    size = (max(8, round(gray.shape[1] * s)), max(8, round(gray.shape[0] * s)))
    mode = cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
    small = cv2.resize(gray, size, interpolation=mode)
    small_mask = cv2.resize(mask.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0
    region = cv2.dilate(filled(small_mask).astype(np.uint8), np.ones((5, 5), np.uint8))
    features = detection.sift(small, mask=region)
    out = {
        "area_px": area,
        "area_mm2": None if mm_per_pixel is None else area * mm_per_pixel**2,
        "keypoints_per_10k": 1e4 * features.n_keypoints / max(int(filled(small_mask).sum()), 1),
        "attenuation_median": float(np.median(atten)),
        "attenuation_p10": float(np.percentile(atten, 10)),
        "attenuation_p90": float(np.percentile(atten, 90)),
        "opaque_share": float(np.mean(atten > OPAQUE)),
        "attenuation_histogram": (hist / max(hist.sum(), 1)).tolist(),
        "descriptors": features.descriptors,
        "attenuation_values": atten,
    }
    out.update(outline(small_mask))
    return out


SCALARS = (
    "keypoints_per_10k",
    "isoperimetric",
    "solidity",
    "holes",
    "attenuation_median",
    "attenuation_p90",
    "opaque_share",
)


def summarise(stats: list[dict]) -> dict:
    """Medians (and quartiles) of the per-image statistics of a set, its pooled
    attenuation histogram and the area spread p5 / p95 (mm^2, where known)."""
    stats = [s for s in stats if s is not None]
    out = {"images": len(stats)}
    if not stats:
        return out
    for name in SCALARS:
        v = np.array([s[name] for s in stats], float)
        out[name] = {
            "median": float(np.median(v)),
            "q25": float(np.percentile(v, 25)),
            "q75": float(np.percentile(v, 75)),
        }
    values = np.concatenate([s["attenuation_values"] for s in stats])
    hist, _ = np.histogram(values, bins=ATTENUATION_BINS)
    out["attenuation_histogram"] = (hist / max(hist.sum(), 1)).tolist()
    areas = [s["area_mm2"] for s in stats if s["area_mm2"] is not None]
    if len(areas) >= 2:
        out["area_p5_over_p95"] = float(np.percentile(areas, 5) / np.percentile(areas, 95))
        out["area_mm2_median"] = float(np.median(areas))
    return out


def js_divergence(p: np.ndarray, q: np.ndarray) -> float:
    """Jensen-Shannon divergence (base 2, in [0, 1]) of two histograms (normalised here)."""
    p = np.asarray(p, float) / max(float(np.sum(p)), 1e-300)
    q = np.asarray(q, float) / max(float(np.sum(q)), 1e-300)
    m = (p + q) / 2

    def kl(a, b):
        nz = a > 0
        return float(np.sum(a[nz] * np.log2(a[nz] / b[nz])))

    return 0.5 * kl(p, m) + 0.5 * kl(q, m)


def word_histogram(descriptors: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Counts of each codebook word (nearest centre) among `descriptors`."""
    if len(descriptors) == 0:
        return np.zeros(len(centres))
    d = (
        np.sum(descriptors**2, 1)[:, None]
        - 2 * descriptors @ centres.T
        + np.sum(centres**2, 1)[None, :]
    )
    return np.bincount(np.argmin(d, axis=1), minlength=len(centres)).astype(float)


def attenuation_distance(a: list[dict], b: list[dict], n: int = 20000) -> float:
    """Wasserstein-1 distance between two sets' pooled in-object attenuations."""
    from scipy.stats import wasserstein_distance

    rng = np.random.default_rng(0)

    def pooled(stats):
        v = np.concatenate([s["attenuation_values"] for s in stats if s is not None])
        return v if len(v) <= n else rng.choice(v, n, replace=False)

    return float(wasserstein_distance(pooled(a), pooled(b)))


# --------------------------------------------------------------------------- images


def real_crops(root: pathlib.Path, series: str, limit: int | None):
    """`(name, gray, mm_per_pixel)` of a real set's crops (None where the set is absent)."""
    data = GDXray(root)
    if series == "scenes":
        out = []
        for s in SCENES:
            try:
                boxes = data.ground_truth(s)
                numbers = data.image_numbers(s)
            except (FileNotFoundError, ValueError):
                continue
            for k in numbers:
                image = data.load_image(s, k)
                for x1, y1, x2, y2 in boxes.get(k, []):
                    mx, my = 0.1 * (x2 - x1), 0.1 * (y2 - y1)
                    r0, r1 = max(int(y1 - my), 0), min(int(y2 + my) + 1, image.shape[0])
                    c0, c1 = max(int(x1 - mx), 0), min(int(x2 + mx) + 1, image.shape[1])
                    out.append((f"{s}_{k:04d}", image[r0:r1, c0:c1], None))
        return out[:limit] if limit else out
    try:
        numbers = data.image_numbers(series)
    except (FileNotFoundError, ValueError):
        return []
    if limit:
        numbers = numbers[:: max(1, len(numbers) // limit)][:limit]
    mm = sim.GDXRAY_CROP_MM_PER_PIXEL if RULE[series] == "isolated" else None
    return [(f"{series}_{k:04d}", data.load_image(series, k), mm) for k in numbers]


def poses(kind: str, n: int) -> np.ndarray:
    """`(n, 3)` paper poses (alpha, beta, gamma) in degrees, uniform in POSES."""
    rng = np.random.default_rng(SEED[kind] + 7)
    lo = np.array([POSES[k][0] for k in ("alpha", "beta", "gamma")])
    hi = np.array([POSES[k][1] for k in ("alpha", "beta", "gamma")])
    return rng.uniform(lo, hi, (n, 3))


def twin_threats(kind: str, n: int, source: str) -> list:
    """`n` threats of `kind`: members of its family (seeds SEED[kind] + i) or the procedural
    threat (`source` "family" / "procedural")."""
    if source == "family":
        return [sim.draw_threat(kind, SEED[kind] + i) for i in range(n)]
    return [sim.procedural_threat(kind)] * n


def twin_crop(threat, rig: sim.Rig, pose, key) -> tuple[np.ndarray, float]:
    """An 8-bit render of `threat` alone at the paper pose `pose` (degrees), cropped to its
    box with a margin of 12%, and the pixel size (mm) at the stage axis."""
    scene = sim.make_scene([], threat=threat)
    scene = sim.paper_pose_scene(scene, rig, *[float(a) for a in pose])
    image = np.asarray(sim.render(scene, rig, 0.0, key, quantize=True))
    x1, y1, x2, y2 = np.asarray(sim.threat_box(scene, rig, 0.0))
    mx, my = 0.12 * (x2 - x1) + 4, 0.12 * (y2 - y1) + 4
    r0, r1 = max(int(y1 - my), 0), min(int(y2 + my) + 1, image.shape[0])
    c0, c1 = max(int(x1 - mx), 0), min(int(x2 + mx) + 1, image.shape[1])
    mm = float(rig.pixel_mm) * rig.binning / float(rig.magnification)
    return image[r0:r1, c0:c1], mm


def edge_on_ratios(threat, rig: sim.Rig, betas) -> dict:
    """Projected area edge-on against face-on (`sim.visibility`) of `threat` turned about
    the vertical to edge-on (paper gamma 90), with the in-plane turns `betas` (degrees):
    beta 0 shows it along its length (a gun from the muzzle), 90 across (from above)."""
    scene = sim.make_scene([], threat=threat)
    out = []
    for beta in betas:
        posed = sim.paper_pose_scene(scene, rig, 180.0, float(beta), 90.0)
        out.append(float(sim.visibility(posed, rig, 0.0)))
    return {
        "along_length": out[0],
        "across": out[1],
        "median": float(np.median(out)),
        "min": float(np.min(out)),
        "max": float(np.max(out)),
    }


# --------------------------------------------------------------------------- experiment


def measure(kind: str, args, root) -> dict:
    rig = sim.Rig(binning=BINNING[kind])
    rig_area = sim.Rig(binning=4) if kind == "handgun" else rig
    n = args.members
    report = {"sets": {}, "comparisons": [], "edge_on": {}}
    stats: dict[str, list] = {}
    for series in REAL[kind] if root is not None else ():
        crops = real_crops(root, series, args.crops)
        if not crops:
            continue
        log(f"{kind}: {len(crops)} real crops of {series}")
        stats[series] = [image_statistics(g, RULE[series], mm) for _, g, mm in crops]
    pose_table = poses(kind, n)
    keys = jax.random.split(jax.random.key(SEED[kind]), n)
    views: dict[str, list] = {}
    sources = [("family", "family", rig), ("procedural", "procedural", rig)]
    for energy, blur in SENSITIVITY.get(kind, ()):
        label = f"family at {energy:g} keV" + ("" if blur is None else f", blur {blur:g} mm")
        changed = {"energy_kev": energy} | ({} if blur is None else {"blur_mm": blur})
        sources.append((label, "family", sim.Rig(binning=BINNING[kind], **changed)))
    for label, source, source_rig in sources:
        threats = twin_threats(kind, n, source)
        crops = [
            twin_crop(threat, source_rig, pose_table[i], keys[i])
            for i, threat in enumerate(threats)
        ]
        views[label] = crops
        for rule in ("isolated", "opaque") if kind == "handgun" else ("isolated",):
            stats[f"twin {label} ({rule})"] = [image_statistics(g, rule, mm) for g, mm in crops]
        log(f"{kind}: {n} twin {label} renders measured")
        if source_rig is not rig:
            continue
        betas = [0.0, 90.0] + list(np.random.default_rng(SEED[kind]).uniform(0, 180, 4))
        alone = threats[: (n if source == "family" else 1)]
        ratios = [edge_on_ratios(t, rig_area, betas) for t in alone]
        report["edge_on"][source] = {
            key: {
                "median": float(np.median([r[key] for r in ratios])),
                "min": float(np.min([r[key] for r in ratios])),
                "max": float(np.max([r[key] for r in ratios])),
            }
            for key in ("along_length", "across", "median")
        }
    for name, s in stats.items():
        report["sets"][name] = summarise(s)
    # codebook on the reference set's descriptors; histograms of every set
    ref = REFERENCE[kind]
    if ref in stats:
        ref_stats = [s for s in stats[ref] if s is not None]
        pool = np.concatenate([s["descriptors"] for s in ref_stats])
        rng = np.random.default_rng(0)
        if len(pool) > 5000:
            pool = pool[rng.choice(len(pool), 5000, replace=False)]
        k = min(CODEBOOK, len(pool))
        centres = np.asarray(detection.kmeans(jax.random.key(0), pool, k).centres, float)
        hist = {
            name: sum(
                (word_histogram(s["descriptors"], centres) for s in v if s is not None),
                np.zeros(k),
            )
            for name, v in stats.items()
        }
        order = rng.permutation(len(ref_stats))
        halves = [order[: len(order) // 2], order[len(order) // 2 :]]
        half_hist = [
            sum((word_histogram(ref_stats[i]["descriptors"], centres) for i in h), np.zeros(k))
            for h in halves
        ]
        report["codebook"] = {
            "reference": ref,
            "words": k,
            "split_half": js_divergence(*half_hist),
            "to_reference": {name: js_divergence(h, hist[ref]) for name, h in hist.items()},
        }
    # twin against real, statistic by statistic
    for real in stats:
        if real.startswith("twin"):
            continue
        for label, _, _ in sources:
            twin = f"twin {label} ({RULE[real]})"
            a, b = report["sets"][twin], report["sets"][real]
            if not a.get("images") or not b.get("images"):
                continue
            row = {"twin": twin, "real": real, "statistics": {}}
            for name in SCALARS:
                t, r = a[name]["median"], b[name]["median"]
                ratio = t / r if r else None
                row["statistics"][name] = {
                    "twin": t,
                    "real": r,
                    "ratio": ratio,
                    "within": None if ratio is None else bool(1 / WITHIN <= ratio <= WITHIN),
                }
            if "area_p5_over_p95" in a and "area_p5_over_p95" in b:
                t, r = a["area_p5_over_p95"], b["area_p5_over_p95"]
                row["statistics"]["area_p5_over_p95"] = {
                    "twin": t,
                    "real": r,
                    "ratio": t / r,
                    "within": bool(1 / WITHIN <= t / r <= WITHIN),
                }
            row["attenuation_w1"] = attenuation_distance(stats[twin], stats[real])
            report["comparisons"].append(row)
    report["views"] = views
    return report


def figure(reports: dict, path: pathlib.Path) -> None:
    """Twin family members (renders only), six per row: each kind, and the blades also at
    the lowered energies of the sensitivity."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = []
    for kind, r in reports.items():
        for label, crops in r["views"].items():
            if label.startswith("family"):
                rows.append((f"{kind}, {label}", crops[:6]))
    cols = max(len(v) for _, v in rows)
    fig, axes = plt.subplots(len(rows), cols, figsize=(2.6 * cols, 2.4 * len(rows)), squeeze=False)
    for i, (kind, crops) in enumerate(rows):
        for j in range(cols):
            ax = axes[i, j]
            ax.axis("off")
            if j < len(crops):
                ax.imshow(crops[j][0], cmap="gray", vmin=0, vmax=255)
                ax.set_title(f"{kind} {j}", fontsize=7)
    fig.suptitle("Twin threat family members at random paper poses (twin renders only)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=72)
    plt.close(fig)


def _fmt(x, digits=3):
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    return f"{x:.{digits}g}"


def write(reports: dict, args, out: pathlib.Path, meta: dict) -> None:
    suffix = "_small" if args.small else ""
    lines = [
        "# Realism of the twin's threats against GDXray's threat crops",
        "",
        "Generated by `paper_repro/threat_realism.py` (module docstring: sets, masks and "
        f"statistics). {args.members} twin renders per source and kind: threat-family members "
        "(`sim.draw_threat`) and the single procedural threat (`sim.procedural_threat`), each "
        "alone at a random paper pose (alpha "
        f"{POSES['alpha'][0]:g}-{POSES['alpha'][1]:g}, beta {POSES['beta'][0]:g}-"
        f"{POSES['beta'][1]:g}, gamma {POSES['gamma'][0]:g}-{POSES['gamma'][1]:g} degrees) "
        "with the rig's noise and blur. Real crops: "
        + ("every crop" if args.crops is None else f"at most {args.crops} per set")
        + f". A twin/real median ratio within {WITHIN:g}x either way is marked 'yes'. "
        "B0079's crops were cut tightly from cluttered bags: their near-opaque mask also holds "
        "the dense clutter touching the gun, so its outline and keypoint figures are upper "
        "bounds of the gun's own; the scenes hold five handguns."
        + (" Small run: a check that the script runs, not a measurement." if args.small else ""),
        "",
    ]
    for kind, r in reports.items():
        lines += [f"## {kind}", "", "### Sets (medians)", ""]
        lines.append(
            "| set | images | keypoints / 10^4 px | isoperimetric | solidity | holes | "
            "attenuation median | p90 | opaque share | area p5/p95 |"
        )
        lines.append("|---|---|---|---|---|---|---|---|---|---|")
        for name, s in r["sets"].items():
            if not s.get("images"):
                lines.append(f"| {name} | 0 | - | - | - | - | - | - | - | - |")
                continue
            cells = [_fmt(s[k]["median"]) for k in SCALARS]
            lines.append(
                f"| {name} | {s['images']} | "
                + " | ".join(cells)
                + f" | {_fmt(s.get('area_p5_over_p95'))} |"
            )
        lines += ["", "### Twin against real (ratio of medians; within 1.5x)", ""]
        names = list(SCALARS) + ["area_p5_over_p95"]
        lines.append("| twin | real | " + " | ".join(names) + " | attenuation W1 |")
        lines.append("|---|---|" + "---|" * (len(names) + 1))
        for row in r["comparisons"]:
            cells = []
            for name in names:
                st = row["statistics"].get(name)
                cells.append("-" if st is None else f"{_fmt(st['ratio'])} ({_fmt(st['within'])})")
            lines.append(
                f"| {row['twin']} | {row['real']} | "
                + " | ".join(cells)
                + f" | {_fmt(row['attenuation_w1'])} |"
            )
        if "codebook" in r:
            cb = r["codebook"]
            lines += [
                "",
                f"### SIFT codebook distance ({cb['words']} words on {cb['reference']}'s "
                "descriptors; Jensen-Shannon divergence to it, base 2)",
                "",
                f"Two halves of {cb['reference']}: {_fmt(cb['split_half'])}.",
                "",
                "| set | JS to " + cb["reference"] + " |",
                "|---|---|",
            ]
            lines += [f"| {k} | {_fmt(v)} |" for k, v in cb["to_reference"].items()]
        lines += [
            "",
            "### Projected area edge-on against face-on (twin, `sim.visibility`)",
            "",
            "| threat | along its length (median, min-max) | across (median, min-max) | "
            "median over 6 in-plane turns |",
            "|---|---|---|---|",
        ]
        for source, e in r["edge_on"].items():
            cells = [
                f"{_fmt(e[k]['median'])} ({_fmt(e[k]['min'])}-{_fmt(e[k]['max'])})"
                for k in ("along_length", "across", "median")
            ]
            lines.append(f"| twin {source} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += [
        f"Runtime {meta['runtime_s']:.0f} s. Packages: "
        + ", ".join(f"{k} {v}" for k, v in meta["package_versions"].items())
        + ".",
        "",
    ]
    (out / f"threat_realism{suffix}.md").write_text("\n".join(lines))
    clean = {}
    for kind, r in reports.items():
        clean[kind] = {k: v for k, v in r.items() if k != "views"}
    report = {**meta, "settings": settings(args), "threats": clean}
    (out / f"threat_realism{suffix}.json").write_text(json.dumps(report, indent=1))
    log(f"wrote {out / f'threat_realism{suffix}.md'}")


def settings(args) -> dict:
    return {
        "members": args.members,
        "crops": args.crops,
        "matched_side": MATCHED_SIDE,
        "codebook": CODEBOOK,
        "opaque": OPAQUE,
        "isolated_cap": ISOLATED_CAP,
        "binning": BINNING,
        "poses_deg": POSES,
        "seeds": SEED,
        "sensitivity": {k: [list(v) for v in vs] for k, vs in SENSITIVITY.items()},
        "within": WITHIN,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--small", action="store_true", help="2 members, 4 crops per set")
    parser.add_argument("--members", type=int, default=None, help="twin renders per source")
    parser.add_argument("--crops", type=int, default=None, help="most real crops per set")
    parser.add_argument("--threat", default="both", choices=("handgun", "razor_blade", "both"))
    parser.add_argument("--out", type=pathlib.Path, default=RESULTS, help="results folder")
    args = parser.parse_args(argv)
    if args.members is None:
        args.members = 2 if args.small else 24
    if args.crops is None and args.small:
        args.crops = 4
    if args.members < 2:
        parser.error("--members: expected at least 2")
    t0 = time.time()
    try:
        root = GDXray().root
    except (FileNotFoundError, NotADirectoryError, ValueError):
        root = None
        log("GDXray not found ($XRAYJAX_GDXRAY): twin statistics only")
    kinds = sim.THREATS if args.threat == "both" else (args.threat,)
    reports = {kind: measure(kind, args, root) for kind in kinds}
    args.out.mkdir(parents=True, exist_ok=True)
    suffix = "_small" if args.small else ""
    figure(reports, args.out / f"threat_realism_members{suffix}.png")
    meta = {
        "script": "paper_repro/threat_realism.py",
        "small": bool(args.small),
        "gdxray": root is not None,
        "runtime_s": time.time() - t0,
        "package_versions": xrayjax.package_versions(),
    }
    write(reports, args, args.out, meta)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
