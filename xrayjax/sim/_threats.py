"""Threat objects of the twin: procedural handgun and razor blade, and slabs from real crops."""

import os
import pathlib

import numpy as np

from ._materials import material_mu
from ._objects import Slabs, slab
from ._rig import Rig, invert_tone
from ._textures import handgun_texture, razor_blade_texture

THREATS = ("handgun", "razor_blade")
"""Threat kinds the twin knows."""

GDXRAY_CROP_MM_PER_PIXEL = 0.135
"""Object-plane size of a pixel of the GDXray training crops (full-resolution panel, mm):
the size `gdxray_threat` gives a crop's threat."""
_CROP_SERIES = {"handgun": ("B0049", "B0079"), "razor_blade": ("B0051", "B0081")}
_TEXEL_MM = {"handgun": 0.5, "razor_blade": 0.15}
_THICKNESS_MM = {"handgun": 28.0, "razor_blade": 0.4}
# Texture shapes of the procedural threats; real crops are resampled to them.
_TEXTURE_SHAPE = {"handgun": (276, 392), "razor_blade": (147, 287)}


def _relief(fill: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A fill map of one material as solid material of varying thickness: (texture, relief).

    The relief is the fill relative to its maximum, the texture that maximum on the support,
    so that a face-on view keeps `texture * relief = fill`.
    """
    top = float(fill.max())
    if top <= 0:
        return fill, np.zeros_like(fill)
    return np.where(fill > 0, top, 0.0), fill / top


def _check_kind(kind):
    if kind not in THREATS:
        raise ValueError(f"threat: expected one of {THREATS}, got {kind!r}")


def procedural_threat(
    kind: str,
    center=(0.0, 0.0, 0.0),
    angles=(-np.pi / 2, 0.0, 0.0),
    samples: int = 8,
    relief: bool = False,
) -> Slabs:
    """A procedural threat slab (steel) that needs no data.

    **Arguments:**

    - `kind`: "handgun" (28 mm plate, 196 x 138 mm) or "razor_blade" (0.6 mm effective
      thickness, see `razor_blade_texture`; 43 x 22 mm).
    - `center`, `angles`: pose (the default angles show it upright and face-on at gamma = 0).
    - `samples`: texture samples along each chord.
    - `relief`: for the handgun, solid steel of varying thickness (slide, barrel, frame,
      trigger guard, grip and magazine each of their own thickness, up to 28 mm: a height
      field about the mid-plane, `Slabs.relief`) instead of a 28 mm plate of varying fill;
      face-on views are the same, oblique ones show the thickness profile.

    **Returns:** a `Slabs` of one member.
    """
    _check_kind(kind)
    if kind == "handgun":
        tex, half, thickness = handgun_texture(_TEXEL_MM[kind])
        if relief:
            tex, height = _relief(tex)
            return slab(
                center, half, thickness, tex, "steel", angles=angles, samples=samples, relief=height
            )
        return slab(center, half, thickness, tex, "steel", angles=angles, samples=samples)
    tex, half, thickness = razor_blade_texture(_TEXEL_MM[kind])
    return slab(center, half, thickness, tex, "steel", angles=angles, samples=samples)


def attenuation_from_crop(
    image: np.ndarray, background: float | None = None, threshold: float = 0.08
) -> np.ndarray:
    """Display-unit attenuation `-log(I / I_background)` of an 8-bit crop, segmented.

    The background level defaults to the median of the crop's border; pixels less than
    `threshold` darker than it (in attenuation) are set to zero, as are connected regions
    smaller than 2% of the largest one.

    **Returns:** attenuation map (float, >= 0), same shape as `image`.
    """
    import cv2

    gray = np.asarray(image, dtype=float)
    if gray.ndim != 2:
        raise ValueError(f"image: expected a 2D gray image, got shape {gray.shape}")
    if background is None:
        border = np.concatenate([gray[0], gray[-1], gray[:, 0], gray[:, -1]])
        background = float(np.median(border))
    atten = -np.log(np.clip(gray, 1.0, background) / background)
    mask = (atten > threshold).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return np.zeros_like(atten)
    areas = stats[1:, cv2.CC_STAT_AREA]
    keep = np.zeros(n, bool)
    keep[1:] = areas >= 0.02 * areas.max()
    return np.where(keep[labels], atten, 0.0)


def _segment_cluttered(gray: np.ndarray) -> np.ndarray:
    """Attenuation of the darkest large object of a crop taken inside a bag (B0079, B0081)."""
    import cv2

    dark = (gray < np.percentile(gray, 12)).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(dark, connectivity=8)
    if n <= 1:
        return np.zeros_like(gray, dtype=float)
    biggest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    mask = (labels == biggest).astype(np.uint8)
    ring = cv2.dilate(mask, np.ones((15, 15), np.uint8)) - mask
    background = float(np.median(gray[ring > 0])) if ring.any() else 255.0
    atten = -np.log(np.clip(gray, 1.0, background) / background)
    return atten * mask


def gdxray_crop_paths(root: str | os.PathLike, kind: str) -> list[pathlib.Path]:
    """The training crops of `kind` in a GDXray root (B0049/B0079 or B0051/B0081)."""
    from xrayjax.data import IMAGE_SUFFIXES

    _check_kind(kind)
    root = pathlib.Path(root)
    paths = []
    for series in _CROP_SERIES[kind]:
        folder = root / "Baggages" / series
        paths += sorted(p for p in folder.glob(f"{series}_*") if p.suffix.lower() in IMAGE_SUFFIXES)
    return paths


def gdxray_threat(
    path: str | os.PathLike,
    kind: str,
    rig: Rig | None = None,
    center=(0.0, 0.0, 0.0),
    angles=(-np.pi / 2, 0.0, 0.0),
    samples: int = 8,
    relief: bool = False,
) -> Slabs:
    """A threat slab whose attenuation comes from a real GDXray training crop.

    The crop (read at run time, never stored) is converted to display-unit attenuation
    `A = -log(I / I_background)`, segmented, resampled to the threat's texel size, and turned
    into a steel fill `tone^-1(A / rig.gain) / (mu_steel * thickness)` (`tone` the rig's
    display curve), so that a face-on view rendered with `rig` reproduces the crop's
    attenuation. With `relief`, a handgun's fill becomes a relief (solid steel whose local
    thickness is proportional to the fill, see `procedural_threat`).

    **Arguments:**

    - `path`: the crop's file; `kind`: "handgun" or "razor_blade".
    - `rig`: the rig the fill is calibrated to (default `Rig()`).
    - `center`, `angles`, `samples`, `relief`: as for `procedural_threat`.

    **Returns:** a `Slabs` of one member.
    """
    import cv2

    from xrayjax.data import read_image  # the one decoder (complete images only)

    _check_kind(kind)
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"path: GDXray crop not found: {path}")
    try:
        gray = read_image(path)
    except ValueError as error:
        raise ValueError(f"path: {error}") from None
    series = path.name.split("_")[0]
    if series in ("B0049", "B0051"):
        atten = attenuation_from_crop(gray)
    else:
        atten = _segment_cluttered(gray.astype(float))
    ys, xs = np.nonzero(atten > 0)
    if ys.size == 0:
        raise ValueError(f"path: no object found in the crop {path}")
    atten = atten[max(ys.min() - 2, 0) : ys.max() + 3, max(xs.min() - 2, 0) : xs.max() + 3]
    # Physical size from the crop's pixel size; texels resampled to the kind's fixed texture
    # shape (non-square texels), so that every crop of a kind shares one compiled renderer.
    size_mm = np.array([atten.shape[1], atten.shape[0]], float) * GDXRAY_CROP_MM_PER_PIXEL
    rows, cols = _TEXTURE_SHAPE[kind]
    atten = cv2.resize(atten.astype(np.float32), (cols, rows), interpolation=cv2.INTER_AREA)
    rig = Rig() if rig is None else rig
    thickness = _THICKNESS_MM[kind]
    mu = material_mu("steel", float(rig.energy_kev))
    # display units of the crop -> line integral of the rig: -log((g - black)/(white - black))
    # = gain * tone(L), with the crop's own background as white
    shown = np.clip(atten.astype(float), 0.0, None) / float(rig.gain)
    fill = np.maximum(invert_tone(shown, rig), 0.0) / (mu * thickness)
    half = size_mm / 2
    if kind == "handgun" and relief:  # thickness from the attenuation (one material)
        fill, height = _relief(fill)
        return slab(
            center, half, thickness, fill, "steel", angles=angles, samples=samples, relief=height
        )
    return slab(center, half, thickness, fill, "steel", angles=angles, samples=samples)
