"""Assemblies of the packages for one experiment, configured by recipes."""

from ._detector_recipe import (
    DetectorRecipe as DetectorRecipe,
    detector_recipe as detector_recipe,
)
from ._paper_references import (
    PAPER_ALPHAS_DEG as PAPER_ALPHAS_DEG,
    PAPER_BETAS_DEG as PAPER_BETAS_DEG,
    PAPER_GAMMAS_DEG as PAPER_GAMMAS_DEG,
    paper_poses as paper_poses,
    paper_poses_skipped as paper_poses_skipped,
    paper_reference_poses as paper_reference_poses,
    paper_view_state as paper_view_state,
)
from ._paper_twin import (
    QUICK_REFERENCE_GRID as QUICK_REFERENCE_GRID,
    LiveTwinBag as LiveTwinBag,
    PaperTwinSystem as PaperTwinSystem,
    paper_twin_system as paper_twin_system,
)
from ._protocol import (
    THETAS as THETAS,
    Method as Method,
    Outcomes as Outcomes,
    Replay as Replay,
    bootstrap_prf as bootstrap_prf,
    method_from_settings as method_from_settings,
    outcomes as outcomes,
    paper_policy as paper_policy,
    prf as prf,
    replay as replay,
    state_counts as state_counts,
)
from ._recipes import (
    config_from_table as config_from_table,
    dumps_recipe as dumps_recipe,
    load_recipe as load_recipe,
    recipe_dirs as recipe_dirs,
    recipe_names as recipe_names,
    recipe_path as recipe_path,
    write_recipe as write_recipe,
)
from ._sequences import (
    CENTERS as CENTERS,
    RecordedSequence as RecordedSequence,
    ViewRecord as ViewRecord,
    attenuation_center as attenuation_center,
    detection_centers as detection_centers,
    record_sequence as record_sequence,
    record_view as record_view,
)
from ._series import Series as Series, read_series as read_series, record_series as record_series
from ._twin import (
    RIG_FIELDS as RIG_FIELDS,
    BagViews as BagViews,
    TwinRecipe as TwinRecipe,
    TwinSystem as TwinSystem,
    clutter_crops as clutter_crops,
    family_bag as family_bag,
    family_member as family_member,
    good_views as good_views,
    inspect_bag as inspect_bag,
    scan_states as scan_states,
    twin_cache_dir as twin_cache_dir,
    twin_detector as twin_detector,
    twin_model_key as twin_model_key,
    twin_recipe as twin_recipe,
    twin_reference_poses as twin_reference_poses,
    twin_system as twin_system,
)
from ._twin_sequences import twin_bag_sequence as twin_bag_sequence
