"""Map-continuous localization: the primary pose source, a shadow tracker beside it, and keyframe
relocalisation, combined so that the map frame never jumps and the map is never reset.

Per frame (``Localizer.estimate``):

1. The shadow tracker (``KLTTracker`` in a frame of its own) tracks the frame. While the primary is
   trusted, ``T_map_shadow`` is re-estimated from the overlap of both (the average over the last
   ``anchor_window`` frames of ``T_map_cam(primary) @ inv(T_shadow_cam)``), so the shadow's prediction
   ``T_map_shadow @ T_shadow_cam`` is the primary pose to within the shadow's drift over a few frames.
   While the shadow covers an outage, every ``anchor.every`` frames its prediction is aligned to the
   keyframes' clouds (``ShadowAnchor``); an alignment that passes the gate moves ``T_map_shadow`` part
   of the way, so the shadow's drift is corrected against the map without a jump.
2. The primary is *trusted* when it has a sample (no timeout: ``ExternalPoses.max_gap``), its reported
   sigma is small enough, and it agrees with the shadow's prediction (``jump_m``, ``jump_deg``): a wrong
   primary pose (a jump) is rejected and the shadow covers for it.
3. Primary not trusted: the shadow's prediction takes over (no jump: it continues from the last trusted
   frame). Shadow lost or blanked too: the frame is registered against the keyframe database
   (``Relocalizer``); an accepted registration re-seeds the shadow tracker and may become a keyframe, so
   the chain extends into unmapped space. Nothing accepted: the frame is *not localized* (``None``).
4. The primary returns: after ``return_frames`` samples consistent with the covering estimate, hand back
   by re-anchoring: the correction ``C = T_covering @ inv(T_primary)`` is blended out over
   ``blend_frames`` (``handback="blend"``) or applied at once and reported (``"snap"``). A primary offset
   that stays consistent for ``accept_jump_s`` (a loop closure) is accepted the same way.

The map is never shifted or reset: every pose the mapper fuses is continuous with the one before."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
from scipy.spatial.transform import Rotation

from .._errors import ConfigError
from .._poses import ExternalPoses, PoseEstimate
from .._tracking import KLTTracker, TrackerConfig
from ..datasets._frame import F64, Frame, Intrinsics
from ._anchor import ShadowAnchor, anchor_correction, anchor_gain
from ._config import LocalizationConfig
from ._keyframes import KeyframeDB, Relocalizer, RelocResult, rotation_deg


class LocState(StrEnum):
    NOMINAL = "nominal"  # the primary is trusted
    OUTAGE = "outage"  # the primary is not trusted; shadow or relocalisation covers
    NOT_LOCALIZED = "not_localized"  # nothing trusted: frames are not fused
    HANDBACK = "handback"  # the primary is back; the correction is being blended out


@dataclass
class LocEvent:
    index: int
    timestamp: float
    kind: str  # takeover | primary_rejected | shadow_lost | shadow_seeded | relocalized | lost | handback
    detail: dict[str, float | str] = field(default_factory=dict)


def pose_delta(A: F64, B: F64) -> tuple[float, float]:
    """Translation (m) and rotation (deg) between two poses."""
    return float(np.linalg.norm(A[:3, 3] - B[:3, 3])), rotation_deg(A[:3, :3].T @ B[:3, :3])


def average_pose(Ts: list[F64]) -> F64:
    """Chordal mean of rotations (SVD projection) and mean translation."""
    M = np.mean([T[:3, :3] for T in Ts], axis=0)
    U, _, Vt = np.linalg.svd(M)
    R = U @ Vt
    if np.linalg.det(R) < 0:
        U[:, -1] *= -1
        R = U @ Vt
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = R, np.mean([T[:3, 3] for T in Ts], axis=0)
    return out


def scale_correction(C: F64, s: float) -> F64:
    """``C`` scaled towards the identity: ``s = 1`` is ``C``, ``s = 0`` the identity."""
    out = np.eye(4)
    out[:3, :3] = Rotation.from_rotvec(Rotation.from_matrix(C[:3, :3]).as_rotvec() * s).as_matrix()
    out[:3, 3] = C[:3, 3] * s
    return out


class Localizer:
    """Primary + shadow tracker + keyframe relocalisation (see the module docstring)."""

    def __init__(
        self,
        K: Intrinsics,
        config: LocalizationConfig | None = None,
        external: ExternalPoses | None = None,
        shadow_blank: Callable[[float], bool] | None = None,
        tracker: TrackerConfig | None = None,
    ) -> None:
        if external is None:
            raise ConfigError("pose_source", "the shadow source needs a primary (external) pose source")
        self.K = K
        self.config = c = config or LocalizationConfig()
        self.external = external
        self.shadow_blank = shadow_blank
        self.shadow = KLTTracker(K, c.shadow or tracker or TrackerConfig())
        self.db = KeyframeDB(K, c.keyframes, c.reloc.bow_words, c.reloc.icp_depth_max)
        self.reloc = Relocalizer(self.db, c.reloc)
        self.anchor = ShadowAnchor(self.db, c.anchor)
        self.state = LocState.NOT_LOCALIZED
        self.source = "none"
        self.confidence = 0.0
        self.T_map_shadow = np.eye(4)
        self._anchors: deque[F64] = deque(maxlen=c.anchor_window)
        self._shadow_live = False
        self._last: F64 | None = None
        self._last_t = 0.0
        self._outage_since = 0.0
        self._return_run = 0
        self._offset: tuple[F64, float] | None = None  # a consistent primary offset and when it began
        self._blend: tuple[F64, int] | None = None  # correction, frames into the blend
        self._unverified_run = 0
        self._covered = 0  # frames the shadow has covered since the outage began or it was seeded
        self._anchored_t = 0.0  # when the shadow was last aligned to the map (or began covering)
        self._anchor_left_m = 0.0  # the part of the last accepted correction not applied yet
        self._shadow_var = 0.0  # position variance of the shadow's prediction (m^2)
        self._var_t = 0.0  # when it was last grown
        self.events: list[LocEvent] = []
        self.reloc_ms: list[float] = []
        self.anchor_ms: list[float] = []
        self.anchor_steps_cm: list[float] = []
        self.corrections_cm: list[float] = []
        self.counts = {
            "primary": 0, "shadow": 0, "reloc": 0, "not_localized": 0, "primary_rejected": 0,
            "primary_timeout": 0, "takeovers": 0, "handbacks": 0, "reloc_attempts": 0, "reloc_accepted": 0,
            "keyframes": 0, "anchor_attempts": 0, "anchor_accepted": 0,
        }  # fmt: skip

    # -- helpers -----------------------------------------------------------------------------------
    def _event(self, frame: Frame, kind: str, **detail: float | str) -> None:
        self.events.append(LocEvent(frame.index, frame.timestamp, kind, dict(detail)))

    def _primary(self, t: float) -> F64 | None:
        P = self.external.pose_at(t)
        if P is None:
            return None
        ms = self.config.max_sigma_m
        sigma = self.external.sigma_at(t)
        if ms is not None and sigma is not None and sigma > ms:
            return None
        return P

    def _seed_shadow(self, frame: Frame, T: F64, by_primary: bool = True) -> None:
        """Restart the shadow tracker at this frame, its frame = the map frame here."""
        self.shadow.reset()
        self.shadow.observe(frame.color, frame.depth, T, frame.index)
        self._anchors.clear()
        self._anchors.append(np.eye(4))
        self.T_map_shadow = np.eye(4)
        self._shadow_live = True
        self._covered, self._anchored_t, self._anchor_left_m = 0, frame.timestamp, 0.0
        self._var_t = frame.timestamp
        self._shadow_var = 0.0 if by_primary else self.config.anchor.sigma_m**2

    def _keyframe(self, frame: Frame, T: F64, source: str, reloc: RelocResult | None = None) -> None:
        kc = self.config.keyframes
        if self.db.needs_keyframe(T, kc.reloc_min_overlap if source == "reloc" else None):
            feats = reloc.features if reloc is not None else None
            self.db.add(frame.index, frame.timestamp, frame.color, frame.depth, T, source, feats)
            self.counts["keyframes"] += 1

    def _tolerance(self, t: float) -> tuple[float, float]:
        c = self.config
        if self.state in (LocState.NOMINAL, LocState.HANDBACK):
            return c.jump_m, c.jump_deg
        dt = max(0.0, t - self._outage_since)
        return c.jump_m + c.drift_m_per_s * dt, c.jump_deg + 0.05 * dt

    def _relocalize(self, frame: Frame) -> RelocResult:
        self.counts["reloc_attempts"] += 1
        recent = self._last is not None and frame.timestamp - self._last_t <= self.config.reloc.prior_max_s
        r = self.reloc.register(frame.color, frame.depth, prior=self._last if recent else None)
        self.reloc_ms.append(r.ms)
        return r

    # -- the per-frame step ------------------------------------------------------------------------
    def estimate(self, frame: Frame) -> PoseEstimate | None:
        c = self.config
        t = frame.timestamp
        blank = self.shadow_blank is not None and self.shadow_blank(t)
        T_sh: F64 | None = None
        sh_inliers = 0
        if blank:
            if self._shadow_live:
                self._event(frame, "shadow_lost", reason="blanked")
            self._shadow_live = False
        elif self._shadow_live:
            r = self.shadow.track(frame.color, frame.depth, frame.index)
            if r.ok and r.T_world_cam is not None:
                T_sh, sh_inliers = r.T_world_cam, r.inliers
            else:
                self._shadow_live = False
                self._event(frame, "shadow_lost", reason="tracking failed")
        pred = self.T_map_shadow @ T_sh if T_sh is not None else None
        P = self._primary(t)

        if self._last is None:  # first frame: the primary anchors the map
            if P is None:
                return self._lost(frame, "no primary pose to start from")
            return self._trusted(frame, P, T_sh, blank, sh_inliers)

        if self.state in (LocState.NOMINAL, LocState.HANDBACK):
            if P is not None:
                cand = P if self._blend is None else scale_correction(self._blend[0], self._blend_s()) @ P
                ref = pred
                if ref is None:  # no shadow witness: bound the motion since the last frame instead
                    dm, dd = pose_delta(cand, self._last)
                    dt = max(1e-3, t - self._last_t)
                    ok = dm <= c.jump_m + 1.5 * dt and dd <= c.jump_deg + 90.0 * dt
                else:
                    dm, dd = pose_delta(cand, ref)
                    ok = dm <= c.jump_m and dd <= c.jump_deg
                if ok:
                    return self._trusted(frame, cand, T_sh, blank, sh_inliers)
                self.counts["primary_rejected"] += 1
                self._event(frame, "primary_rejected", jump_cm=round(100 * dm, 2), jump_deg=round(dd, 2))
            else:
                self.counts["primary_timeout"] += 1
            # take over
            self.state, self._outage_since, self._return_run, self._offset = LocState.OUTAGE, t, 0, None
            self._blend = None
            self._covered, self._anchored_t, self._anchor_left_m = 0, t, 0.0
            self._shadow_var, self._var_t = 0.0, t
            self.counts["takeovers"] += 1
            self._event(frame, "takeover", reason="jump" if P is not None else "no primary")
            return self._covering(frame, pred, P, T_sh, blank, sh_inliers)
        if P is None:
            self.counts["primary_timeout"] += 1
        return self._covering(frame, pred, P, T_sh, blank, sh_inliers)

    def _blend_s(self) -> float:
        assert self._blend is not None
        return max(0.0, 1.0 - self._blend[1] / self.config.blend_frames)

    def _trusted(self, frame: Frame, T: F64, T_sh: F64 | None, blank: bool, sh_inl: int) -> PoseEstimate:
        """The primary (re-anchored while blending) gives this frame's pose."""
        state = LocState.NOMINAL
        if self._blend is not None:
            C, k = self._blend
            self._blend = None if k + 1 >= self.config.blend_frames else (C, k + 1)
            state = LocState.HANDBACK if self._blend is not None else LocState.NOMINAL
        self.state = state
        if T_sh is not None:
            self._anchors.append(T @ np.linalg.inv(T_sh))
            self.T_map_shadow = average_pose(list(self._anchors))
        elif not blank:
            self._seed_shadow(frame, T)
            self._event(frame, "shadow_seeded", by="primary")
        self._keyframe(frame, T, "primary")
        return self._out(frame, T, "external", 1.0, sh_inl)

    def _covering(
        self, frame: Frame, pred: F64 | None, P: F64 | None, T_sh: F64 | None, blank: bool, sh_inl: int
    ) -> PoseEstimate | None:
        """Outage: the shadow's prediction, else a relocalisation; hand back when the primary returns."""
        c = self.config
        t = frame.timestamp
        T, src, conf = pred, "shadow", 0.0
        rr: RelocResult | None = None
        if T is not None:
            conf = min(1.0, sh_inl / 150.0) * math.exp(-(t - self._outage_since) / 60.0)
            T = self._anchored(frame, T)
        else:
            rr = self._relocalize(frame)
            if rr.accepted and rr.T_world_cam is not None:
                T, src, conf = rr.T_world_cam, "reloc", rr.confidence
                self.counts["reloc_accepted"] += 1
                if self.state is LocState.NOT_LOCALIZED:
                    self._event(frame, "relocalized", keyframe=int(rr.keyframe or 0), inliers=rr.inliers)
                if not blank:
                    self._seed_shadow(frame, T, by_primary=False)
                    self._event(frame, "shadow_seeded", by="reloc")
        if T is None:
            if P is not None:  # primary alone, no witness: accept it once it has been steady for a while
                self._unverified_run += 1
                if self._unverified_run >= c.return_frames:
                    self._event(frame, "handback", correction_cm=0.0, verified="no")
                    self.counts["handbacks"] += 1
                    self.state, self._unverified_run = LocState.NOMINAL, 0
                    return self._trusted(frame, P, None, blank, sh_inl)
            return self._lost(frame, "" if rr is None else rr.reason)
        self._unverified_run = 0
        self.state = LocState.OUTAGE
        if P is not None:
            tm, td = self._tolerance(t)
            dm, dd = pose_delta(P, T)
            C = T @ np.linalg.inv(P)
            if dm <= tm and dd <= td:
                self._return_run += 1
                self._offset = None
            else:
                self._return_run = 0
                if self._offset is None or max(*map(abs, pose_delta(C, self._offset[0]))) > 0.02:
                    self._offset = (C, t)
                elif t - self._offset[1] >= c.accept_jump_s:
                    self._event(frame, "primary_reanchored", offset_cm=round(100 * dm, 2))
                    return self._handback(frame, P, C, T_sh, blank, sh_inl)
            if self._return_run >= c.return_frames:
                return self._handback(frame, P, C, T_sh, blank, sh_inl)
        if src == "reloc":
            self._keyframe(frame, T, "reloc", rr)
        elif c.keyframes_from_shadow:
            self._keyframe(frame, T, "shadow")
        return self._out(frame, T, src, conf, sh_inl)

    def _anchored(self, frame: Frame, pred: F64) -> F64:
        """The shadow's prediction, aligned to the map every ``anchor.every`` covered frames."""
        c = self.config
        self._covered += 1
        if not c.anchor.enabled or self._covered % c.anchor.every:
            return pred
        self.counts["anchor_attempts"] += 1
        self._shadow_var += (c.drift_m_per_s * max(0.0, frame.timestamp - self._var_t)) ** 2
        self._var_t = frame.timestamp
        dt = max(0.0, frame.timestamp - self._anchored_t)
        slack = c.anchor.max_shift_m + self._anchor_left_m + c.drift_m_per_s * dt
        r = self.anchor.register(frame.depth, pred, slack)
        self.anchor_ms.append(r.ms)
        if not r.accepted or r.T_world_cam is None:
            return pred
        S, share = anchor_correction(pred, r.T_world_cam, c.anchor, anchor_gain(self._shadow_var, c.anchor))
        self._anchor_left_m = (1.0 - share) * r.shift_m
        self._shadow_var *= 1.0 - share
        self.T_map_shadow = S @ self.T_map_shadow
        # the samples averaged into T_map_shadow at the hand-back move with it (else the stale ones
        # would pull the prediction back by the drift just corrected)
        self._anchors = deque((S @ A for A in self._anchors), maxlen=self._anchors.maxlen)
        self.counts["anchor_accepted"] += 1
        self._anchored_t = frame.timestamp
        out: F64 = S @ pred
        self.anchor_steps_cm.append(100 * float(np.linalg.norm(out[:3, 3] - pred[:3, 3])))
        return out

    def _handback(
        self, frame: Frame, P: F64, C: F64, T_sh: F64 | None, blank: bool, sh_inl: int
    ) -> PoseEstimate:
        dm, dd = pose_delta(C @ P, P)  # how far the camera moves if snapped
        self.corrections_cm.append(100 * dm)
        self.counts["handbacks"] += 1
        mode = self.config.handback
        self._event(
            frame, "handback", correction_cm=round(100 * dm, 3), correction_deg=round(dd, 3), mode=mode
        )
        self._return_run, self._offset = 0, None
        self._blend = (C, 0) if mode == "blend" else None
        return self._trusted(frame, C @ P if mode == "blend" else P, T_sh, blank, sh_inl)

    def _lost(self, frame: Frame, reason: str) -> PoseEstimate | None:
        if self.state is not LocState.NOT_LOCALIZED:
            self._event(frame, "lost", reason=reason)
        self.state = LocState.NOT_LOCALIZED
        self.source, self.confidence = "none", 0.0
        self.counts["not_localized"] += 1
        return None

    def _out(self, frame: Frame, T: F64, src: str, conf: float, sh_inl: int) -> PoseEstimate:
        self._last, self._last_t = T, frame.timestamp
        self.source, self.confidence = src, conf
        self.counts["primary" if src == "external" else src] += 1
        return PoseEstimate(
            T_world_cam=T, source=src, inliers=sh_inl, confidence=conf, state=self.state.value
        )  # type: ignore[arg-type]
