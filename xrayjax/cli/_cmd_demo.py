"""`xrayjax demo`: the paper's active inspection (Fig. 2) of a digital-twin bag."""

import argparse
import math

from ._args import float_at_least, int_at_least

NAME = "demo"
HELP = (
    "inspect a digital-twin bag with the paper's active-vision loop (Q-learned next best "
    "view, epipolar and trifocal false-alarm elimination)"
)

_STRATEGIES = ("q", "random", "single")


def _angle(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite angle in degrees, got {text!r}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--threat", default="handgun", choices=("handgun", "razor_blade", "none"))
    parser.add_argument(
        "--seed", type=int_at_least(0), default=2101, help="bag seed, >= 0 (default 2101)"
    )
    parser.add_argument(
        "--start",
        type=_angle,
        default=None,
        help="first stage angle, degrees (the nearest recorded position; default: drawn from "
        "the seed)",
    )
    parser.add_argument(
        "--strategy",
        default="q",
        choices=_STRATEGIES,
        help="q: the next best view of the paper's Table 1 (default); random: a random "
        "rotation of Table 2; single: one view",
    )
    parser.add_argument(
        "--no-validate",
        action="store_true",
        help="skip the epipolar and trifocal false-alarm elimination (G)",
    )
    parser.add_argument(
        "--step",
        type=float_at_least(0.0, strict=True, maximum=90.0),
        default=2.0,
        help="degrees between the stage positions (default 2: the paper's 180 views)",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="a smaller detector and 10 reference poses instead of 100 (for a first look)",
    )
    parser.add_argument(
        "--recipe",
        default=None,
        help="the twin detector's recipe, a name or a TOML path (default twin-<threat>)",
    )
    parser.add_argument(
        "--protocol",
        default=None,
        help="the recipe of the loop's settings per threat (score threshold, pose distance "
        "cut, eps0, eps1, centre; default twin-paper-protocol, with --family "
        "twin-paper-protocol-family)",
    )
    parser.add_argument(
        "--family",
        action="store_true",
        help="the bag holds the member of the threat's family of its seed (another shape "
        "for every seed), found by the family's detector (default recipe twin-<threat>-family, "
        "protocol twin-paper-protocol-family)",
    )
    parser.add_argument(
        "--retrain",
        action="store_true",
        help="train the detector and render the reference poses even when the model cache "
        "($XRAYJAX_CACHE/models, by default ~/.cache/xrayjax/models) holds them",
    )
    parser.add_argument("--out", default="xrayjax_demo.png", help="figure of the inspection (PNG)")


def _recipe_error(flag: str, error: Exception) -> SystemExit:
    message = str(error).removeprefix("recipe: ").removeprefix("recipe ")
    message = message.removeprefix("protocol: ")
    return SystemExit(f"--{flag}: {message}")


def run(args: argparse.Namespace) -> int:
    import pathlib
    import sys

    kind = "handgun" if args.threat == "none" else args.threat
    n_views = round(360.0 / args.step)
    if abs(n_views * args.step - 360.0) > 1e-6:
        raise SystemExit(f"--step: expected a divisor of 360 degrees, got {args.step:g}")
    out = pathlib.Path(args.out)
    if not out.parent.is_dir():
        raise SystemExit(f"--out: the folder {str(out.parent)!r} does not exist")
    if out.suffix.lower() != ".png":
        raise SystemExit(f"--out: expected a .png file, got {args.out!r}")

    from xrayjax import active, pipelines

    if args.family:
        if args.recipe is None:
            args.recipe = f"twin-{kind}-family"
            try:
                pipelines.recipe_path(args.recipe)
            except (FileNotFoundError, ValueError):
                raise SystemExit(
                    f"--family: no family detector recipe for the {kind} ({args.recipe}.toml)"
                ) from None
        if args.protocol is None:
            args.protocol = "twin-paper-protocol-family"
    if args.protocol is None:
        args.protocol = "twin-paper-protocol"
    try:
        pipelines.twin_recipe(kind, args.quick, args.recipe)
    except (FileNotFoundError, ValueError) as error:
        raise _recipe_error("recipe", error) from None
    try:
        settings = pipelines.load_recipe(args.protocol)
        if kind not in settings:
            raise ValueError(f"{settings['path']} has no [{kind}] settings")
        pipelines.method_from_settings(kind, "q", True, settings[kind])
    except (FileNotFoundError, ValueError, KeyError, TypeError) as error:
        raise _recipe_error("protocol", error) from None

    print(
        f"xrayjax demo: the {kind} twin system{' (quick detector)' if args.quick else ''}; "
        "a first run trains its detector and renders its reference poses, later runs read "
        "them from the model cache",
        file=sys.stderr,
        flush=True,
    )
    import jax
    import numpy as np

    # Compiled renderer and detector kernels kept beside the models: a later demo skips
    # most of XLA's compilation (unless the caller chose a compilation cache of its own).
    if not jax.config.jax_compilation_cache_dir:
        jax.config.update(
            "jax_compilation_cache_dir", str(pipelines.twin_cache_dir().parent / "jax")
        )
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)

    from xrayjax.evaluation import iou
    from xrayjax.plot import inspection_views_figure

    system = pipelines.paper_twin_system(
        kind,
        quick=args.quick,
        verbose=True,
        recipe=args.recipe,
        protocol=args.protocol,
        retrain=args.retrain,
    )
    q = np.asarray(active.paper_q())
    states = active.PAPER_STATES
    print("Q matrix of the paper's state graph (Table 1, recomputed by value iteration):")
    print("| s \\ s' | " + " | ".join(states) + " |")
    print("|---" * (len(states) + 1) + "|")
    for i, s in enumerate(states):
        cells = [f"{v:.0f}" if v > 0 else "-" for v in q[i]]
        print(f"| {s} | " + " | ".join(cells) + " |")
    policy = active.paper_policy(q)
    print(
        "next best view (Table 2): "
        + ", ".join(f"{s} -> {t} ({a:+g} deg)" for s, (t, a) in policy.items())
    )

    threat = None if args.threat == "none" else kind
    bag = pipelines.LiveTwinBag(
        system, args.seed, threat, n_views, args.step, verbose=True, family=args.family
    )
    rng = np.random.default_rng(args.seed)
    if args.start is None:
        start = int(rng.integers(len(bag)))
    else:
        delta = (bag.positions_deg - args.start % 360.0 + 180.0) % 360.0 - 180.0
        start = int(np.argmin(np.abs(delta)))
    method = system.method(args.strategy, validate=not args.no_validate)
    print(
        f"inspecting bag {args.seed} ({threat or 'no threat'}"
        f"{', its family member' if args.family and threat else ''}) from position {start} "
        f"({bag.positions_deg[start]:g} deg): {method.label}, score threshold "
        f"{method.loop.threshold:g}, settings of {pathlib.Path(system.protocol).name}"
    )
    result = bag.inspect(start, method, rng)
    print(result.summary())
    truth = None
    if threat is not None:
        seen = {s.index for s in result.steps}
        truth = [bag.truth(i) if i in seen else None for i in range(len(bag))]
        if result.final_step is None:
            short = "the threat was missed"
            print(f"ground truth: {short}")
        else:
            step = result.steps[result.final_step]
            overlap = float(iou(result.final_box, truth[step.index]))
            verdict = "hit" if overlap > 0.3 else "false alarm"
            short = f"{verdict} at a_o > 0.3 (a_o = {overlap:.2f})"
            print(
                f"ground truth: a_o = {overlap:.2f} in step {result.final_step + 1} "
                f"({verdict} at a_o > 0.3); true pose state {bag.true_state(step.index)}"
            )
    else:
        short = "the bag holds no threat" + (" (false alarm)" if result.threat else "")
        print(f"ground truth: {short}")
    import matplotlib.pyplot as plt

    fig = inspection_views_figure(
        bag.image,
        result,
        bag.P,
        truth=truth,
        title=f"bag {args.seed}, {method.label}: "
        f"{'threat found' if result.threat else 'no threat found'} (stop: {result.stop}); "
        f"ground truth: {short}",
    )
    part = out.with_name(f".{out.name}.part.png")
    fig.savefig(part, dpi=110)
    plt.close(fig)
    part.replace(out)
    print(f"figure: {out}")
    return 0
