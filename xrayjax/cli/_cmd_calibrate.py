"""`xrayjax calibrate`: projection matrices of a rotation sequence from marker images."""

import argparse
import dataclasses

from ._args import float_at_least
from ._checks import UsageError, image_argument, input_file, output_folder

NAME = "calibrate"
HELP = (
    "calibrate the P_i of a rotation sequence from images of a marker target: detection, "
    "matching, per-view DLT + Levenberg-Marquardt, joint stage-rig fit; writes P_i and a report"
)

OUTPUTS = ("projections.npz", "projections.json", "report.md", "residuals.png")
"""The files of a successful calibration in --out."""
FAILED_PREFIX = "failed_"
"""A failed calibration writes its diagnosis (report, residuals figure, JSON with every
number) under this prefix and leaves a good calibration's files as they are."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        f"{HELP}. A successful calibration replaces the {', '.join(OUTPUTS)} in --out (each "
        "written atomically); a failed one (a view or the rig fit above --max-rms) leaves "
        f"them as they are and writes its diagnosis as {FAILED_PREFIX}report.md, "
        f"{FAILED_PREFIX}residuals.png and {FAILED_PREFIX}projections.json. Every output "
        "records the success, the RMS errors and the settings."
    )
    parser.add_argument(
        "images", nargs="+", help="marker images (PNG/TIFF/... or .npy), one per view"
    )
    parser.add_argument(
        "--target", required=True, help="calibration object JSON (calib_data/<target>.json)"
    )
    parser.add_argument(
        "--gammas",
        required=True,
        help="stage angles in degrees: a comma-separated list (one per image) or start:step",
    )
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument(
        "--nominal",
        default=None,
        help="JSON with a nominal stage rig (f, u0, v0, rotation, translation[, axis_angles, "
        "axis_offset]) used to match markers; default: the target's 'nominal_rig' entry, else "
        "the digital twin's default rig",
    )
    parser.add_argument(
        "--polarity",
        choices=("dark", "bright"),
        default=None,
        help="marker polarity (default: the target's, else dark)",
    )
    parser.add_argument(
        "--max-distance",
        type=float_at_least(0.0, strict=True),
        default=25.0,
        help="matching gate in pixels (default 25)",
    )
    parser.add_argument(
        "--loss",
        choices=("l2", "huber", "cauchy"),
        default="huber",
        help="per-view refinement loss (default huber)",
    )
    parser.add_argument(
        "--min-area",
        type=float_at_least(0.0, strict=True),
        default=None,
        help="smallest marker area in pixels (default: from the target's ball_radius_mm and the "
        "nominal rig, else 4)",
    )
    parser.add_argument(
        "--max-area",
        type=float_at_least(0.0, strict=True),
        default=None,
        help="largest marker area in pixels (default: from the target's ball_radius_mm and the "
        "nominal rig, else 2000)",
    )
    parser.add_argument(
        "--loss-scale",
        type=float_at_least(0.0, strict=True),
        default=0.5,
        help="robust loss scale in pixels; matches beyond 3x it are left out of the joint fit",
    )
    parser.add_argument(
        "--intrinsics",
        choices=("square", "general"),
        default="square",
        help="square pixels without skew (default), or a general upper-triangular K "
        "(fx, fy, skew, u0, v0: a tilted detector)",
    )
    parser.add_argument(
        "--max-rms",
        type=float_at_least(0.0, strict=True),
        default=1.0,
        help="a view or rig fit above this RMS (pixels) fails",
    )


def _gammas(text: str, n: int):
    """The stage angles of `--gammas` in radians: `n` finite values."""
    import math

    import numpy as np

    def number(v: str) -> float:
        try:
            value = float(v)
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise UsageError(
                "--gammas",
                "expected finite angles in degrees, a comma-separated list or start:step, "
                f"got {text!r}",
            )
        return value

    if ":" in text:
        parts = text.split(":")
        if len(parts) != 2:
            raise UsageError("--gammas", f"expected start:step (two numbers), got {text!r}")
        start, step = (number(v) for v in parts)
        if n > 1 and step % 360.0 == 0.0:
            raise UsageError("--gammas", f"expected a step that moves the stage, got {text!r}")
        values = start + step * np.arange(n)
    else:
        values = np.array([number(v) for v in text.split(",") if v.strip()])
    if len(values) != n:
        raise UsageError("--gammas", f"expected {n} angles (one per image), got {len(values)}")
    return np.deg2rad(values)


def _read_view(path: str):
    """A marker image: `.npy` (a finite 2-D array) or an image file (`read_image`, 16-bit
    kept)."""
    import numpy as np

    if path.lower().endswith(".npy"):
        file = input_file(path, "images")
        try:
            image = np.load(file, allow_pickle=False)
        except (OSError, ValueError) as error:
            raise UsageError("images", f"{path}: not a readable .npy array ({error})") from None
        if image.ndim != 2 or image.size == 0 or not np.issubdtype(image.dtype, np.number):
            raise UsageError(
                "images", f"{path}: expected a 2-D numeric image, got {image.dtype} {image.shape}"
            )
        if not np.all(np.isfinite(image)):
            raise UsageError("images", f"{path}: the image holds non-finite values")
        return image
    return image_argument(path, "images", keep_16bit=True)


def _nominal_rig(args, definition):
    import json
    import math

    from xrayjax.calibration import StageRig

    spec, flag = None, "--target"
    if args.nominal is not None:
        flag = "--nominal"
        path = input_file(args.nominal, "--nominal")
        try:
            spec = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as error:
            raise UsageError("--nominal", f"{path} is not valid JSON ({error})") from None
        spec = spec.get("rig", spec) if isinstance(spec, dict) else spec
        if not isinstance(spec, dict):
            raise UsageError("--nominal", f"{path}: expected a JSON object of rig parameters")
    elif isinstance(definition.get("nominal_rig"), dict):
        spec = definition["nominal_rig"]
    if spec is not None:
        keys = [f.name for f in dataclasses.fields(StageRig)]
        try:
            return StageRig(**{k: spec[k] for k in keys if k in spec}), "given"
        except (TypeError, ValueError) as error:
            raise UsageError(flag, f"the nominal rig is not usable ({error})") from None

    from xrayjax.sim import Rig

    twin = Rig()
    K = twin.intrinsics()
    _, t = twin.pose(0.0)
    # the twin's R0 = V is a quarter turn about the x axis
    rig = StageRig(
        f=K[0, 0], u0=K[0, 2], v0=K[1, 2], rotation=[math.pi / 2, 0.0, 0.0], translation=t
    )
    return rig, "the digital twin's default rig"


def _settings(args) -> dict:
    """The settings of the run, as recorded in every output."""
    names = (
        "target",
        "gammas",
        "nominal",
        "polarity",
        "max_distance",
        "loss",
        "min_area",
        "max_area",
        "loss_scale",
        "intrinsics",
        "max_rms",
    )
    return {name: getattr(args, name) for name in names}


def check_arguments(args: argparse.Namespace):
    """Every argument checked before any work: `(X, definition, images, gammas, rig0,
    source, out)`."""
    from xrayjax.calibration import load_target

    target = input_file(args.target, "--target")
    try:
        X, definition = load_target(target)
    except ValueError as error:
        raise UsageError("--target", str(error).removeprefix("target: ")) from None
    if args.min_area is not None and args.max_area is not None and args.min_area >= args.max_area:
        raise UsageError(
            "--max-area",
            f"expected more than --min-area {args.min_area:g}, got {args.max_area:g}",
        )
    inputs = [*args.images, target] + ([args.nominal] if args.nominal else [])
    names = OUTPUTS + tuple(FAILED_PREFIX + name for name in OUTPUTS[1:])
    out = output_folder(args.out, "--out", files=names, inputs=inputs)
    for path in args.images:
        input_file(path, "images")
    rig0, source = _nominal_rig(args, definition)
    gammas = _gammas(args.gammas, len(args.images))
    images = [_read_view(p) for p in args.images]
    return X, definition, images, gammas, rig0, source, out


def _residuals_png(images, rig_fit, view_rms, per_view_rms) -> bytes:
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    residuals = np.asarray(rig_fit.residuals)
    view = np.asarray(rig_fit.view)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    ax1.bar(np.arange(len(images)), view_rms, label="joint rig")
    ax1.plot(np.arange(len(images)), per_view_rms, "k.", label="per-view fit")
    ax1.set_xlabel("view")
    ax1.set_ylabel("RMS reprojection error (px)")
    ax1.legend()
    sc = ax2.scatter(residuals[:, 0], residuals[:, 1], c=view, s=6, cmap="viridis")
    ax2.set_xlabel("residual x (px)")
    ax2.set_ylabel("residual y (px)")
    ax2.set_aspect("equal")
    fig.colorbar(sc, ax=ax2, label="view")
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    plt.close(fig)
    return buffer.getvalue()


def run(args: argparse.Namespace) -> int:
    import io
    import json

    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    from xrayjax.calibration import MarkerDetection, calibrate_rig
    from xrayjax.data import write_bytes

    X, definition, images, gammas, rig0, source, out = check_arguments(args)
    print(f"target {args.target}: {len(X)} markers; {len(images)} views; nominal rig: {source}")
    radius_mm = definition.get("ball_radius_mm", definition.get("marker_radius_mm"))
    detection = MarkerDetection(
        polarity=args.polarity or definition.get("polarity", "dark"),
        min_area=args.min_area,
        max_area=args.max_area,
        marker_radius=None if radius_mm is None else float(radius_mm),
        max_distance=args.max_distance,
        loss=args.loss,
        loss_scale=args.loss_scale,
        max_rms=args.max_rms,
    )
    settings = _settings(args)
    try:
        rig_fit = calibrate_rig(
            images,
            gammas,
            X,
            rig0=rig0,
            intrinsics=args.intrinsics,
            detection=detection,
            max_rms=args.max_rms,
        )
    except ValueError as error:
        # No fit to report (too few markers matched, ...): nothing is written.
        print(f"calibration failed: {error}; nothing was written to {out}")
        return 1
    per_view = [np.asarray(fit.P) for fit in rig_fit.view_fits]
    per_view_rms = [float(fit.inlier_rms) for fit in rig_fit.view_fits]
    ok = bool(rig_fit.success) and all(bool(fit.success) for fit in rig_fit.view_fits)
    matched = np.bincount(np.asarray(rig_fit.view), minlength=len(images))
    P = np.asarray(rig_fit.projections)
    names = [f.name for f in dataclasses.fields(rig_fit.rig)]
    rig = {k: np.asarray(getattr(rig_fit.rig, k)).tolist() for k in names}
    rig_std = {k: np.asarray(getattr(rig_fit.rig_std, k)).tolist() for k in names}
    view_rms = np.asarray(rig_fit.view_rms)
    report = {
        "success": bool(ok),
        "rig_rms_px": float(rig_fit.rms),
        "max_rms_px": args.max_rms,
        "settings": settings,
        "images": list(args.images),
        "target": args.target,
        "gammas_deg": np.rad2deg(gammas).tolist(),
        "P": P.tolist(),
        "P_views": np.stack(per_view).tolist(),
        "rig": rig,
        "rig_std": rig_std,
        "angle_offsets_deg": np.rad2deg(np.asarray(rig_fit.angle_offsets)).tolist(),
        "markers_matched": [int(n) for n in matched],
        "view_rms_px": view_rms.tolist(),
        "per_view_fit_rms_px": per_view_rms,
        "view_success": [bool(fit.success) for fit in rig_fit.view_fits],
    }
    verdict = "success" if ok else f"FAILED (an RMS above --max-rms {args.max_rms:g} px)"
    lines = [
        f"# Calibration report\n\ntarget {args.target}, {len(X)} markers, {len(images)} views",
        f"joint stage-rig fit: RMS {float(rig_fit.rms):.3f} px, success {bool(rig_fit.success)}",
        f"f = {rig['f']:.2f} +- {rig_std['f']:.2f} px, u0 = {rig['u0']:.2f} +- {rig_std['u0']:.2f}, "
        f"v0 = {rig['v0']:.2f} +- {rig_std['v0']:.2f}, aspect = {rig['aspect']:.5f} +- "
        f"{rig_std['aspect']:.5f}, skew = {rig['skew']:.2f} +- {rig_std['skew']:.2f} px "
        f"({args.intrinsics} intrinsics)",
        f"calibration: {verdict}",
        "",
        "| view | gamma (deg) | markers | rig RMS (px) | per-view fit RMS (px) | success |",
        "|---|---|---|---|---|---|",
    ]
    for i in range(len(images)):
        lines.append(
            f"| {i} | {np.rad2deg(gammas[i]):.2f} | {matched[i]} | {view_rms[i]:.3f} | "
            f"{per_view_rms[i]:.3f} | {bool(rig_fit.view_fits[i].success)} |"
        )
    lines += ["", "settings: " + json.dumps(settings)]
    files = {
        "projections.json": json.dumps(report, indent=1).encode(),
        "report.md": ("\n".join(lines) + "\n").encode(),
        "residuals.png": _residuals_png(images, rig_fit, view_rms, per_view_rms),
    }
    if ok:
        buffer = io.BytesIO()
        np.savez(
            buffer,
            P=P,
            P_views=np.stack(per_view),
            gammas_deg=np.rad2deg(gammas),
            angle_offsets_deg=np.rad2deg(np.asarray(rig_fit.angle_offsets)),
            success=np.asarray(True),
            rig_rms_px=np.asarray(float(rig_fit.rms)),
            view_rms_px=view_rms,
            settings=np.asarray(json.dumps(settings)),
        )
        files = {"projections.npz": buffer.getvalue(), **files}
    else:
        files = {FAILED_PREFIX + name: data for name, data in files.items()}
    # Everything is computed before the first file is written; each file is atomic.
    out.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        write_bytes(out / name, data)
    if ok:
        for name in OUTPUTS[1:]:  # a diagnosis of an earlier failure no longer applies
            (out / (FAILED_PREFIX + name)).unlink(missing_ok=True)
    print("\n".join(lines[1:4]))
    if ok:
        print(f"wrote {out / 'projections.npz'}, projections.json, report.md, residuals.png")
    else:
        kept = "left as they were" if (out / "projections.npz").exists() else "not written"
        print(
            f"calibration failed: wrote its diagnosis to {out / (FAILED_PREFIX + 'report.md')}, "
            f"{FAILED_PREFIX}projections.json and {FAILED_PREFIX}residuals.png; "
            f"{', '.join(OUTPUTS)}: {kept}"
        )
    return 0 if ok else 1
