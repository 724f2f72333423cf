"""Pose estimation against reference poses (the paper's eq. 1)."""

from collections.abc import Sequence
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from ._features import Features
from ._kmeans import squared_distances


class PoseLibrary(eqx.Module):
    """Reference poses of a target: the SIFT descriptors of one image per known pose.

    - `descriptors`: `(R, N, 128)` each reference's descriptors, padded to N.
    - `valid`: `(R, N)` which rows are real descriptors.
    - `labels`: the R pose names (e.g. the state each pose belongs to) (static).
    - `max_distance`: set distance above which no pose is returned (static).
    """

    descriptors: Float[Array, "r n 128"]
    valid: Bool[Array, "r n"]
    labels: tuple[str, ...] = eqx.field(static=True)
    max_distance: float = eqx.field(static=True)

    @classmethod
    def from_features(
        cls,
        references: Sequence[Features],
        labels: Sequence[str] | None = None,
        max_distance: float = 0.5,
    ) -> "PoseLibrary":
        """Build a library from one `Features` per reference pose (e.g. `sift` of real crops
        or of twin renderings at known orientations; use the detector's `root` setting)."""
        if len(references) == 0:
            raise ValueError("references: expected at least one reference pose")
        for i, f in enumerate(references):
            if f.n_keypoints == 0:
                raise ValueError(f"references[{i}]: has no keypoint")
        labels = (
            tuple(labels)
            if labels is not None
            else tuple(f"pose {i + 1}" for i in range(len(references)))
        )
        if len(labels) != len(references):
            raise ValueError(f"labels: expected {len(references)} names, got {len(labels)}")
        n = max(f.n_keypoints for f in references)
        desc = np.zeros((len(references), n, 128), np.float32)
        valid = np.zeros((len(references), n), bool)
        for i, f in enumerate(references):
            desc[i, : f.n_keypoints] = f.descriptors
            valid[i, : f.n_keypoints] = True
        return cls(jnp.asarray(desc), jnp.asarray(valid), labels, float(max_distance))


def set_distance(
    a: Float[Array, "n 128"],
    a_valid: Bool[Array, " n"],
    b: Float[Array, "m 128"],
    b_valid: Bool[Array, " m"],
) -> Float[Array, ""]:
    """Symmetric mean nearest-neighbour distance between two descriptor sets:
    `d(A, B) = (mean_a min_b |a - b| + mean_b min_a |a - b|) / 2` over the valid rows."""
    d = jnp.sqrt(squared_distances(a, b))
    big = jnp.asarray(jnp.inf, d.dtype)
    d = jnp.where(a_valid[:, None] & b_valid[None, :], d, big)
    ab = jnp.min(d, axis=1)
    ba = jnp.min(d, axis=0)
    mean = lambda x, v: jnp.sum(jnp.where(v, x, 0.0)) / jnp.maximum(jnp.sum(v), 1).astype(x.dtype)
    return 0.5 * (mean(ab, a_valid) + mean(ba, b_valid))


@jax.jit
def _distances(library: PoseLibrary, desc, valid):
    return jax.vmap(lambda r, rv: set_distance(desc, valid, r, rv))(
        library.descriptors, library.valid
    )


class PoseEstimate(NamedTuple):
    """`index`: 1-based index of the nearest reference pose, 0 for "no pose" (distance above
    the library's `max_distance`, or no keypoint); `distance`: its set distance (inf
    without keypoints); `distances`: `(R,)` distance to every reference."""

    index: int
    distance: float
    distances: np.ndarray


def estimate_pose(library: PoseLibrary, features: Features | Any) -> PoseEstimate:
    """The paper's eq. 1: k* = argmin_k d(f_k, f_hat), the reference pose whose descriptor
    set is nearest to the detection's, with `set_distance` (symmetric mean
    nearest-neighbour distance) as d.

    **Arguments:**

    - `library`: a `PoseLibrary`.
    - `features`: the detection's `Features` (e.g. `Detections.features_of(k)`), or an
      `(N, 128)` descriptor array.

    **Returns:**

    A `PoseEstimate` (index in 1..R, or 0 for no pose; distance; all distances).
    """
    desc = np.asarray(
        features.descriptors if isinstance(features, Features) else features, np.float32
    )
    r = library.descriptors.shape[0]
    if desc.ndim != 2 or desc.shape[1] != 128:
        raise ValueError(f"features: expected (N, 128) descriptors, got shape {desc.shape}")
    if desc.shape[0] == 0:
        return PoseEstimate(0, float("inf"), np.full(r, np.inf))
    n = 1 << int(np.ceil(np.log2(desc.shape[0])))
    padded = np.zeros((n, 128), np.float32)
    padded[: desc.shape[0]] = desc
    valid = np.arange(n) < desc.shape[0]
    dist = np.asarray(_distances(library, jnp.asarray(padded), jnp.asarray(valid)))
    k = int(np.argmin(dist))
    if dist[k] > library.max_distance:
        return PoseEstimate(0, float(dist[k]), dist)
    return PoseEstimate(k + 1, float(dist[k]), dist)
