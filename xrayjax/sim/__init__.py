"""The digital twin: a differentiable JAX X-ray renderer of bags on a rotation stage."""

from ._assembly import Assembly as Assembly, angles_of_rotation as angles_of_rotation
from ._bag import BAG_LAYOUT as BAG_LAYOUT, make_bag as make_bag
from ._calibration import (
    ball_target as ball_target,
    ball_target_definition as ball_target_definition,
    ball_target_images as ball_target_images,
    load_ball_target as load_ball_target,
    write_ball_target_images as write_ball_target_images,
)
from ._family import (
    THREAT_FAMILIES as THREAT_FAMILIES,
    FamilyParameter as FamilyParameter,
    draw_parameters as draw_parameters,
    draw_threat as draw_threat,
    family_parameters as family_parameters,
    parameter_index as parameter_index,
    threat_from_parameters as threat_from_parameters,
    with_parameters as with_parameters,
)
from ._materials import (
    MATERIALS as MATERIALS,
    material_index as material_index,
    material_mu as material_mu,
    mu_table as mu_table,
)
from ._objects import (
    KINDS as KINDS,
    Layout as Layout,
    Primitives as Primitives,
    Scene as Scene,
    Slabs as Slabs,
    box as box,
    cylinder as cylinder,
    ellipsoid as ellipsoid,
    make_scene as make_scene,
    rounded_box as rounded_box,
    slab as slab,
    sphere as sphere,
)
from ._paper_pose import (
    paper_pose_angles as paper_pose_angles,
    paper_pose_scene as paper_pose_scene,
)
from ._realism import (
    HISTOGRAM_BINS as HISTOGRAM_BINS,
    MATCHED_BAG_SIDE as MATCHED_BAG_SIDE,
    NEAR_BLACK as NEAR_BLACK,
    bag_mask as bag_mask,
    bag_statistics as bag_statistics,
)
from ._reference import line_integrals_numpy as line_integrals_numpy
from ._render import display as display, line_integrals as line_integrals, render as render
from ._rig import (
    TONE_KNOTS as TONE_KNOTS,
    Rig as Rig,
    apply_tone as apply_tone,
    invert_tone as invert_tone,
)
from ._threats import (
    GDXRAY_CROP_MM_PER_PIXEL as GDXRAY_CROP_MM_PER_PIXEL,
    THREATS as THREATS,
    attenuation_from_crop as attenuation_from_crop,
    gdxray_threat as gdxray_threat,
    procedural_threat as procedural_threat,
)
from ._views import (
    sequence as sequence,
    threat_box as threat_box,
    threat_contrast as threat_contrast,
    threat_exposure as threat_exposure,
    visibility as visibility,
)
