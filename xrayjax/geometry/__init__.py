"""Projective geometry of X-ray views, in pure JAX.

Pixel points are `(x, y)` = (column, row), shape `(..., 2)`; projection matrices `(3, 4)`.
Every function is written for one item: batch with `jax.vmap`; jit and grad work.
Bad input (NaN or inf, a rank-deficient P, coincident camera centres) is an error naming
the argument, inside `jit` too (`equinox.error_if`); the eq. 5 / eq. 6 distances and
`transfer_point` take `check=False` for hot paths whose inputs were checked beforehand.
"""

from ._boxes import bounding_box as bounding_box, box_area as box_area, box_center as box_center
from ._camera import (
    camera_center as camera_center,
    decompose_projection as decompose_projection,
    projection_matrix as projection_matrix,
    rotation_matrix as rotation_matrix,
    rotation_x as rotation_x,
    rotation_y as rotation_y,
    rotation_z as rotation_z,
)
from ._epipolar import (
    epipolar_distance as epipolar_distance,
    epipolar_distance_matrix as epipolar_distance_matrix,
    epipolar_line as epipolar_line,
    epipole as epipole,
    fundamental_from_projections as fundamental_from_projections,
    sampson_distance as sampson_distance,
    symmetric_epipolar_distance as symmetric_epipolar_distance,
)
from ._hyperbolic import (
    HyperbolicModel as HyperbolicModel,
    linear_projection as linear_projection,
    project_hyperbolic as project_hyperbolic,
    undistort_hyperbolic as undistort_hyperbolic,
)
from ._points import dehomogenize as dehomogenize, homogeneous as homogeneous, project as project
from ._triangulation import reprojection_errors as reprojection_errors, triangulate as triangulate
from ._trifocal import (
    transfer_point as transfer_point,
    trifocal_distance as trifocal_distance,
    trifocal_distance_tensor as trifocal_distance_tensor,
    trifocal_from_projections as trifocal_from_projections,
)
