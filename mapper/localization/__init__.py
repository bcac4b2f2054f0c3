"""Map-continuous localization: a shadow tracker beside the primary pose source with a maintained
``T_map_shadow``, anchored to the keyframes during an outage (drift correction), a keyframe database
with PnP-RANSAC + ICP relocalisation, hand-back by re-anchoring (never a map reset), and outage
simulation as a dataset wrapper."""

from ._anchor import (
    AnchorResult,
    ShadowAnchor,
    anchor_correction,
    icp_point_to_plane_reference,
    translation_constraint,
)
from ._config import AnchorConfig, KeyframeConfig, LocalizationConfig, RelocConfig
from ._keyframes import Features, Keyframe, KeyframeDB, Relocalizer, RelocResult, Vocabulary, thumbnail
from ._localizer import Localizer, LocEvent, LocState, average_pose, pose_delta, scale_correction
from ._outage import JumpSpec, OutageDataset, OutagePlan, parse_outage, primary_trajectory

__all__ = [
    "AnchorConfig",
    "AnchorResult",
    "Features",
    "JumpSpec",
    "Keyframe",
    "KeyframeConfig",
    "KeyframeDB",
    "LocEvent",
    "LocState",
    "LocalizationConfig",
    "Localizer",
    "OutageDataset",
    "OutagePlan",
    "RelocConfig",
    "RelocResult",
    "Relocalizer",
    "ShadowAnchor",
    "Vocabulary",
    "anchor_correction",
    "average_pose",
    "icp_point_to_plane_reference",
    "parse_outage",
    "pose_delta",
    "primary_trajectory",
    "scale_correction",
    "thumbnail",
    "translation_constraint",
]
