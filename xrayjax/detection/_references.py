"""Reference poses from images of the target alone at known orientations (eq. 1's f_k)."""

import math
from collections.abc import Sequence
from typing import Any

import cv2
import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from ._features import Features, sift
from ._image import to_gray8
from ._model import AISMModel
from ._pose import PoseEstimate, PoseLibrary, estimate_pose
from ._segment import segment_object

POSE_STATES = ("DE1", "D1", "DE2", "D2", "GP", "ND")
"""The states of the paper's state diagram: detected near edge-on (DE1, DE2), detected in
an intermediate pose (D1, D2), good pose (GP), not detected (ND)."""


def pose_state(
    gamma: float,
    visibility: float,
    good_visibility: float = 0.9,
    edge_visibility: float = 0.6,
) -> str:
    """The state of a detected target's pose (a state of the paper's state diagram).

    The visibility (projected area relative to face-on) says how good the pose is: GP at
    `visibility >= good_visibility`, DE (near edge-on) below `edge_visibility`, D in
    between. The side of the face-on pose the stage stands on gives the index: 1 where the
    stage angle offset from face-on, wrapped to [-90, 90) degrees (a plate seen from its
    back is its mirror image), is >= 0, 2 where it is negative.

    **Arguments:**

    - `gamma`: stage angle offset from the face-on pose, radians.
    - `visibility`: projected area relative to face-on (e.g. `xrayjax.sim.visibility`).
    - `good_visibility`, `edge_visibility`: the two thresholds.

    **Returns:**

    One of "GP", "D1", "D2", "DE1", "DE2".
    """
    gamma, visibility = float(gamma), float(visibility)
    if not math.isfinite(gamma):
        raise ValueError(f"gamma: expected a finite angle in radians, got {gamma}")
    if not (math.isfinite(visibility) and visibility >= 0):
        raise ValueError(f"visibility: expected a finite value >= 0, got {visibility}")
    if not 0 <= edge_visibility <= good_visibility:
        raise ValueError(
            "edge_visibility, good_visibility: expected 0 <= edge_visibility <= good_visibility, "
            f"got {edge_visibility} and {good_visibility}"
        )
    if visibility >= good_visibility:
        return "GP"
    offset = (gamma + math.pi / 2) % math.pi - math.pi / 2
    side = "1" if offset >= 0 else "2"
    return ("DE" if visibility < edge_visibility else "D") + side


class ReferencePoses(eqx.Module):
    """Reference poses of a target with their orientations, visibilities and states.

    - `library`: the `PoseLibrary` of eq. 1 (its labels are the states).
    - `angles`: `(R, K)` orientation of each reference, radians: by default (K = 2) the
      stage angle gamma and the tilt relative to the target's face-on pose; in general the
      angles named by `angle_names`.
    - `visibility`: `(R,)` projected area of each reference relative to face-on.
    - `states`: the R states (`pose_state`) (static).
    - `n_keypoints`: keypoints of each reference (static).
    - `angle_names`: the names of the K angles (static; default ("gamma", "tilt")).

    Reference `k` (1-based, as `PoseEstimate.index`) is row `k - 1`; index 0 is "no pose",
    whose state is ND.
    """

    library: PoseLibrary
    angles: Float[Array, "r k"]
    visibility: Float[Array, " r"]
    states: tuple[str, ...] = eqx.field(static=True)
    n_keypoints: tuple[int, ...] = eqx.field(static=True)
    angle_names: tuple[str, ...] = eqx.field(static=True, default=("gamma", "tilt"))

    def __len__(self) -> int:
        return len(self.states)

    def state_of(self, index: int) -> str:
        """The state of reference `index` (1-based); "ND" for 0 (no pose)."""
        index = int(index)
        if not 0 <= index <= len(self.states):
            raise ValueError(f"index: expected 0..{len(self.states)}, got {index}")
        return "ND" if index == 0 else self.states[index - 1]

    def estimate(self, features: Features | Any) -> tuple[PoseEstimate, str]:
        """`estimate_pose` against these references, and the state of the pose found."""
        est = estimate_pose(self.library, features)
        return est, self.state_of(est.index)

    def rows(self) -> list[dict[str, Any]]:
        """One dict per reference: index, its angles in degrees (`"<name>_deg"` for each of
        `angle_names`: by default gamma and tilt), visibility, state, keypoints."""
        angles = np.degrees(np.asarray(self.angles, float))
        vis = np.asarray(self.visibility, float)
        return [
            {
                "index": k + 1,
                **{f"{name}_deg": float(angles[k, j]) for j, name in enumerate(self.angle_names)},
                "visibility": float(vis[k]),
                "state": self.states[k],
                "n_keypoints": self.n_keypoints[k],
            }
            for k in range(len(self.states))
        ]


def reference_features(
    image: Any,
    mask: Any = None,
    *,
    model: AISMModel | None = None,
    root: bool = True,
    min_keypoint_scale: float = 3.0,
) -> Features:
    """The descriptor set of one reference image (what `reference_poses` keeps of it): the
    SIFT keypoints on or near its object, the object's mask (`segment_object`, or `mask`)
    grown by 4% of the object's size.

    **Arguments:**

    - `image`: an image of the target alone (any input `to_gray8` accepts).
    - `mask`: the object's mask instead of `segment_object`'s.
    - `model`, `root`, `min_keypoint_scale`: the SIFT settings, as for `reference_poses`.

    **Returns:** the `Features` (possibly without keypoints).
    """
    gray = to_gray8(image, "image")
    if mask is None:
        mask = segment_object(gray)
    else:
        mask = np.asarray(mask) != 0
        if mask.shape != gray.shape:
            raise ValueError(f"mask: expected shape {gray.shape} (the image's), got {mask.shape}")
    if not mask.any() or mask.all():
        raise ValueError("image: no object stands out from a flat background")
    return _object_features(gray, mask, model, root, float(min_keypoint_scale))


def _object_features(
    gray: np.ndarray, mask: np.ndarray, model: AISMModel | None, root: bool, min_scale: float
) -> Features:
    ys, xs = np.nonzero(mask)
    size = max(xs.max() - xs.min() + 1, ys.max() - ys.min() + 1)
    grow = max(3, int(0.04 * size)) | 1
    near = cv2.dilate(mask.astype(np.uint8), np.ones((grow, grow), np.uint8))
    if model is not None:
        return model.sift(gray, near)
    f = sift(gray, near, root=root)
    return f.select(f.scales >= min_scale)


def reference_poses(
    images: Sequence[Any],
    angles: Float[ArrayLike, "r ..."],
    *,
    visibility: Float[ArrayLike, " r"] | None = None,
    states: Sequence[str] | None = None,
    masks: Sequence[Any] | None = None,
    model: AISMModel | None = None,
    root: bool = True,
    min_keypoint_scale: float = 3.0,
    max_distance: float = 0.5,
    good_visibility: float = 0.9,
    edge_visibility: float = 0.6,
    angle_names: Sequence[str] = ("gamma", "tilt"),
) -> ReferencePoses:
    """Reference poses (the f_k of eq. 1) from images of the target alone at known
    orientations, e.g. digital-twin renders of the threat at several stage angles and tilts,
    or real crops whose orientation is known.

    Each image's object is segmented from its flat background (`segment_object`, or
    `masks`); the SIFT keypoints on or near it (the mask grown by 4% of the object's size)
    form the reference's descriptor set. Without `visibility`, each reference's visibility
    is its segmented area relative to the largest (the most face-on reference); without
    `states`, each state is `pose_state(gamma, visibility, ...)`.

    **Arguments:**

    - `images`: R images of the target alone (any input `to_gray8` accepts).
    - `angles`: `(R,)` stage angles or `(R, 2)` (stage angle, tilt), radians, relative to
      the target's face-on pose; with other `angle_names`, `(R, K)` (K names).
    - `visibility`: `(R,)` projected areas relative to face-on (e.g. `xrayjax.sim.visibility`
      of each render).
    - `states`: R state names instead of `pose_state`'s.
    - `masks`: R object masks instead of `segment_object`'s.
    - `model`: an `AISMModel` whose SIFT settings to use (those of the detections whose
      pose is estimated); else `root` and `min_keypoint_scale` (pixels) with OpenCV's
      defaults.
    - `max_distance`: set distance above which `estimate_pose` returns no pose.
    - `good_visibility`, `edge_visibility`: thresholds of `pose_state`.
    - `angle_names`: the names of the angles (e.g. the paper's ("alpha", "beta", "gamma"));
      the default states (`pose_state`) need ("gamma", "tilt").

    **Returns:**

    A `ReferencePoses` (library, angles, visibility, states).
    """
    r = len(images)
    if r == 0:
        raise ValueError("images: expected at least one reference image")
    names = tuple(str(n) for n in angle_names)
    default_names = names == ("gamma", "tilt")
    if not names or len(set(names)) != len(names):
        raise ValueError(f"angle_names: expected distinct names, got {names}")
    ang = np.asarray(angles, dtype=float)
    if ang.ndim == 1:
        ang = np.stack([ang, np.zeros_like(ang)], axis=1) if default_names else ang[:, None]
    if ang.ndim != 2 or ang.shape != (r, len(names)):
        expected = f"({r},) or ({r}, 2)" if default_names else f"({r}, {len(names)})"
        raise ValueError(
            f"angles: expected shape {expected} (one per image), got {np.shape(angles)}"
        )
    if not np.all(np.isfinite(ang)):
        raise ValueError("angles: expected finite angles in radians")
    if masks is not None and len(masks) != r:
        raise ValueError(f"masks: expected {r} masks (one per image), got {len(masks)}")
    if states is not None and len(states) != r:
        raise ValueError(f"states: expected {r} names (one per image), got {len(states)}")
    if states is None and not default_names:
        raise ValueError(
            f"states: expected {r} names (one per image): the default states (pose_state) "
            f"need angle_names ('gamma', 'tilt'), got {names}"
        )
    features, areas = [], []
    for i, image in enumerate(images):
        gray = to_gray8(image, f"images[{i}]")
        if masks is None:
            mask = segment_object(gray)
        else:
            mask = np.asarray(masks[i]) != 0
            if mask.shape != gray.shape:
                raise ValueError(
                    f"masks[{i}]: expected shape {gray.shape} (the image's), got {mask.shape}"
                )
        if not mask.any() or mask.all():
            raise ValueError(f"images[{i}]: no object stands out from a flat background")
        f = _object_features(gray, mask, model, root, float(min_keypoint_scale))
        if f.n_keypoints == 0:
            raise ValueError(f"images[{i}]: no SIFT keypoint on the object")
        features.append(f)
        areas.append(float(mask.sum()))
    if visibility is None:
        vis = np.asarray(areas) / max(areas)
    else:
        vis = np.asarray(visibility, dtype=float)
        if vis.shape != (r,):
            raise ValueError(f"visibility: expected shape ({r},), got {vis.shape}")
        if not (np.all(np.isfinite(vis)) and np.all(vis >= 0)):
            raise ValueError("visibility: expected finite values >= 0")
    if states is None:
        states = [
            pose_state(g, v, good_visibility, edge_visibility)
            for g, v in zip(ang[:, 0], vis, strict=True)
        ]
    states = tuple(str(s) for s in states)
    library = PoseLibrary.from_features(features, labels=states, max_distance=max_distance)
    dtype = jnp.result_type(float)
    return ReferencePoses(
        library=library,
        angles=jnp.asarray(ang, dtype),
        visibility=jnp.asarray(vis, dtype),
        states=states,
        n_keypoints=tuple(f.n_keypoints for f in features),
        angle_names=names,
    )
