"""Single-view detection: SIFT features, k-means codebook, the AISM detector (training,
Hough voting with vmap, mean-shift modes, boxes), its operating point (looks joined at
calibrated thresholds, stored with the model) and pose estimation (eq. 1)."""

from ._config import (
    BoxRules as BoxRules,
    DetectConfig as DetectConfig,
    OperatingPoint as OperatingPoint,
    RotationVoting as RotationVoting,
    Selection as Selection,
    TrainConfig as TrainConfig,
    Voting as Voting,
    WorkingImage as WorkingImage,
)
from ._detect import (
    Detections as Detections,
    HoughVotes as HoughVotes,
    Joined as Joined,
    detect as detect,
    hough_votes as hough_votes,
    join_detections as join_detections,
    match_codebook as match_codebook,
    mode_boxes as mode_boxes,
    select_detections as select_detections,
    select_modes as select_modes,
    vote_modes as vote_modes,
    working_features as working_features,
)
from ._features import Features as Features, sift as sift
from ._image import (
    crop_around as crop_around,
    optical_density8 as optical_density8,
    shrink_to as shrink_to,
    to_gray8 as to_gray8,
    working_image as working_image,
)
from ._kmeans import KMeansResult as KMeansResult, kmeans as kmeans
from ._model import (
    FORMAT_VERSION as FORMAT_VERSION,
    AISMModel as AISMModel,
    Occurrences as Occurrences,
    TrainingKeypoints as TrainingKeypoints,
    learn_codebook as learn_codebook,
    load as load,
    model_header as model_header,
    occurrences as occurrences,
    outline_polygon as outline_polygon,
    over_clutter as over_clutter,
    save as save,
    train_aism as train_aism,
    training_keypoints as training_keypoints,
    with_operating_point as with_operating_point,
    word_weights as word_weights,
)
from ._operating_point import (
    calibrate_looks as calibrate_looks,
    detect_looks as detect_looks,
    join_looks as join_looks,
)
from ._pose import (
    PoseEstimate as PoseEstimate,
    PoseLibrary as PoseLibrary,
    estimate_pose as estimate_pose,
    set_distance as set_distance,
)
from ._references import (
    POSE_STATES as POSE_STATES,
    ReferencePoses as ReferencePoses,
    pose_state as pose_state,
    reference_features as reference_features,
    reference_poses as reference_poses,
)
from ._segment import (
    background_level as background_level,
    object_transmission as object_transmission,
    segment_object as segment_object,
)
from ._threshold import (
    false_alarm_threshold as false_alarm_threshold,
    threshold_from_negatives as threshold_from_negatives,
)
from ._voting import (
    Modes as Modes,
    Votes as Votes,
    cast_votes as cast_votes,
    dominant_box as dominant_box,
    keypoint_box as keypoint_box,
    mean_shift as mean_shift,
    strongest_bins as strongest_bins,
)
