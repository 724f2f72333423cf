"""`xrayjax demo`: an active-vision inspection of a twin bag."""

import argparse

NAME = "demo"
HELP = "inspect a digital-twin bag with the active-vision loop (Q-learning, multi-view validation)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--threat", default="handgun", choices=("handgun", "razor_blade", "none"))
    parser.add_argument("--seed", type=int, default=2101, help="bag seed (default 2101)")
    parser.add_argument(
        "--start",
        type=float,
        default=None,
        help="first stage angle, degrees (default: drawn from the seed)",
    )
    parser.add_argument("--strategy", default="q", choices=("q", "random", "single"))
    parser.add_argument(
        "--no-validate", action="store_true", help="skip the multi-view false-alarm elimination"
    )
    parser.add_argument("--max-views", type=int, default=5)
    parser.add_argument(
        "--quick",
        action="store_true",
        help="a smaller detector (fewer training renders and codebook entries)",
    )
    parser.add_argument(
        "--recipe",
        default=None,
        help="the twin detector's recipe, a name or a TOML path (default twin-<threat>)",
    )
    parser.add_argument(
        "--retrain",
        action="store_true",
        help="train the detector even when the model cache ($XRAYJAX_CACHE/models, by "
        "default ~/.cache/xrayjax/models) holds it",
    )
    parser.add_argument("--out", default="xrayjax_demo.png", help="figure of the inspection (PNG)")


def run(args: argparse.Namespace) -> int:
    import sys

    kind = "handgun" if args.threat == "none" else args.threat
    if args.max_views < 1:
        raise SystemExit("--max-views: expected >= 1")
    print(
        f"xrayjax demo: the {kind} twin system{' (quick detector)' if args.quick else ''}; "
        "a first run trains its detector, later runs read it from the model cache",
        file=sys.stderr,
        flush=True,
    )

    import jax
    import numpy as np

    from xrayjax import active, pipelines, sim
    from xrayjax.evaluation import iou
    from xrayjax.plot import plot_inspection

    # Compiled renderer and detector kernels kept beside the models: a later demo skips
    # most of XLA's compilation (unless the caller chose a compilation cache of its own).
    if not jax.config.jax_compilation_cache_dir:
        jax.config.update(
            "jax_compilation_cache_dir", str(pipelines.twin_cache_dir().parent / "jax")
        )
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)

    try:
        pipelines.twin_recipe(kind, args.quick, args.recipe)
    except (FileNotFoundError, ValueError) as error:
        message = str(error).removeprefix("recipe: ").removeprefix("recipe ")
        raise SystemExit(f"--recipe: {message}") from None
    system = pipelines.twin_system(
        kind, quick=args.quick, verbose=True, recipe=args.recipe, retrain=args.retrain
    )
    print(f"Q matrix (percent of its largest entry; rows: states, columns: rotations), {kind}:")
    print(system.diagram.table(system.q))
    policy = system.diagram.policy(system.q)
    print("next best view: " + ", ".join(f"{s} -> {a:+g} deg" for s, a in policy.items()))

    threat = None if args.threat == "none" else kind
    bag = sim.make_bag(jax.random.key(args.seed), threat=threat, textures="procedural")
    rng = np.random.default_rng(args.seed)
    start = float(rng.choice(np.arange(0.0, 360.0, 10.0))) if args.start is None else args.start
    config = active.InspectionConfig(
        strategy=args.strategy, validate=not args.no_validate, max_views=args.max_views
    )
    print(
        f"inspecting bag {args.seed} ({threat or 'no threat'}) from {start:g} deg, "
        f"strategy {args.strategy}"
    )
    views = pipelines.BagViews(system, bag, args.seed, verbose=True)
    result, images, truths = pipelines.inspect_bag(system, views, start, config, rng)
    print(result.summary())
    if threat is not None:
        v = result.final_view
        if v is None:
            print("ground truth: the threat was missed")
        else:
            overlap = max(float(iou(b, truths[v])) for b in result.final_boxes)
            print(
                f"ground truth: best overlap a_o = {overlap:.2f} in view {v + 1} ({'hit' if overlap > 0.3 else 'false alarm'} at a_o > 0.3)"
            )
    elif result.threat:
        print("ground truth: the bag holds no threat (false alarm)")
    fig = plot_inspection(result, images, truths, title=f"bag {args.seed}, {args.strategy}")
    fig.savefig(args.out, dpi=110)
    print(f"figure: {args.out}")
    return 0
