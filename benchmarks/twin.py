"""Digital twin: a 180-view sequence and one full-size view, JAX against NumPy.

Renders the default bag (`make_bag`, procedural textures) with `xrayjax.sim.sequence` at the
default binning (552 x 672) and one view at the detector's full 2208 x 2688 pixels, and the
same line integrals with the NumPy implementation (`xrayjax.sim.line_integrals_numpy`, same
windows, float64) on a few views, timing both in the same run. Prints compile time, warm medians and
ratios. `--small` renders fewer, smaller views. `--realism` also compares default bags with
the GDXray baggage scenes of `$XRAYJAX_GDXRAY` (a figure with GDXray images to outputs/,
never committed, and docs/twin_realism.png: procedural twin bags and the statistics only);
`--figure` writes docs/twin_sequence.png (twin images only).

    python benchmarks/twin.py [--small] [--realism | --realism-only] [--figure]
"""

import argparse
import os
import pathlib
import statistics
import time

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


def benchmark(small: bool) -> None:
    views = 12 if small else 180
    binning = 8 if small else 4
    numpy_views = 1 if small else 3
    rig = sim.Rig(binning=binning)
    scene = sim.make_bag(jax.random.key(0), textures="procedural")
    members = sum(int(np.sum(np.asarray(g.density) != 0)) for g in scene.groups) + 1
    gammas = jnp.deg2rad(2.0 * jnp.arange(float(views)))
    rows, cols = rig.image_shape
    print(f"default bag: {members} objects in {len(scene.groups) + 1} groups; {rows} x {cols} px")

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
    err = np.abs(L - reference).max()
    np_view = statistics.median(np_times)
    jax_view = statistics.median(per_view)

    full = sim.Rig(binning=1 if not small else 2)
    t = time.perf_counter()
    jax.block_until_ready(sim.render(scene, full, 0.0))
    full_first = time.perf_counter() - t
    _, full_times = _timed(lambda: sim.render(scene, full, 0.1), 2 if small else 3)
    t = time.perf_counter()
    line_integrals_numpy(scene, full, 0.1)
    full_np = time.perf_counter() - t

    print()
    print("| task | JAX (float32) | NumPy (float64) | ratio |")
    print("|---|---|---|---|")
    print(f"| compile (first view) | {compile_s:.1f} s | | |")
    print(
        f"| one {rows} x {cols} view, warm median | {1e3 * jax_view:.0f} ms | "
        f"{1e3 * np_view:.0f} ms (median of {numpy_views}) | {np_view / jax_view:.1f}x |"
    )
    print(
        f"| {views} views `sequence` (incl. boxes, P) | {seq_s:.1f} s | "
        f"{views * np_view:.0f} s (extrapolated) | {views * np_view / seq_s:.1f}x |"
    )
    fr, fc = full.image_shape
    print(
        f"| one {fr} x {fc} view, warm median | {statistics.median(full_times):.2f} s "
        f"(first {full_first:.1f} s) | {full_np:.1f} s | "
        f"{full_np / statistics.median(full_times):.1f}x |"
    )
    print(
        f"\nmax |JAX float32 - NumPy float64| line integral: {err:.2e} (max {reference.max():.1f})"
    )
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"{views}-view sequence used {seq_cpu:.1f} CPU-seconds ({seq_cpu / seq_s:.2f} cores busy "
        f"on average); 1-minute load average at the end: {load:.1f} on {os.cpu_count()} cores"
    )
    del boxes, P


def bags(n_bags: int = 5, small: bool = False) -> None:
    """First-call time of `render` on `n_bags` different default bags (one compile expected)."""
    rig = sim.Rig(binning=8 if small else 4)
    scenes = [
        sim.make_bag(jax.random.key(200 + i), textures="procedural") for i in range(n_bags + 1)
    ]
    first = []
    for scene in scenes:
        t = time.perf_counter()
        jax.block_until_ready(sim.render(scene, rig, 0.3, jax.random.key(1), quantize=True))
        first.append(time.perf_counter() - t)
    _, warm = _timed(lambda: sim.render(scenes[-1], rig, 0.4, jax.random.key(1)), 3)
    rows, cols = rig.image_shape
    print(f"\n| {n_bags + 1} default bags, {rows} x {cols}, first `render` call per bag | s |")
    print("|---|---|")
    print(f"| bag 1 (compile) | {first[0]:.2f} |")
    for i, t in enumerate(first[1:], 2):
        print(f"| bag {i} (new bag, same config) | {t:.2f} |")
    print(f"| median of bags 2-{n_bags + 1} | {statistics.median(first[1:]):.2f} |")
    print(f"| warm view of the last bag, median of 3 | {statistics.median(warm):.2f} |")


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


def realism(n_bags: int = 6) -> None:
    real = _real_scenes()
    if real is None:
        print("realism: XRAYJAX_GDXRAY not set; skipped")
        return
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
    print("\n| image | " + " | ".join(keys) + " |")
    print("|---|" + "---|" * len(keys))
    for name, st in rows:
        print(f"| {name} | " + " | ".join(f"{st[k]:.3g}" for k in keys) + " |")

    def mean_of(prefix):
        sel = [st for name, st in rows if name.startswith(prefix)]
        return {k: np.mean([s[k] for s in sel], axis=0) for k in sel[0]}

    groups = {
        "GDXray": mean_of("B"),
        "twin procedural": mean_of("twin procedural"),
        "twin gdxray": mean_of("twin gdxray"),
    }
    print("\n| set | " + " | ".join(keys) + " | histogram intersection with GDXray |")
    print("|---|" + "---|" * (len(keys) + 1))
    ref = groups["GDXray"]["histogram"]
    for name, st in groups.items():
        inter = np.minimum(st["histogram"], ref).sum()
        print(f"| {name} | " + " | ".join(f"{st[k]:.3g}" for k in keys) + f" | {inter:.3f} |")
    width = 256 // HISTOGRAM_BINS
    print(f"\nhistograms ({HISTOGRAM_BINS} bins of {width} gray levels, share of bag pixels):")
    for name, st in groups.items():
        print(f"  {name:16s}", " ".join(f"{v:.3f}" for v in st["histogram"]))
    print("\n| set | " + " | ".join(f"{width * i}-{width * (i + 1)}" for i in range(16)) + " |")
    print("|---|" + "---|" * 16)
    for name, st in groups.items():
        ratio = st["histogram"] / np.maximum(ref, 1e-9)
        print(f"| {name} / GDXray | " + " | ".join(f"{r:.2f}" for r in ratio) + " |")
    for name, st in groups.items():
        ratio = st["histogram"] / np.maximum(ref, 1e-9)
        worst = np.maximum(ratio, 1.0 / np.maximum(ratio, 1e-9))
        i = int(np.argmax(worst))
        print(
            f"{name}: largest per-bin factor {worst[i]:.2f} (gray {width * i}-{width * (i + 1)}); "
            f"keypoint density {st['keypoints_per_10k'] / groups['GDXray']['keypoints_per_10k']:.2f}x; "
            f"near-black {st['near_black']:.3f}"
        )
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--small", action="store_true", help="fewer, smaller views")
    parser.add_argument("--realism", action="store_true", help="compare with GDXray scenes")
    parser.add_argument(
        "--realism-only", action="store_true", help="the GDXray comparison without the timings"
    )
    parser.add_argument("--figure", action="store_true", help="write docs/twin_sequence.png")
    parser.add_argument("--fit-tone", action="store_true", help="fit Rig.tone to GDXray")
    parser.add_argument(
        "--bags", action="store_true", help="only the per-bag first-call times of `render`"
    )
    args = parser.parse_args()
    if args.figure:
        figure()
        return
    if args.fit_tone:
        fit_tone()
        return
    if args.bags:
        bags(small=args.small)
        return
    if args.realism_only:
        realism(3 if args.small else 12)
        return
    benchmark(args.small)
    if args.realism:
        realism(3 if args.small else 12)


if __name__ == "__main__":
    main()
