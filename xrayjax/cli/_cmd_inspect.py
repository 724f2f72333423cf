"""`xrayjax inspect`: the paper's protocol (sec. 4) on a recorded sequence with projections."""

import argparse
import sys

from ._args import SEED, finite_float, int_at_least
from ._checks import UsageError, output_folder

NAME = "inspect"
HELP = (
    "run the paper's protocol on a recorded rotation sequence with projection matrices (a "
    "GDXray-layout series with projections.npz: the twin's, or a calibrated rig's): one "
    "inspection from every view, Table 3/4-style Pr / Re / F1, a JSON of every inspection "
    "and a Fig. 11-style figure of one inspection"
)

# The paper's rows (Tables 3 and 4): label, strategy, geometric constraints G.
ROWS = (
    ("single view", "single", False),
    ("Q-active", "q", False),
    ("R-active", "random", False),
    ("single view + G", "single", True),
    ("Q-active + G", "q", True),
    ("R-active + G", "random", True),
)
OUTPUTS = ("inspect.json", "summary.md", "fig11.png")
"""The files written in --out."""
# The inspection drawn in fig11.png comes from the first of these rows that was run.
FIGURE_ROWS = (
    "Q-active + G",
    "R-active + G",
    "Q-active",
    "R-active",
    "single view + G",
    "single view",
)


def _start(text: str) -> int | str:
    if text == "all":
        return text
    try:
        return int_at_least(1)(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"expected an image number >= 1 or 'all', got {text!r}"
        ) from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from xrayjax.pipelines import PAPER_ALPHAS_DEG, PAPER_BETAS_DEG, PAPER_GAMMAS_DEG

    parser.add_argument(
        "sequence",
        metavar="SEQUENCE_DIR",
        help="series folder in GDXray layout: <SERIES>_nnnn.png, projections.npz (P of "
        "every image and the stage angles 'gammas', as `xrayjax simulate` writes, or "
        "'gammas_deg' as `xrayjax calibrate` writes) and, optionally, ground_truth.txt "
        "(one box per image)",
    )
    parser.add_argument("--model", required=True, help="AISM model file (`xrayjax train`)")
    parser.add_argument(
        "--threat",
        choices=("handgun", "razor_blade"),
        default="handgun",
        help="the target: its settings in the recipe and its pose references (eq. 1), "
        "which are twin renders of the procedural threat alone at the paper's poses, not "
        "of the sequence's own object (default handgun)",
    )
    parser.add_argument(
        "--recipe",
        default="twin-paper-protocol",
        help="recipe name or TOML file with, per threat, [<threat>.plain] (score_threshold, "
        "pose_max_distance, optionally nd_move: new or spread) and [<threat>.G] (the same "
        "and eps0, eps1, center) and optionally [<threat>.detect] (DetectConfig fields replacing the "
        "twin detector's settings); default twin-paper-protocol (written by "
        "paper_repro/paper_experiment.py --choose)",
    )
    parser.add_argument(
        "--strategy",
        choices=("q", "random", "single", "all"),
        default="all",
        help="next-view strategy: Q-active, R-active, single view, or all three (default)",
    )
    parser.add_argument(
        "--validate",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="with (--validate) or without (--no-validate) the geometric constraints G "
        "(eqs. 5, 6); default both, as the paper's tables (single view without G)",
    )
    parser.add_argument(
        "--start",
        type=_start,
        default="all",
        metavar="N|all",
        help="start the inspections at image N (the nnnn of the file name) or at every "
        "image (all, the default)",
    )
    parser.add_argument(
        "--out",
        default="xrayjax_inspect",
        metavar="DIR",
        help="output folder: inspect.json, summary.md, fig11.png, each replaced atomically "
        "once every inspection is done (default xrayjax_inspect)",
    )
    parser.add_argument(
        "--seed", type=SEED, default=0, help="seed of R-active and of the D moves (default 0)"
    )
    parser.add_argument(
        "--angle-unit",
        choices=("rad", "deg"),
        default="rad",
        help="unit of projections.npz's 'gammas' (default rad, as the twin writes)",
    )
    parser.add_argument(
        "--figure-start",
        type=int_at_least(1),
        default=None,
        metavar="N",
        help="fig11.png shows the inspection started at image N (default: the longest one "
        f"ending with a detection) of the first of {', '.join(FIGURE_ROWS)} that was run",
    )
    for name, default in (
        ("alphas", PAPER_ALPHAS_DEG),
        ("betas", PAPER_BETAS_DEG),
        ("gammas", PAPER_GAMMAS_DEG),
    ):
        parser.add_argument(
            f"--reference-{name}",
            type=finite_float,
            nargs="+",
            default=list(default),
            metavar="DEG",
            help=f"{name} of the reference poses in degrees (default the paper's: "
            f"{' '.join(f'{v:g}' for v in default)})"
            + (
                "; a reference's state is the group of the nearest of D1 120, DE1 150, "
                "GP 180, DE2 210, D2 240"
                if name == "gammas"
                else ""
            ),
        )


def _fail(message: str) -> int:
    print(f"xrayjax inspect: error: {message}", file=sys.stderr)
    return 2


def _rows(strategy: str, validate: bool | None) -> list[tuple[str, str, bool]]:
    strategies = ("single", "q", "random") if strategy == "all" else (strategy,)
    out = []
    for label, s, g in ROWS:
        if s not in strategies:
            continue
        if validate is None:
            # Both rows, as the paper's tables; one view leaves G nothing to check.
            if g and s == "single":
                continue
        elif g != validate:
            continue
        out.append((label, s, g))
    return out


_PLAIN = ("score_threshold", "pose_max_distance")
_G = ("score_threshold", "pose_max_distance", "eps0", "eps1", "center")


def _settings(recipe: dict, threat: str) -> dict:
    """The recipe's settings of `threat`; raises ValueError naming what is missing."""
    table = recipe.get(threat)
    if not isinstance(table, dict):
        raise ValueError(f"{recipe['path']} has no [{threat}] settings")
    out = {}
    for part, keys in (("plain", _PLAIN), ("G", _G)):
        sub = table.get(part)
        missing = [k for k in keys if not isinstance(sub, dict) or k not in sub]
        if missing:
            raise ValueError(f"{recipe['path']}: [{threat}.{part}] lacks {', '.join(missing)}")
        out[part] = {k: sub[k] for k in keys}
    detect = table.get("detect")
    if detect is not None and not isinstance(detect, dict):
        raise ValueError(f"{recipe['path']}: [{threat}.detect] must be a table")
    out["detect"] = detect
    return out


def _detect_config(threat: str, table: dict | None):
    import dataclasses

    from xrayjax import pipelines
    from xrayjax.detection import DetectConfig

    base = pipelines.twin_recipe(threat).detect
    fields = {f.name for f in dataclasses.fields(DetectConfig)}
    unknown = sorted(set(table or {}) - fields)
    if unknown:
        raise ValueError(f"[{threat}.detect] has unknown DetectConfig fields {unknown}")
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in (table or {}).items()}
    # The replay applies the score thresholds: detection keeps every candidate.
    return dataclasses.replace(base, **{**values, "threshold": 0.0})


def _rig_for(shape: tuple[int, int]):
    """The twin rig whose images have `shape` (its binning), else the default rig."""
    from xrayjax import sim

    for binning in range(1, 65):
        try:
            rig = sim.Rig(binning=binning)
        except ValueError:
            break
        if tuple(int(v) for v in rig.image_shape) == tuple(shape):
            return rig, True
    return sim.Rig(), False


def _config_dict(config) -> dict:
    import dataclasses

    return {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}


def _number(v):
    """A JSON value: NaN as null, infinities as strings."""
    import math

    v = float(v)
    if math.isnan(v):
        return None
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return v


def _jsonable(value):
    """Nested dicts, lists and tuples of numbers and strings as JSON values (`_number`)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, float):
        return _number(value)
    return value


def _array(a, digits: int = 3):
    import numpy as np

    a = np.asarray(a, float)
    if a.ndim == 0:
        v = _number(a)
        return round(v, digits) if isinstance(v, float) else v
    return [_array(x, digits) for x in a]


def _inspection_json(ins, numbers, overlap):
    steps = []
    for s in ins.steps:
        steps.append(
            {
                "image": int(numbers[s.index]),
                "position": s.index,
                "gamma_deg": round(s.gamma_deg, 6),
                "boxes": _array(s.boxes, 2),
                "scores": _array(s.scores, 4),
                "centers": _array(s.centers, 2),
                "states": list(s.states),
                "tracked": s.tracked,
                "state": s.state,
                "move": s.move,
                "action_deg": None if s.action_deg is None else round(s.action_deg, 6),
                "dropped": [bool(v) for v in s.dropped],
                "d0": _array(s.d0, 3),
                "d1": _array(s.d1, 3),
            }
        )
    final = ins.final_step
    return {
        "start": int(numbers[ins.steps[0].index]),
        "n_views": ins.n_views,
        "stop": ins.stop,
        "final_step": final,
        "final_image": None if final is None else int(numbers[ins.steps[final].index]),
        "final_box": None if final is None else _array(ins.final_box, 2),
        "final_score": None if final is None else round(ins.final_score, 4),
        "overlap": None if overlap is None or final is None else round(float(overlap), 4),
        "steps": steps,
    }


def _fmt(p: dict) -> str:
    return f"{p['pr']:.4f} / {p['re']:.4f} / {p['f1']:.4f}"


def _summary(series, source, results, rows_settings, info) -> str:
    import numpy as np

    n = len(series)
    where = "one from every view" if info["start"] == "all" else f"from image {info['start']}"
    lines = [
        f"# xrayjax inspect: {series.name}, {info['threat']}",
        "",
        f"The paper's protocol (sec. 4) on series {series.name}: {n} views at stage angles "
        f"{series.positions_deg.min():g} to {series.positions_deg.max():g} degrees, "
        f"{info['n_starts']} inspection(s) per method ({where}), seed {info['seed']}. "
        "Each inspection is the loop of Fig. 2 (stop at a good pose, at most C_max = 4 "
        "moves after a detection not in GP and D_max = 3 moves without one, never to a "
        "position seen), the next best view from Table 1 (Table 2), "
        "R-active drawing Table 2's rotations; detections computed once per view and "
        "replayed.",
        "",
        f"Model {info['model']}; settings from {info['recipe']}. Pose references (eq. 1): "
        f"{info['n_references']} twin renders of the procedural {info['threat']} alone at "
        f"the poses alpha {info['alphas']}, beta {info['betas']}, gamma {info['gammas']} "
        f"degrees ({info['n_skipped']} left out: no keypoint), on the twin rig "
        f"{info['rig']}; they are the twin's threat, not this sequence's own object.",
        "",
    ]
    if source.truth is not None:
        lines += [
            "Each inspection's final detection is scored against its view's ground truth "
            "(ground_truth.txt) by a_o (eq. 7): a true positive when a_o > theta, else a "
            "false positive; an inspection ending with no detection is a miss. Pr, Re, F1 "
            "as eq. 8 (N_p: the inspections).",
            "",
            "| method | a_o > 0.3 (Pr / Re / F1) | a_o > 0.4 | a_o > 0.5 | "
            "TP (0.3 / 0.4 / 0.5) | detections | inspections | mean views |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for label, r in results.items():
            prf = r["prf"]
            tps = " / ".join(str(p["tp"]) for p in prf)
            det = prf[0]["tp"] + prf[0]["fp"]
            lines.append(
                f"| {label} | {_fmt(prf[0])} | {_fmt(prf[1])} | {_fmt(prf[2])} | {tps} | "
                f"{det} | {prf[0]['n_p']} | {r['mean_views']:.2f} |"
            )
    else:
        lines += [
            "No ground_truth.txt: the detections per inspection (for a bag without a threat, "
            "its false alarms per inspection).",
            "",
            "| method | inspections | ending with a detection | detections per inspection "
            "| mean views |",
            "|---|---|---|---|---|",
        ]
        for label, r in results.items():
            o = r["outcomes"]
            k = int(np.sum(o.valid))
            d = int(np.sum(o.valid & o.detected))
            lines.append(
                f"| {label} | {k} | {d} | {d / k if k else float('nan'):.3f} | "
                f"{r['mean_views']:.2f} |"
            )
    lines += ["", "Settings and how the inspections ended:", ""]
    for label, r in results.items():
        m = rows_settings[label]
        stops = ", ".join(f"{k} {v}" for k, v in sorted(r["stops"].items()))
        g = (
            f", d0 < {m.loop.eps0:g} px, d1 < {m.loop.eps1:g} px, centre of mass {m.center}"
            if m.loop.validate
            else ""
        )
        lines.append(
            f"- {label}: score threshold {m.loop.threshold:g}, pose distance cut "
            f"{m.max_distance:g}{g}; stops: {stops}."
        )
    lines.append("")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    import json
    import pathlib
    import time

    import numpy as np

    from xrayjax import pipelines
    from xrayjax.data import SERIES_INCOMPLETE
    from xrayjax.detection import load

    folder = pathlib.Path(args.sequence)
    if not folder.is_dir():
        return _fail(f"SEQUENCE_DIR {str(folder)!r} is not a folder")
    if (folder / SERIES_INCOMPLETE).exists():
        return _fail(
            f"SEQUENCE_DIR {str(folder)!r} is an incomplete series ({SERIES_INCOMPLETE}: "
            "its writer was interrupted or failed); write it again (`xrayjax simulate ... "
            "--overwrite`)"
        )
    if not (folder / "projections.npz").is_file():
        return _fail(
            f"SEQUENCE_DIR {str(folder)!r} has no projections.npz (the projection matrix P "
            "and stage angle of every image; `xrayjax simulate` writes one, and "
            "`xrayjax calibrate` one for a rig)"
        )
    try:
        series = pipelines.read_series(folder, args.angle_unit)
    except (FileNotFoundError, ValueError) as error:
        return _fail(f"SEQUENCE_DIR: {str(error).removeprefix('folder: ')}")
    numbers = [int(k) for k in series.image_numbers]
    span = f"{min(numbers)}-{max(numbers)}"
    if args.start != "all" and args.start not in numbers:
        return _fail(
            f"--start: expected the image number of one of the views ({span}) or all, "
            f"got {args.start}"
        )
    if args.figure_start is not None and args.start not in ("all", args.figure_start):
        return _fail(
            f"--figure-start: expected an image an inspection starts from ({args.start}, "
            f"as --start), got {args.figure_start}"
        )
    if args.figure_start is not None and args.figure_start not in numbers:
        return _fail(
            f"--figure-start: expected the image number of one of the views ({span}), "
            f"got {args.figure_start}"
        )
    model_path = pathlib.Path(args.model)
    if not model_path.is_file():
        return _fail(f"--model {str(model_path)!r} does not exist")
    try:
        recipe = pipelines.load_recipe(args.recipe)
        settings = _settings(recipe, args.threat)
        detect_config = _detect_config(args.threat, settings["detect"])
        methods = {
            label: pipelines.method_from_settings(label, s, g, settings)
            for label, s, g in _rows(args.strategy, args.validate)
        }
    except (FileNotFoundError, ValueError, TypeError) as error:
        message = str(error).removeprefix("recipe: ")
        if message.startswith("no recipe named"):
            message += (
                " (paper_repro/paper_experiment.py --choose writes twin-paper-protocol; "
                "or pass a TOML file)"
            )
        return _fail(f"--recipe: {message}")
    try:
        model = load(model_path)
    except Exception as error:  # any unreadable file: say which argument it was
        return _fail(f"--model {str(model_path)!r} could not be read as a model ({error})")
    try:
        poses = pipelines.paper_poses(
            args.reference_alphas, args.reference_betas, args.reference_gammas
        )
    except ValueError as error:
        return _fail(f"--reference-{str(error)}")
    try:
        out = output_folder(args.out, "--out", files=OUTPUTS, inputs=(*series.paths, model_path))
    except UsageError as error:
        return _fail(str(error))
    first = series.image(0)
    rig, matched = _rig_for(first.shape[:2])
    rig_text = (
        f"binning {rig.binning} ({first.shape[1]} x {first.shape[0]} px, as the sequence)"
        if matched
        else f"binning {rig.binning} (the default; no twin binning gives "
        f"{first.shape[1]} x {first.shape[0]} px)"
    )
    print(
        f"rendering {len(poses)} pose references of the procedural {args.threat} on the "
        f"twin (eq. 1), rig {rig_text}",
        file=sys.stderr,
        flush=True,
    )
    t0 = time.perf_counter()
    references = pipelines.paper_reference_poses(
        args.threat,
        rig,
        model,
        float("inf"),
        args.reference_alphas,
        args.reference_betas,
        args.reference_gammas,
    )
    skipped = pipelines.paper_poses_skipped(
        references, args.reference_alphas, args.reference_betas, args.reference_gammas
    )
    reference_s = time.perf_counter() - t0
    source = pipelines.record_series(series, model, references, detect_config)

    policy = pipelines.paper_policy()
    index_of = {k: i for i, k in enumerate(numbers)}
    starts = [list(range(len(series)))] if args.start == "all" else [[index_of[args.start]]]
    results = {}
    for label, m in methods.items():
        replayed = pipelines.replay([source], m, policy, starts=starts, seed=args.seed)
        o = pipelines.outcomes([source], replayed)
        views = o.views[o.valid]
        stops: dict[str, int] = {}
        for ins in replayed.inspections[0]:
            stops[ins.stop] = stops.get(ins.stop, 0) + 1
        results[label] = {
            "replay": replayed,
            "outcomes": o,
            "prf": [pipelines.prf(o, t) for t in pipelines.THETAS],
            "mean_views": float(views.mean()) if views.size else 0.0,
            "stops": stops,
        }

    info = {
        "threat": args.threat,
        "model": str(model_path),
        "recipe": recipe["path"],
        "seed": args.seed,
        "start": args.start,
        "n_starts": len(starts[0]),
        "n_references": len(references),
        "n_skipped": len(skipped),
        "alphas": " ".join(f"{v:g}" for v in args.reference_alphas),
        "betas": " ".join(f"{v:g}" for v in args.reference_betas),
        "gammas": " ".join(f"{v:g}" for v in args.reference_gammas),
        "rig": rig_text,
    }
    summary = _summary(series, source, results, methods, info)
    report = {
        "series": series.name,
        "sequence": str(folder),
        "n_views": len(series),
        "image_numbers": numbers,
        "positions_deg": _array(series.positions_deg, 6),
        "ground_truth": None if series.truth is None else _array(series.truth, 2),
        "threat": args.threat,
        "model": str(model_path),
        "recipe": recipe["path"],
        "settings": _jsonable({k: v for k, v in settings.items() if k != "detect"}),
        "detect": _jsonable(_config_dict(detect_config)),
        "references": {
            "kind": "twin renders of the procedural threat alone (eq. 1)",
            "poses": len(references),
            "skipped_deg": [list(p) for p in skipped],
            "rig_binning": rig.binning,
            "seconds": round(reference_s, 2),
        },
        "seed": args.seed,
        "policy": policy,
        "seconds_per_view": round(source.seconds_per_view, 4),
        "views": [
            {
                "image": numbers[i],
                "gamma_deg": round(float(series.positions_deg[i]), 6),
                "boxes": _array(v.boxes, 2),
                "scores": _array(v.scores, 4),
                "states": list(v.states),
                "pose_distances": _array(v.distances, 4),
            }
            for i, v in enumerate(source.views)
        ],
        "methods": [],
    }
    for label, r in results.items():
        m = methods[label]
        o = r["outcomes"]
        row = {
            "label": label,
            "strategy": m.loop.strategy,
            "validate": m.loop.validate,
            "score_threshold": _number(m.loop.threshold),
            "pose_max_distance": _number(m.max_distance),
            "eps0": _number(m.loop.eps0),
            "eps1": _number(m.loop.eps1),
            "center": m.center,
            "prf": None
            if source.truth is None
            else [
                {"theta": t, **{k: p[k] for k in ("tp", "fp", "n_p", "pr", "re", "f1")}}
                for t, p in zip(pipelines.THETAS, r["prf"], strict=True)
            ],
            "detections_per_inspection": float(np.sum(o.valid & o.detected))
            / max(1, int(np.sum(o.valid))),
            "mean_views": r["mean_views"],
            "stops": r["stops"],
            "inspections": [
                _inspection_json(
                    ins, numbers, o.overlap[0, j] if source.truth is not None else None
                )
                for j, ins in enumerate(r["replay"].inspections[0])
            ],
        }
        report["methods"].append(row)
    import io

    import matplotlib.pyplot as plt

    from xrayjax.data import write_bytes, write_text
    from xrayjax.plot import inspection_views_figure

    label = next((lab for lab in FIGURE_ROWS if lab in results), next(iter(results)))
    chosen = results[label]["replay"].inspections[0]
    if args.figure_start is not None:
        ins = next(i for i in chosen if numbers[i.steps[0].index] == args.figure_start)
    else:
        # The first of the longest inspections that found the threat (else of all).
        ins = max(chosen, key=lambda i: (i.final_step is not None, i.n_views))
    verdict = "threat found" if ins.final_step is not None else "no threat found"
    fig = inspection_views_figure(
        series.image,
        ins,
        series.P,
        truth=series.truth,
        names=numbers,
        title=f"{series.name}, {label}, start at image {numbers[ins.steps[0].index]}: "
        f"{verdict} (stop: {ins.stop})",
    )
    figure = io.BytesIO()
    fig.savefig(figure, format="png", dpi=110)
    plt.close(fig)
    # Every output is made before the first is written; each is replaced atomically.
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / "inspect.json", json.dumps(report, indent=1, allow_nan=False))
    write_text(out / "summary.md", summary)
    write_bytes(out / "fig11.png", figure.getvalue())
    print(summary)
    print(f"wrote {out / 'inspect.json'}, {out / 'summary.md'}, {out / 'fig11.png'}")
    return 0
