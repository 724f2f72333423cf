"""Scripted recorded sequences: views whose detections, scores and pose states are set by
hand, so that a replay's outcomes are known by construction (the protocol's and the paper
experiment's tests)."""

import numpy as np

from xrayjax import pipelines, sim

N = 36  # positions every 10 degrees
RIG = sim.Rig()
POSITIONS = 10.0 * np.arange(N)
PS = np.stack([np.asarray(RIG.projection(np.deg2rad(g))) for g in POSITIONS])
TRUTH = np.tile(np.array([100.0, 100.0, 200.0, 220.0]), (N, 1))


def view(boxes, scores, states, distances=None):
    """A `ViewRecord` of these boxes (x0, y0, x1, y1), scores and pose states; the pose
    distances 0 unless given; every centre the box's."""
    boxes = np.asarray(boxes, float).reshape(-1, 4)
    centres = 0.5 * (boxes[:, :2] + boxes[:, 2:])
    return pipelines.ViewRecord(
        boxes,
        np.asarray(scores, float),
        tuple(states),
        np.zeros(len(states)) if distances is None else np.asarray(distances, float),
        {c: centres for c in pipelines.CENTERS},
    )


def sequence(views, truth=TRUTH, name="s"):
    """A `RecordedSequence` of `views` at `POSITIONS` of `RIG`, its threat's boxes `truth`
    (None: a threat-free bag)."""
    return pipelines.RecordedSequence(name, POSITIONS, PS, truth, None, tuple(views))


EMPTY = view(np.zeros((0, 4)), [], [])
