"""Plain-Python reference of `xrayjax.detection.cast_votes`, for its tests and its benchmark
(`benchmarks/detection.py`)."""

import numpy as np

from xrayjax.detection import AISMModel


def cast_votes_loop(
    model: AISMModel, positions, scales, entries, weights, orientations=None
) -> tuple[np.ndarray, ...]:
    """`cast_votes` one match, occurrence and outline vertex at a time (NumPy float64):
    `(points (M, O, 3), boxes (M, O, 4), weights (M, O), angles (M, O))`."""
    boxes_rel = np.asarray(model.occurrence_boxes)
    occ_scales = np.asarray(model.occurrence_scales)
    offsets = np.asarray(model.occurrence_offsets)
    deltas = np.asarray(model.occurrence_angles)
    outline_ids = np.asarray(model.occurrence_outlines)
    outlines = np.asarray(model.outlines)
    counts = np.asarray(model.occurrence_counts)
    entry_w = np.asarray(model.entry_weights)
    m, o = len(entries), boxes_rel.shape[1]
    points = np.zeros((m, o, 3))
    boxes = np.zeros((m, o, 4))
    out_w = np.zeros((m, o))
    angles = np.zeros((m, o))
    for i in range(m):
        e = int(entries[i])
        px, py = float(positions[i][0]), float(positions[i][1])
        s = float(scales[i])
        for j in range(o):
            r = s / occ_scales[e, j]
            if orientations is None:
                b = boxes_rel[e, j]
                box = [px + b[0] * s, py + b[1] * s, px + b[2] * s, py + b[3] * s]
                cx, cy = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
            else:
                t = float(orientations[i])
                ux, uy = offsets[e, j]
                cx = px + s * (np.cos(t) * ux - np.sin(t) * uy)
                cy = py + s * (np.sin(t) * ux + np.cos(t) * uy)
                phi = t - deltas[e, j]
                phi = (phi + np.pi) % (2 * np.pi) - np.pi
                angles[i, j] = phi
                xs, ys = [], []
                for qx, qy in outlines[outline_ids[e, j]]:
                    xs.append(np.cos(phi) * qx - np.sin(phi) * qy)
                    ys.append(np.sin(phi) * qx + np.cos(phi) * qy)
                box = [cx + r * min(xs), cy + r * min(ys), cx + r * max(xs), cy + r * max(ys)]
            boxes[i, j] = box
            points[i, j] = [cx, cy, np.log(r)]
            if j < counts[e]:
                out_w[i, j] = float(weights[i]) * entry_w[e] / counts[e]
    return points, boxes, out_w, angles
