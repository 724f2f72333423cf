"""Readers for GDXray (series layout, ground truth, the C0001 rig files), the image
decoder every command uses, and atomic writers (images, series folders, any file)."""

from ._atomic import (
    WRITE_SUFFIXES as WRITE_SUFFIXES,
    atomic_write as atomic_write,
    encode_image as encode_image,
    write_bytes as write_bytes,
    write_image as write_image,
    write_text as write_text,
)
from ._gdxray import GDXray as GDXray, IncompleteSeriesError as IncompleteSeriesError
from ._ground_truth import (
    read_ground_truth as read_ground_truth,
    write_ground_truth as write_ground_truth,
)
from ._images import (
    IMAGE_SUFFIXES as IMAGE_SUFFIXES,
    decode_image as decode_image,
    read_image as read_image,
)
from ._rig import (
    manipulator_poses as manipulator_poses,
    read_hyperbolic_parameters as read_hyperbolic_parameters,
    read_manipulator_positions as read_manipulator_positions,
)
from ._root import default_gdxray_root as default_gdxray_root
from ._series_writer import (
    SERIES_INCOMPLETE as SERIES_INCOMPLETE,
    SERIES_RECORD as SERIES_RECORD,
    SeriesWriter as SeriesWriter,
    check_series_target as check_series_target,
    series_size_bytes as series_size_bytes,
    written_by_xrayjax as written_by_xrayjax,
)
