"""SIFT features (OpenCV) as arrays, with RootSIFT."""

from typing import Any, NamedTuple

import cv2
import numpy as np
from jaxtyping import Float

from ._image import to_gray8


class Features(NamedTuple):
    """SIFT keypoints and descriptors as NumPy arrays (N may be 0).

    - `positions`: `(N, 2)` keypoint centres `(x, y)` in pixels.
    - `scales`: `(N,)` keypoint scale: OpenCV's `KeyPoint.size` (diameter of the
      described neighbourhood), in pixels.
    - `orientations`: `(N,)` dominant orientation in radians (OpenCV's `KeyPoint.angle`):
      the direction `(cos t, sin t)` in pixel axes (x right, y down); content turned by
      `beta` in those axes (`p -> R(beta) p`) has orientations `t + beta`.
    - `descriptors`: `(N, 128)` float32 descriptors of unit L2 norm (RootSIFT: the
      element-wise square root of the L1-normalised SIFT descriptor, Arandjelovic &
      Zisserman 2012; plain SIFT: L2-normalised).
    """

    positions: Float[np.ndarray, "n 2"]
    scales: Float[np.ndarray, " n"]
    orientations: Float[np.ndarray, " n"]
    descriptors: Float[np.ndarray, "n 128"]

    @property
    def n_keypoints(self) -> int:
        """Number of keypoints."""
        return int(self.positions.shape[0])

    def select(self, keep: np.ndarray) -> "Features":
        """The features where the boolean (or index) array `keep` selects."""
        return Features(*(np.asarray(a)[keep] for a in self))

    def transformed(self, factor: float) -> "Features":
        """Positions and scales multiplied by `factor` (a change of pixel scale)."""
        return Features(
            self.positions * np.float32(factor),
            self.scales * np.float32(factor),
            self.orientations,
            self.descriptors,
        )


def empty_features() -> Features:
    """A `Features` with no keypoint."""
    z = np.zeros((0,), np.float32)
    return Features(np.zeros((0, 2), np.float32), z, z.copy(), np.zeros((0, 128), np.float32))


def sift(
    image: Any,
    mask: Any = None,
    root: bool = True,
    n_features: int = 0,
    contrast_threshold: float = 0.04,
    edge_threshold: float = 10.0,
    sigma: float = 1.6,
    n_octave_layers: int = 3,
) -> Features:
    """SIFT keypoints and descriptors of a gray image, from OpenCV.

    **Arguments:**

    - `image`: 2-D image (uint8, uint16, bool, or float in [0, 1]) or `(H, W, 3)`
      colour; converted with `to_gray8`.
    - `mask`: optional `(H, W)` array; keypoints are found only where it is nonzero.
    - `root`: RootSIFT descriptors (default) instead of L2-normalised SIFT.
    - `n_features`, `contrast_threshold`, `edge_threshold`, `sigma`, `n_octave_layers`:
      OpenCV's `SIFT_create` parameters (`n_features=0`: keep all).

    **Returns:**

    `Features` (positions, scales, orientations, descriptors); no keypoint gives N = 0.
    """
    gray = to_gray8(image)
    cv_mask = None
    if mask is not None:
        m = np.asarray(mask)
        if m.shape != gray.shape:
            raise ValueError(f"mask: expected shape {gray.shape} (the image's), got {m.shape}")
        cv_mask = (m != 0).astype(np.uint8) * 255
    detector = cv2.SIFT_create(
        nfeatures=int(n_features),
        nOctaveLayers=int(n_octave_layers),
        contrastThreshold=float(contrast_threshold),
        edgeThreshold=float(edge_threshold),
        sigma=float(sigma),
    )
    keypoints, descriptors = detector.detectAndCompute(gray, cv_mask)
    if descriptors is None or len(keypoints) == 0:
        return empty_features()
    positions = np.array([kp.pt for kp in keypoints], np.float32).reshape(-1, 2)
    scales = np.array([kp.size for kp in keypoints], np.float32)
    orientations = np.deg2rad(np.array([kp.angle for kp in keypoints], np.float32))
    d = descriptors.astype(np.float32)
    if root:
        d = np.sqrt(d / np.maximum(d.sum(axis=1, keepdims=True), 1e-12))
    else:
        d = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    return Features(positions, scales, orientations.astype(np.float32), d.astype(np.float32))
