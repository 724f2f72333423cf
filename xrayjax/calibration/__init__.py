"""Calibration of X-ray views: marker detection, correspondence, DLT, optimistix refinement,
a parametric rotation-stage rig and distortion fits from a hole plate."""

from ._assignment import linear_sum_assignment as linear_sum_assignment
from ._dlt import dlt as dlt, normalizing_transform as normalizing_transform
from ._markers import detect_markers as detect_markers, noise_sigma as noise_sigma
from ._matching import (
    assign_points as assign_points,
    grid_indices as grid_indices,
    match_markers as match_markers,
)
from ._plate import (
    PlateDistortion as PlateDistortion,
    cubic_monomials as cubic_monomials,
    fit_plate_distortion as fit_plate_distortion,
)
from ._refine import (
    CalibrationResult as CalibrationResult,
    ProjectionChart as ProjectionChart,
    projection_chart as projection_chart,
    projection_residuals as projection_residuals,
    refine_projection as refine_projection,
    robust_weights as robust_weights,
)
from ._rig import (
    MarkerDetection as MarkerDetection,
    RigCalibration as RigCalibration,
    RigProblem as RigProblem,
    StageRig as StageRig,
    calibrate_rig as calibrate_rig,
    pointwise_rig_residuals as pointwise_rig_residuals,
    rig_jacobian as rig_jacobian,
    rig_problem as rig_problem,
    rig_residuals as rig_residuals,
    rig_solver as rig_solver,
    rotation_from_vector as rotation_from_vector,
)
from ._target import (
    load_target as load_target,
    markers_from_images as markers_from_images,
    reprojection_rms as reprojection_rms,
)
