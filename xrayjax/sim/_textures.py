"""Procedural textures (NumPy): threat silhouettes and clutter, drawn anti-aliased."""

import cv2
import numpy as np

_SUPERSAMPLE = 4


def _canvas(width_mm: float, height_mm: float, mm_per_texel: float):
    cols = max(2, int(round(width_mm / mm_per_texel)))
    rows = max(2, int(round(height_mm / mm_per_texel)))
    return np.zeros((rows * _SUPERSAMPLE, cols * _SUPERSAMPLE), np.float32), (rows, cols)


def _pts(points_mm, mm_per_texel):
    scale = _SUPERSAMPLE / mm_per_texel
    return [np.round(np.asarray(points_mm, float) * scale).astype(np.int32)]


def _fill(canvas, points_mm, value, mm_per_texel, mode="set"):
    mask = np.zeros_like(canvas, dtype=np.uint8)
    cv2.fillPoly(mask, _pts(points_mm, mm_per_texel), 1)
    _apply(canvas, mask, value, mode)


def _circle(canvas, center_mm, radius_mm, value, mm_per_texel, mode="set", thickness=-1):
    mask = np.zeros_like(canvas, dtype=np.uint8)
    scale = _SUPERSAMPLE / mm_per_texel
    c = tuple(int(round(v * scale)) for v in center_mm)
    t = -1 if thickness < 0 else max(1, int(round(thickness * scale)))
    cv2.circle(mask, c, max(1, int(round(radius_mm * scale))), 1, t)
    _apply(canvas, mask, value, mode)


def _polyline(canvas, points_mm, width_mm, value, mm_per_texel, mode="set"):
    mask = np.zeros_like(canvas, dtype=np.uint8)
    scale = _SUPERSAMPLE / mm_per_texel
    cv2.polylines(
        mask, _pts(points_mm, mm_per_texel), False, 1, max(1, int(round(width_mm * scale)))
    )
    _apply(canvas, mask, value, mode)


def _apply(canvas, mask, value, mode):
    m = mask.astype(bool)
    if mode == "set":
        canvas[m] = value
    elif mode == "add":
        canvas[m] += value
    elif mode == "max":
        canvas[m] = np.maximum(canvas[m], value)
    else:  # "mul"
        canvas[m] *= value


def _finish(canvas, shape):
    rows, cols = shape
    out = cv2.resize(canvas, (cols, rows), interpolation=cv2.INTER_AREA)
    return np.clip(out.astype(float), 0.0, None)


def handgun_texture(mm_per_texel: float = 0.5):
    """Side view of a semi-automatic pistol (muzzle towards +x), as a steel-fill map.

    Slide with sights, serrations and ejection port, frame with trigger guard and trigger,
    a raked grip with magazine; values are the fraction of the 28 mm plate filled with steel.

    **Returns:** `(texture, half_size_mm (2,), thickness_mm)`.
    """
    w, h = 196.0, 138.0
    c, shape = _canvas(w, h, mm_per_texel)
    r = mm_per_texel
    # slide (with front and rear sights)
    _fill(c, [(6, 8), (188, 8), (191, 11), (191, 36), (6, 36), (3, 30), (3, 12)], 0.75, r)
    _fill(c, [(178, 4), (184, 4), (185, 8), (177, 8)], 0.4, r)
    _fill(c, [(12, 4), (24, 4), (24, 8), (12, 8)], 0.4, r)
    # barrel bore and muzzle
    _fill(c, [(150, 18), (191, 18), (191, 25), (150, 25)], 0.9, r)
    _circle(c, (189, 21.5), 2.2, 0.3, r)
    # ejection port and slide serrations
    _fill(c, [(96, 10), (132, 10), (132, 19), (96, 19)], 0.35, r)
    for x in np.arange(14.0, 42.0, 3.5):
        _fill(c, [(x, 10), (x + 1.4, 10), (x + 1.4, 32), (x, 32)], 0.55, r)
    # frame / dust cover with rail slots
    _fill(c, [(40, 36), (186, 36), (186, 47), (112, 47), (100, 52), (40, 52)], 0.6, r)
    for x in np.arange(140.0, 180.0, 9.0):
        _fill(c, [(x, 44), (x + 4, 44), (x + 4, 47), (x, 47)], 0.3, r)
    # trigger guard (ring) and trigger
    guard = [(58, 48), (104, 48), (108, 58), (106, 76), (98, 84), (60, 84)]
    _fill(c, guard, 0.45, r)
    _fill(c, [(64, 52), (98, 52), (101, 60), (99, 74), (94, 79), (64, 79)], 0.0, r)
    _fill(c, [(72, 52), (79, 52), (82, 62), (80, 72), (76, 73), (77, 63)], 0.5, r)
    # grip (raked) with magazine and base plate
    grip = [(8, 36), (62, 36), (64, 52), (60, 84), (46, 128), (8, 134), (3, 124), (16, 76)]
    _fill(c, grip, 0.55, r)
    _fill(c, [(24, 42), (50, 42), (36, 128), (12, 128), (18, 90)], 0.8, r)
    _fill(c, [(6, 128), (46, 124), (47, 132), (5, 136)], 0.85, r)
    # grip screws and checkering on the grip panel (plastic: less steel)
    _circle(c, (36, 58), 2.5, 0.95, r)
    _circle(c, (28, 108), 2.5, 0.95, r)
    for k in range(9):
        _polyline(c, [(14 + 4 * k, 70), (6 + 4 * k, 120)], 0.8, 0.4, r, mode="mul")
    # hammer / rear of the frame
    _fill(c, [(0, 14), (6, 12), (8, 30), (2, 32)], 0.6, r)
    tex = _finish(c, shape)
    return tex, np.array([w / 2, h / 2]), 28.0


def razor_blade_texture(mm_per_texel: float = 0.15):
    """A double-edge safety razor blade (43 x 22 mm) with its central slot and holes.

    Values: 1 for the full thickness of steel, less on the ground edges. The thickness,
    0.6 mm, is an effective one: under the rig's single-energy beam it makes a face-on
    blade as dark against its background as the GDXray B0051 blades (median gray over
    background 0.59 against their 0.60), which a real blade's 0.1 mm would not (a real
    tube's low-energy photons are absorbed far more).

    **Returns:** `(texture, half_size_mm (2,), thickness_mm)`.
    """
    w, h = 43.0, 22.0
    c, shape = _canvas(w, h, mm_per_texel)
    r = mm_per_texel
    body = [(2.5, 0), (40.5, 0), (43, 2.5), (43, 19.5), (40.5, 22), (2.5, 22), (0, 19.5), (0, 2.5)]
    _fill(c, body, 1.0, r)
    # thinner ground edges along the long sides
    _fill(c, [(0, 0), (43, 0), (43, 1.6), (0, 1.6)], 0.55, r, mode="mul")
    _fill(c, [(0, 20.4), (43, 20.4), (43, 22), (0, 20.4 + 1.6)], 0.55, r, mode="mul")
    # corner notches and side notches
    for x in (0.0, 43.0):
        _fill(c, [(x, 9.0), (x + (3.0 if x == 0 else -3.0), 11.0), (x, 13.0)], 0.0, r)
    # central slot: holes joined by a narrow slot, jagged outline
    _fill(c, [(8.0, 10.2), (35.0, 10.2), (35.0, 11.8), (8.0, 11.8)], 0.0, r)
    for x, rad in ((8.5, 1.6), (14.5, 2.2), (21.5, 3.1), (28.5, 2.2), (34.5, 1.6)):
        _circle(c, (x, 11.0), rad, 0.0, r)
    for x in np.arange(10.0, 34.0, 2.0):
        _fill(c, [(x, 9.4), (x + 1.0, 9.4), (x + 0.5, 12.6)], 0.0, r)
    # maker's lettering: a few faint thin strokes (thinner steel where etched)
    for k in range(4):
        _polyline(c, [(5 + 2.2 * k, 4), (6 + 2.2 * k, 7)], 0.25, 0.85, r, mode="mul")
    tex = _finish(c, shape)
    return tex, np.array([w / 2, h / 2]), 0.6


def _smooth_noise(rng, shape, sigma):
    noise = cv2.GaussianBlur(rng.normal(0, 1, shape).astype(np.float32), (0, 0), sigma)
    return noise / max(1e-6, float(noise.std()))


def fabric_texture(rng: np.random.Generator, shape=(96, 96)):
    """Folded cloth: layers with curved soft edges, creases and seams (relative density)."""
    rows, cols = shape
    tex = np.zeros(shape, np.float32)
    scale = min(rows, cols)
    for _ in range(rng.integers(3, 6)):  # overlapping layers bounded by curvy level sets
        level = _smooth_noise(rng, shape, scale / rng.uniform(5, 9))
        layer = np.clip((level - rng.uniform(-0.3, 0.6)) * 4.0, 0.0, 1.0)
        tex += layer * rng.uniform(0.2, 0.5)
    for _ in range(rng.integers(8, 18)):  # creases: curved ridges of doubled fabric
        p0 = rng.uniform(0, 1, 2) * (cols, rows)
        p1 = p0 + rng.normal(0, 0.35, 2) * (cols, rows)
        mid = (p0 + p1) / 2 + rng.normal(0, 0.15, 2) * (cols, rows)
        t = np.linspace(0, 1, 24)[:, None]
        curve = (1 - t) ** 2 * p0 + 2 * (1 - t) * t * mid + t**2 * p1
        mask = np.zeros(shape, np.float32)
        cv2.polylines(mask, [np.round(curve).astype(np.int32)], False, 1.0, int(rng.integers(1, 3)))
        tex += cv2.GaussianBlur(mask, (0, 0), rng.uniform(0.6, 1.5)) * rng.uniform(0.5, 1.5)
    tex *= 1 + 0.3 * _smooth_noise(rng, shape, scale / 12)
    return np.clip(tex.astype(float), 0.0, None)


def pcb_texture(rng: np.random.Generator, shape=(96, 128)):
    """A circuit board: substrate, copper traces, chips, pads and connectors (relative density).

    The board is FR4 (value 1); chips, pads and traces add up to several times that.
    """
    rows, cols = shape
    tex = np.ones(shape, np.float32)
    for _ in range(rng.integers(8, 20)):  # traces
        x0, y0 = rng.uniform(0, cols), rng.uniform(0, rows)
        pts = [(x0, y0)]
        for _ in range(rng.integers(2, 5)):
            if rng.random() < 0.5:
                x0 = rng.uniform(0, cols)
            else:
                y0 = rng.uniform(0, rows)
            pts.append((x0, y0))
        mask = np.zeros(shape, np.uint8)
        cv2.polylines(mask, [np.round(np.array(pts)).astype(np.int32)], False, 1, 1)
        tex += 1.5 * mask
    for _ in range(rng.integers(4, 10)):  # chips
        w, h = rng.uniform(6, 26), rng.uniform(6, 20)
        x, y = rng.uniform(0, cols - w), rng.uniform(0, rows - h)
        mask = np.zeros(shape, np.uint8)
        cv2.rectangle(mask, (int(x), int(y)), (int(x + w), int(y + h)), 1, -1)
        tex += mask * rng.uniform(2.0, 5.0)
        for k in np.arange(x + 1, x + w - 1, 2.5):  # pins
            for yy in (y - 1, y + h + 1):
                cv2.circle(mask := np.zeros(shape, np.uint8), (int(k), int(yy)), 1, 1, -1)
                tex += 4.0 * mask
    for _ in range(rng.integers(10, 30)):  # solder pads, vias
        mask = np.zeros(shape, np.uint8)
        cv2.circle(mask, (int(rng.uniform(0, cols)), int(rng.uniform(0, rows))), 1, 1, -1)
        tex += mask * rng.uniform(3.0, 8.0)
    return tex.astype(float)


def key_texture(mm_per_texel: float = 0.25, rng: np.random.Generator | None = None):
    """A flat key (head with a hole, blade with cuts), 58 x 24 mm. **Returns:** texture, half."""
    rng = np.random.default_rng(0) if rng is None else rng
    w, h = 58.0, 24.0
    c, shape = _canvas(w, h, mm_per_texel)
    r = mm_per_texel
    _circle(c, (11, 12), 11, 1.0, r)
    _circle(c, (7, 12), 2.8, 0.0, r)
    blade = [(20, 7), (57, 7), (58, 10), (56, 15)]
    x = 55.0
    while x > 24:
        depth = rng.uniform(15, 19)
        blade.append((x, depth))
        x -= rng.uniform(2.5, 4.5)
    blade += [(24, 17), (20, 17)]
    _fill(c, blade, 1.0, r)
    _polyline(c, [(24, 11), (54, 11)], 0.8, 0.6, r, mode="mul")
    return _finish(c, shape), np.array([w / 2, h / 2])


def zip_puller_texture(mm_per_texel: float = 0.2, rng: np.random.Generator | None = None):
    """A zip slider with its pull tab, 34 x 12 mm. **Returns:** texture, half."""
    rng = np.random.default_rng(0) if rng is None else rng
    w, h = 34.0, 12.0
    c, shape = _canvas(w, h, mm_per_texel)
    r = mm_per_texel
    _fill(c, [(0, 1), (10, 0), (12, 6), (10, 12), (0, 11)], 1.0, r)
    _fill(c, [(2, 4), (8, 4), (8, 8), (2, 8)], 0.4, r)
    tab_len = rng.uniform(26, 34)
    _fill(c, [(9, 3), (tab_len, 2), (tab_len, 10), (9, 9)], 0.8, r)
    _circle(c, (tab_len - 4.5, 6), 2.2, 0.0, r)
    return _finish(c, shape), np.array([w / 2, h / 2])
