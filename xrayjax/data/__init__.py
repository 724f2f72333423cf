"""Readers for GDXray (series layout, ground truth, the C0001 rig files)."""

from ._gdxray import GDXray as GDXray
from ._ground_truth import (
    read_ground_truth as read_ground_truth,
    write_ground_truth as write_ground_truth,
)
from ._images import IMAGE_SUFFIXES as IMAGE_SUFFIXES, read_image as read_image
from ._rig import (
    manipulator_poses as manipulator_poses,
    read_hyperbolic_parameters as read_hyperbolic_parameters,
    read_manipulator_positions as read_manipulator_positions,
)
from ._root import default_gdxray_root as default_gdxray_root
