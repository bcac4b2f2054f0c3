"""Settings of map-continuous localization: the shadow tracker beside the primary pose source, the
keyframe database and its relocaliser, and the hand-over rules (plain data, frozen pydantic models)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from .._tracking import TrackerConfig


class KeyframeConfig(BaseModel):
    """When a localized frame becomes a keyframe, and what each keyframe stores."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    features: int = Field(default=800, gt=0, description="ORB features per keyframe (full resolution)")
    fast_threshold: int = Field(default=10, gt=0)
    min_overlap: float = Field(
        default=0.55,
        gt=0,
        le=1,
        description="new keyframe when no keyframe's 3D points cover more than this of the view",
    )
    reloc_min_overlap: float = Field(
        default=0.3, gt=0, le=1, description="a relocalised frame becomes a keyframe only below this overlap"
    )
    max_translation_m: float = Field(default=0.35, gt=0, description="... or when moved this far from all")
    max_rotation_deg: float = Field(default=20.0, gt=0, description="... or turned this far from all")
    cloud_cols: int = Field(
        default=80, gt=0, description="ICP cloud of a keyframe: depth sampled on this many columns"
    )
    max_keyframes: int = Field(default=2000, gt=0)
    depth_min: float = Field(default=0.1, ge=0)
    depth_max: float = Field(default=5.0, gt=0)


class RelocConfig(BaseModel):
    """Registration of a frame against the keyframe database (PnP-RANSAC, then ICP with depth)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    place: Literal["thumbnail", "bow"] = Field(
        default="thumbnail",
        description="place recognition: 'thumbnail' (zero-mean 40x30 image, cosine) or 'bow' (ORB words, "
        "tf-idf); see bench/reloc.py for recall and cost of both",
    )
    candidates: int = Field(default=3, gt=0, description="keyframes registered against")
    early_accept_inliers: int | None = Field(
        default=150, gt=0, description="stop trying further candidates after a PnP with this many inliers"
    )
    ratio: float = Field(default=0.8, gt=0, le=1, description="Lowe ratio of the 2-NN Hamming matches")
    max_hamming: int = Field(default=64, gt=0)
    ransac_reproj_px: float = Field(default=3.0, gt=0)
    ransac_iterations: int = Field(default=200, gt=0)
    min_inliers: int = Field(default=30, gt=3)
    min_inlier_ratio: float = Field(default=0.25, gt=0, le=1, description="inliers / matches at least")
    icp: bool = Field(
        default=True, description="refine with point-to-plane ICP against the keyframes' points"
    )
    icp_max_corr_m: float = Field(default=0.05, gt=0)
    icp_depth_max: float = Field(
        default=3.0, gt=0, description="ICP uses depth up to this (noise grows as z^2)"
    )
    icp_cols: int = Field(
        default=54, gt=0, description="ICP points of the frame: depth sampled on this many columns"
    )
    icp_iterations: int = Field(default=10, gt=0)
    min_fitness: float = Field(default=0.35, gt=0, le=1, description="ICP: share of points with a match")
    max_rmse_m: float = Field(
        default=0.035, gt=0, description="ICP inlier RMSE at most (includes depth noise)"
    )
    max_icp_shift_m: float = Field(default=0.10, gt=0, description="reject when ICP moves PnP's pose more")
    min_fitness_prior: float = Field(
        default=0.6, gt=0, le=1, description="ICP fitness needed when it starts from the prior (PnP failed)"
    )
    max_prior_jump_m: float = Field(
        default=0.3, gt=0, description="PnP this far from a recent prior: not used"
    )
    prior_max_s: float = Field(default=1.0, ge=0, description="a localized pose this recent is a prior")
    bow_words: int = Field(default=256, gt=1)


class AnchorConfig(BaseModel):
    """Drift correction of the shadow tracker while it covers an outage: ICP of the frame's depth
    against the nearest keyframes' clouds, accepted under a gate, applied part of the way."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    enabled: bool = True
    every: int = Field(default=3, gt=0, description="covered frames between two alignments")
    keyframes: int = Field(default=3, gt=0, description="nearest keyframes whose clouds are the target")
    keyframe_sources: tuple[str, ...] = Field(
        default=("primary", "reloc"), description="keyframes of these sources only (never 'shadow')"
    )
    min_overlap: float = Field(default=0.3, gt=0, le=1, description="a target keyframe sees this much")
    cols: int = Field(default=64, gt=0, description="frame depth sampled on this many columns")
    depth_max: float = Field(default=3.0, gt=0, description="frame depth used up to this (noise ~ z^2)")
    max_corr_m: float = Field(default=0.05, gt=0)
    iterations: int = Field(default=15, gt=0)
    min_fitness: float = Field(default=0.6, gt=0, le=1)
    max_rmse_m: float = Field(default=0.025, gt=0)
    min_constraint: float = Field(
        default=0.02,
        ge=0,
        le=0.34,
        description="translation corrected only along eigenvectors of mean(n n^T) over the matches with "
        "an eigenvalue of at least this (1/3 each: a corner of three planes)",
    )
    max_shift_m: float = Field(
        default=0.03,
        gt=0,
        description="correction allowed right after an anchor (plus what it left, plus the drift since)",
    )
    max_shift_deg: float = Field(default=3.0, gt=0)
    sigma_m: float = Field(
        default=0.002, gt=0, description="position noise of an accepted alignment (sets the Kalman gain)"
    )
    gain: float = Field(default=0.3, gt=0, le=1, description="share of an accepted correction at most")
    max_step_m: float = Field(default=0.005, gt=0, description="camera moved at most this per anchor")
    max_step_deg: float = Field(default=0.3, gt=0)


class LocalizationConfig(BaseModel):
    """The primary source (external poses), the shadow tracker and the hand-over between them."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    shadow: TrackerConfig | None = Field(
        default=None, description="the shadow visual tracker (None: the mapper's pose.tracker settings)"
    )
    anchor_window: int = Field(
        default=5, gt=0, description="frames averaged into T_map_shadow while the primary is trusted"
    )
    jump_m: float = Field(
        default=0.05, gt=0, description="primary disagreeing with the shadow by more: a jump"
    )
    jump_deg: float = Field(default=3.0, gt=0)
    drift_m_per_s: float = Field(
        default=0.004,
        ge=0,
        description="the jump tolerance grows by this per second of outage (shadow drift)",
    )
    max_sigma_m: float | None = Field(
        default=0.10, gt=0, description="primary samples reporting a larger position sigma are not trusted"
    )
    return_frames: int = Field(default=5, gt=0, description="consistent primary frames before hand-back")
    accept_jump_s: float = Field(
        default=3.0,
        gt=0,
        description="a primary offset that stays consistent this long is accepted (re-anchoring, e.g. a "
        "loop closure); shorter jumps are rejected",
    )
    handback: Literal["blend", "snap"] = "blend"
    blend_frames: int = Field(default=30, gt=0, description="frames over which the correction is blended out")
    keyframes: KeyframeConfig = KeyframeConfig()
    reloc: RelocConfig = RelocConfig()
    anchor: AnchorConfig = AnchorConfig()
    keyframes_from_shadow: bool = Field(
        default=False, description="shadow-tracked frames may become keyframes (default: only trusted ones)"
    )
