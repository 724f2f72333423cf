"""Digital twin: a 180-view sequence and one full-size view, JAX against NumPy.

Renders the default bag (`make_bag`, procedural textures) with `xrayjax.sim.sequence` at the
default binning (552 x 672) and one view at the detector's full 2208 x 2688 pixels, and the
same line integrals with the NumPy implementation (`xrayjax.sim.line_integrals_numpy`, same
windows, float64) on a few views, timing both in the same run. `--small` renders fewer,
smaller views. `--bags`: the first `render` call on several new bags (one compilation for all).
`--realism` (after the timings) or `--realism-only`: default bags against the GDXray baggage
scenes of `$XRAYJAX_GDXRAY` (statistics only; skipped without GDXray); with
`--realism-figures` also a figure with GDXray images in outputs/ (never committed) and
docs/twin_realism.png (procedural twin bags and the statistics only). `--figure` writes
docs/twin_sequence.png (twin images only); `--fit-tone` fits `Rig.tone` to GDXray.

Each benchmark writes its section of benchmarks/README.md (`twin`, `twin-bags`,
`twin-realism`) and benchmarks/results/<section>.json (`--no-write`: print only).

    python benchmarks/twin.py [--small] [--bags] [--realism | --realism-only] [--figure]
"""

import argparse
import os
import pathlib
import statistics
import time

import _report
import jax
import jax.numpy as jnp
import numpy as np

from xrayjax import sim
from xrayjax.sim import HISTOGRAM_BINS, line_integrals_numpy


def _timed(fn, repeat):
    times = []
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        jax.block_until_ready(out)
        times.append(time.perf_counter() - t)
    return out, times


def benchmark(small: bool, write: bool = True, argv=None) -> None:
    views = 12 if small else 180
    binning = 8 if small else 4
    numpy_views = 1 if small else 3
    full_binning = 2 if small else 1
    full_repeat = 2 if small else 3
    rig = sim.Rig(binning=binning)
    full = sim.Rig(binning=full_binning)
    rows, cols = rig.image_shape
    fr, fc = full.image_shape
    report = _report.Report(
        "twin",
        "Digital twin rendering (`benchmarks/twin.py`)",
        'The default bag (`make_bag(jax.random.key(0), textures="procedural")`) rendered by '
        "`xrayjax.sim` (float32, windowed `lax.scan` over objects, one jitted call per view) "
        "against the NumPy implementation of the same line integrals (the baseline: "
        "`xrayjax.sim.line_integrals_numpy`, float64, same windows). The sequence's NumPy time "
        f"is extrapolated from the median of {numpy_views} views. Warm medians of 5 views "
        f"({rows} x {cols}) and of {full_repeat} full views ({fr} x {fc}); the compile time "
        "apart.",
        small,
        argv=argv,
    )
    scene = sim.make_bag(jax.random.key(0), textures="procedural")
    members = sum(int(np.sum(np.asarray(g.density) != 0)) for g in scene.groups) + 1
    gammas = jnp.deg2rad(2.0 * jnp.arange(float(views)))
    report.settings["Bag"] = f"{members} objects in {len(scene.groups) + 1} groups"

    t = time.perf_counter()
    jax.block_until_ready(sim.render(scene, rig, 0.0, jax.random.key(1), quantize=True))
    compile_s = time.perf_counter() - t
    _, per_view = _timed(lambda: sim.render(scene, rig, 0.1, jax.random.key(1)), 5)
    t = time.perf_counter()
    cpu = time.process_time()
    images, boxes, P = sim.sequence(scene, rig, gammas, jax.random.key(2))
    jax.block_until_ready(images)
    seq_s = time.perf_counter() - t
    seq_cpu = time.process_time() - cpu

    np_times = []
    for g in np.asarray(gammas[:numpy_views]):
        t = time.perf_counter()
        reference = line_integrals_numpy(scene, rig, float(g))
        np_times.append(time.perf_counter() - t)
    L = np.asarray(sim.line_integrals(scene, rig, gammas[numpy_views - 1]), np.float64)
    err = float(np.abs(L - reference).max())
    np_view = statistics.median(np_times)
    jax_view = statistics.median(per_view)

    t = time.perf_counter()
    jax.block_until_ready(sim.render(scene, full, 0.0))
    full_first = time.perf_counter() - t
    _, full_times = _timed(lambda: sim.render(scene, full, 0.1), full_repeat)
    t = time.perf_counter()
    line_integrals_numpy(scene, full, 0.1)
    full_np = time.perf_counter() - t
    full_jax = statistics.median(full_times)

    report.table(
        None,
        ["task", "JAX (float32)", "NumPy (float64, baseline)", "ratio"],
        [
            ["compile (first view)", f"{compile_s:.1f} s", "", ""],
            [
                f"one {rows} x {cols} view, warm median",
                f"{1e3 * jax_view:.0f} ms",
                f"{1e3 * np_view:.0f} ms (median of {numpy_views})",
                f"{np_view / jax_view:.1f}x",
            ],
            [
                f"{views} views, `sequence` (images, boxes, P)",
                f"{seq_s:.1f} s wall, {seq_cpu:.1f} CPU-s",
                f"{views * np_view:.0f} s (extrapolated)",
                f"{views * np_view / seq_s:.1f}x",
            ],
            [
                f"one {fr} x {fc} view, warm median",
                f"{full_jax:.2f} s (first {full_first:.1f} s)",
                f"{full_np:.1f} s",
                f"{full_np / full_jax:.1f}x",
            ],
        ],
    )
    report.figures = {
        "objects": members,
        "compile_s": compile_s,
        "view": {"shape": [rows, cols], "jax_s": jax_view, "numpy_s": np_view},
        "sequence": {
            "views": views,
            "wall_s": seq_s,
            "cpu_s": seq_cpu,
            "numpy_s_extrapolated": views * np_view,
        },
        "full_view": {
            "shape": [fr, fc],
            "jax_s": full_jax,
            "jax_first_s": full_first,
            "numpy_s": full_np,
        },
        "max_abs_diff_line_integral": err,
        "max_line_integral": float(reference.max()),
    }
    speedup = views * np_view / seq_s
    verdict = lambda ok: "met" if ok else "not met"  # noqa: E731
    target = (
        f"Target (180 views within 30 s on 2 cores, at least 5x NumPy): {seq_cpu:.1f} CPU-s "
        f"({verdict(seq_cpu <= 30)}), {seq_s:.1f} s wall ({verdict(seq_s <= 30)}), "
        f"{speedup:.1f}x NumPy ({verdict(speedup >= 5)})."
        if not small
        else "The 180-view target (30 s on 2 cores, 5x NumPy) is judged on the full run."
    )
    report.note(
        f"max |JAX float32 - NumPy float64| line integral: {err:.1e} (largest value "
        f"{reference.max():.1f}). The {views}-view sequence kept {seq_cpu / seq_s:.2f} cores "
        f"busy on average. {target}"
    )
    report.write(write)
    del boxes, P


def bags(n_bags: int = 5, small: bool = False, write: bool = True, argv=None) -> None:
    """First-call time of `render` on `n_bags + 1` different default bags (one compile
    expected: bags share `sim.BAG_LAYOUT`)."""
    rig = sim.Rig(binning=8 if small else 4)
    rows, cols = rig.image_shape
    report = _report.Report(
        "twin-bags",
        "Digital twin: one compilation for every bag (`benchmarks/twin.py --bags`)",
        f"The first `render` call ({rows} x {cols}, noise, uint8) on {n_bags + 1} different "
        'default bags (`make_bag(jax.random.key(200 + i), textures="procedural")`), one '
        "after the other in one process. Bags are built on a fixed group layout "
        "(`xrayjax.sim.BAG_LAYOUT`), so only the first call compiles; the baseline is that "
        "first call.",
        small,
        argv=argv,
    )
    scenes = [
        sim.make_bag(jax.random.key(200 + i), textures="procedural") for i in range(n_bags + 1)
    ]
    first = []
    for scene in scenes:
        t = time.perf_counter()
        jax.block_until_ready(sim.render(scene, rig, 0.3, jax.random.key(1), quantize=True))
        first.append(time.perf_counter() - t)
    _, warm = _timed(lambda: sim.render(scenes[-1], rig, 0.4, jax.random.key(1)), 3)
    later = statistics.median(first[1:])
    table = [["bag 1 (includes compilation; baseline)", f"{first[0]:.2f}", "1"]]
    for i, t in enumerate(first[1:], 2):
        table.append([f"bag {i} (new bag, same configuration)", f"{t:.2f}", f"{t / first[0]:.3f}"])
    table.append([f"median of bags 2-{n_bags + 1}", f"{later:.2f}", f"{later / first[0]:.3f}"])
    table.append(
        [
            "warm view of the last bag, median of 3",
            f"{statistics.median(warm):.2f}",
            f"{statistics.median(warm) / first[0]:.3f}",
        ]
    )
    report.table(None, ["first `render` call", "s", "vs bag 1"], table)
    report.figures = {
        "shape": [rows, cols],
        "first_call_s": first,
        "median_later_s": later,
        "warm_s": statistics.median(warm),
    }
    report.write(write)


def _real_scenes():
    """GDXray baggage scenes of `$XRAYJAX_GDXRAY` (large ones resized to 672 x 552), or None."""
    import cv2

    root = os.environ.get("XRAYJAX_GDXRAY")
    if not root or not pathlib.Path(root).is_dir():
        return None
    from xrayjax.data import GDXray

    data = GDXray(root)
    real = []
    crops = ("B0049", "B0050", "B0051", "B0079", "B0080", "B0081")  # single objects
    for series in data.series("Baggages"):
        numbers = data.image_numbers(series)
        if not numbers or series in crops:
            continue
        image = data.load_image(series, numbers[0])
        if image.shape[0] > 1000 or image.shape[1] > 1000:
            image = cv2.resize(image, (672, 552), interpolation=cv2.INTER_AREA)
        real.append((series, image))
    return real


def fit_tone(n_bags: int = 16, rounds: int = 2) -> None:
    """Fit `Rig.tone` so that twin bags have the bag-region gray levels of GDXray.

    Quantile matching of the mean (over images) cumulative histograms: the twin's optical
    density at each tone knot is mapped to the GDXray gray level of the same dark share.
    Procedural and GDXray-textured bags count equally; the latter are built with the previous
    round's curve (their clutter's attenuation is read through it), starting from the
    default. Bags of seeds 300.. (not those of `--realism`), at random stage angles, noise on.
    `DEFAULT_TONE` is this fit with its three lowest knots raised to 0.060, 0.066, 0.078
    (chosen on development bags, seeds 400-423: the light fringe of the bags).
    """
    real = _real_scenes()
    if real is None:
        print("fit-tone: XRAYJAX_GDXRAY not set; skipped")
        return
    levels = np.arange(256)
    # share of bag pixels at or darker than each gray level, mean over images
    dark_real = np.mean(
        [(image[sim.bag_mask(image)][None, :] <= levels[:, None]).mean(1) for _, image in real],
        axis=0,
    )
    flat = sim.Rig(tone=sim.TONE_KNOTS)  # gray = black + (white - black) * I/I0
    knots = np.asarray(sim.TONE_KNOTS)
    tone = np.asarray(sim.Rig().tone)
    for _ in range(rounds):
        previous = sim.Rig(tone=tuple(tone))
        dark_twin = []
        for source in ("procedural", "gdxray"):
            for seed in range(n_bags):
                scene = sim.make_bag(jax.random.key(300 + seed), textures=source, rig=previous)
                gamma = 2 * np.pi * ((0.37 * seed) % 1.0)
                shown = np.asarray(sim.render(scene, flat, gamma, jax.random.key(seed)))
                # bag region of the linear display (a mask of the fitted display would feed back)
                mask = sim.bag_mask(np.round(shown).astype(np.uint8))
                fraction = (shown[mask] - float(flat.black)) / (
                    float(flat.white) - float(flat.black)
                )
                density = -np.log(np.clip(fraction, 1e-6, None)) / float(flat.gain)
                dark_twin.append((density[None, :] >= knots[:, None]).mean(1))
        dark_twin = np.mean(dark_twin, axis=0)  # share of bag pixels at least this dense
        gray = np.interp(dark_twin, dark_real, levels)  # GDXray gray of the same dark share
        fraction = (gray - float(flat.black)) / (float(flat.white) - float(flat.black))
        tone = -np.log(np.clip(fraction, 1e-3, 1.0)) / float(flat.gain)
        tone[0] = 0.0
        tone = np.maximum.accumulate(tone) + 1e-3 * np.arange(len(tone))
        print("tone =", ", ".join(f"{t:.3f}" for t in tone))


def realism(n_bags: int = 6, small: bool = False, write=True, argv=None, figures=False):
    real = _real_scenes()
    if real is None:
        print(
            "realism: XRAYJAX_GDXRAY is not set (or not a folder): the comparison with GDXray "
            "is skipped; the twin-realism section is left as it is"
        )
        return
    report = _report.Report(
        "twin-realism",
        "Digital twin: realism against GDXray (`benchmarks/twin.py --realism-only`)",
        "Statistics of the bag region (`xrayjax.sim.bag_statistics`) of the GDXray baggage "
        "scenes in `XRAYJAX_GDXRAY` (the baseline; one image per series, single-object series "
        f"left out, large ones resized to 672 x 552) and of {n_bags} held-out twin bags of each "
        "kind (seeds 100 on, 552 x 672, noise on; procedural and GDXray-derived textures). "
        "Keypoints are OpenCV SIFT per 10^4 bag pixels with the image rescaled so that the "
        'square root of the bag area is 400 px ("native": at the image\'s own size); '
        "histograms of 16 bins of 16 gray levels, each the mean over images of the share of "
        "bag pixels; intersection 1 = identical. Only numbers of GDXray images are written.",
        small,
        argv=argv,
    )
    rig = sim.Rig()
    twin = []
    for seed in range(n_bags):
        for source in ("procedural", "gdxray"):
            scene = sim.make_bag(jax.random.key(100 + seed), textures=source)
            image = np.asarray(
                sim.render(scene, rig, 0.5 * seed, jax.random.key(seed), quantize=True)
            )
            twin.append((f"twin {source} {seed}", image))
    rows = []
    for name, image in real + twin:
        rows.append((name, sim.bag_statistics(image)))
    keys = (
        "mean",
        "median",
        "q10",
        "q90",
        "near_black",
        "keypoints_per_10k",
        "keypoints_per_10k_native",
    )

    def mean_of(prefix):
        sel = [st for name, st in rows if name.startswith(prefix)]
        return {k: np.mean([s[k] for s in sel], axis=0) for k in sel[0]}

    groups = {
        "GDXray": mean_of("B"),
        "twin procedural": mean_of("twin procedural"),
        "twin gdxray": mean_of("twin gdxray"),
    }
    report.settings["GDXray scenes"] = ", ".join(name for name, _ in real)
    ref = groups["GDXray"]["histogram"]
    width = 256 // HISTOGRAM_BINS
    report.table(
        None,
        [
            "set",
            "mean gray",
            "median",
            "q10",
            "q90",
            "near-black (< 30)",
            "SIFT / 10^4 px",
            "native",
            "histogram intersection",
        ],
        [
            [name]
            + [f"{st[k]:.3g}" for k in keys]
            + [f"{np.minimum(st['histogram'], ref).sum():.3f}"]
            for name, st in groups.items()
        ],
    )
    ratios = {n: st["histogram"] / np.maximum(ref, 1e-9) for n, st in groups.items()}
    report.table(
        f"Per-bin ratio of the twin's histogram to GDXray's (bins of {width} gray levels):",
        ["set"] + [f"{width * i}-{width * (i + 1)}" for i in range(HISTOGRAM_BINS)],
        [[name] + [f"{r:.2f}" for r in ratios[name]] for name in list(groups)[1:]],
    )
    target_rows = []
    for name in list(groups)[1:]:
        st = groups[name]
        worst = np.maximum(ratios[name], 1.0 / np.maximum(ratios[name], 1e-9))
        i = int(np.argmax(worst))
        density = st["keypoints_per_10k"] / groups["GDXray"]["keypoints_per_10k"]
        met = worst[i] <= 1.5 and 1 / 1.5 <= density <= 1.5
        target_rows.append(
            [
                name,
                f"{worst[i]:.2f} ({width * i}-{width * (i + 1)})",
                f"{density:.2f}x",
                f"{st['near_black']:.3f}",
                "met" if met else "not met",
            ]
        )
    report.table(
        "Against the target (within a factor 1.5 of GDXray in every bin and in keypoint density):",
        [
            "bags",
            "largest per-bin factor (bin)",
            "keypoint density vs GDXray",
            f"near-black (GDXray {groups['GDXray']['near_black']:.3f})",
            "target",
        ],
        target_rows,
    )
    report.figures = {
        "sets": {name: {k: st[k] for k in (*keys, "histogram")} for name, st in groups.items()},
        "images": {name: {k: st[k] for k in (*keys, "histogram")} for name, st in rows},
    }
    report.write(write)
    if figures:
        _figure(real, twin, groups)


def _figure(real, twin, groups):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = pathlib.Path("outputs") / "twin_vs_gdxray.png"
    out.parent.mkdir(exist_ok=True)
    shown = real[:3] + twin[:3]
    fig, axes = plt.subplots(2, 4, figsize=(16, 7))
    for ax, (name, image) in zip(axes.ravel()[:3], shown[:3], strict=True):
        ax.imshow(image, cmap="gray", vmin=0, vmax=255)
        ax.set_title(f"GDXray {name}")
        ax.axis("off")
    for ax, (name, image) in zip(axes.ravel()[4:7], shown[3:], strict=True):
        ax.imshow(image, cmap="gray", vmin=0, vmax=255)
        ax.set_title(name)
        ax.axis("off")
    centres = np.arange(8, 256, 16)
    for name, st in groups.items():
        axes[0, 3].plot(centres, st["histogram"], marker="o", label=name)
    axes[0, 3].set_title("gray levels of the bag region")
    axes[0, 3].legend()
    names = list(groups)
    axes[1, 3].bar(names, [groups[n]["keypoints_per_10k"] for n in names])
    axes[1, 3].set_title("SIFT keypoints per 10^4 bag px (matched bag size)")
    axes[1, 3].tick_params(axis="x", rotation=20)
    fig.tight_layout()
    fig.savefig(out, dpi=80)
    plt.close(fig)
    print(f"figure: {out} (contains GDXray images: never commit it)")
    _realism_figure(twin, groups)


def _realism_figure(twin, groups, path="docs/twin_realism.png"):
    """Twin bags (procedural textures only) beside the bag-region statistics of every set.

    GDXray enters as numbers only (histogram shares, ratios, densities): no GDXray pixels.
    """
    import matplotlib.pyplot as plt

    shown = [(name, image) for name, image in twin if name.startswith("twin procedural")][:2]
    fig, axes = plt.subplots(1, 5, figsize=(22, 4.6), width_ratios=(1.2, 1.2, 1.3, 1.3, 0.9))
    for ax, (name, image) in zip(axes[:2], shown, strict=True):
        ax.imshow(image, cmap="gray", vmin=0, vmax=255)
        ax.set_title(name)
        ax.axis("off")
    width = 256 // HISTOGRAM_BINS
    centres = np.arange(width / 2, 256, width)
    ref = groups["GDXray"]["histogram"]
    colors = dict(zip(groups, ("k", "tab:blue", "tab:orange"), strict=False))
    for name, st in groups.items():
        axes[2].plot(centres, st["histogram"], marker="o", label=name, color=colors.get(name))
        if name != "GDXray":
            ratio = st["histogram"] / np.maximum(ref, 1e-9)
            axes[3].plot(centres, ratio, marker="o", label=name, color=colors.get(name))
    axes[2].set_title(f"gray levels of the bag region ({HISTOGRAM_BINS} bins)")
    axes[2].set_xlabel("gray level")
    axes[2].set_ylabel("share of bag pixels")
    axes[2].legend()
    axes[3].axhspan(1 / 1.5, 1.5, color="0.9", label="within 1.5x")
    axes[3].axhline(1.0, color="0.5", lw=0.8)
    axes[3].set_yscale("log")
    ticks = (0.4, 0.5, 2 / 3, 1.0, 1.5, 2.0, 2.5)
    axes[3].set_yticks(ticks, [f"{t:.2g}" for t in ticks])
    axes[3].minorticks_off()
    axes[3].set_ylim(0.33, 3.0)
    axes[3].set_title("twin share / GDXray share, per bin")
    axes[3].set_xlabel("gray level")
    axes[3].legend()
    names = list(groups)
    kp = [groups[n]["keypoints_per_10k"] for n in names]
    nb = [groups[n]["near_black"] for n in names]
    x = np.arange(len(names))
    axes[4].bar(x - 0.2, np.asarray(kp) / kp[0], 0.4, label="SIFT keypoints / area (rel.)")
    axes[4].bar(x + 0.2, np.asarray(nb) / nb[0], 0.4, label="near-black share (rel.)")
    axes[4].set_xticks(x, [n.replace("twin ", "twin\n") for n in names])
    axes[4].set_title("relative to GDXray")
    axes[4].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=65)
    plt.close(fig)
    print(f"figure: {path} (twin images of procedural bags and statistics only)")


def figure(path: str = "docs/twin_sequence.png") -> None:
    """A twin sequence with good and bad poses of the threat (procedural textures only)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rig = sim.Rig()
    scene = sim.make_bag(jax.random.key(11), threat="handgun", textures="procedural")
    degrees = np.arange(0.0, 360.0, 10.0)
    vis = np.array([float(sim.visibility(scene, rig, np.deg2rad(d))) for d in degrees])
    picks = [int(np.argmax(vis)), int(np.argmin(vis)), int(np.argmin(np.abs(vis - 0.75)))]
    gammas = jnp.asarray(np.deg2rad(degrees[picks]))
    images, boxes, _ = sim.sequence(scene, rig, gammas, jax.random.key(3))
    fig = plt.figure(figsize=(14, 7.2))
    for i, label in enumerate(("good pose", "bad pose (edge-on)", "intermediate")):
        ax = fig.add_subplot(2, 3, i + 1)
        ax.imshow(np.asarray(images[i]), cmap="gray", vmin=0, vmax=255)
        x1, y1, x2, y2 = np.asarray(boxes[i])
        ax.add_patch(plt.Rectangle((x1, y1), x2 - x1, y2 - y1, fill=False, color="red", lw=1.5))
        ax.set_title(
            f"{label}: gamma = {degrees[picks[i]]:.0f} deg, visibility {vis[picks[i]]:.2f}"
        )
        ax.axis("off")
    ax = fig.add_subplot(2, 1, 2)
    ax.plot(degrees, vis, marker="o")
    ax.set_xlabel("stage angle gamma (degrees)")
    ax.set_ylabel("visibility of the handgun")
    ax.set_title("projected area relative to face-on (digital twin, procedural textures)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=72)
    print(f"figure: {path}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--small", action="store_true", help="fewer, smaller views")
    parser.add_argument("--realism", action="store_true", help="compare with GDXray scenes")
    parser.add_argument(
        "--realism-only", action="store_true", help="the GDXray comparison without the timings"
    )
    parser.add_argument(
        "--realism-figures",
        action="store_true",
        help="with --realism: also write outputs/twin_vs_gdxray.png and docs/twin_realism.png",
    )
    parser.add_argument("--figure", action="store_true", help="write docs/twin_sequence.png")
    parser.add_argument("--fit-tone", action="store_true", help="fit Rig.tone to GDXray")
    parser.add_argument(
        "--bags", action="store_true", help="only the per-bag first-call times of `render`"
    )
    _report.add_arguments(parser)
    args = parser.parse_args(argv)
    argv = None if argv is None else ["benchmarks/twin.py", *argv]
    write = not args.no_write
    if args.figure:
        figure()
        return 0
    if args.fit_tone:
        fit_tone()
        return 0
    if args.bags:
        bags(small=args.small, write=write, argv=argv)
        return 0
    n_bags = 3 if args.small else 12
    if args.realism_only:
        realism(n_bags, args.small, write, argv, args.realism_figures)
        return 0
    benchmark(args.small, write, argv)
    if args.realism:
        realism(n_bags, args.small, write, argv, args.realism_figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
