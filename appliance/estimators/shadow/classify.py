"""The whole per-frame pipeline: foreground -> candidates -> regions -> correlation (Javed) ->
reject class decided by CS (enhanced) -> optional post-processing. Output is a CDnet label image.

Methods: ``javed`` (paper section 2.1, correlation threshold only) and ``enhanced`` (figure 4:
correlation <= k*threshold object, >= threshold shadow, in between CS decides).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from appliance.errors import ConfigError
from appliance.estimators.shadow import BACKGROUND, OBJECT, SHADOW
from appliance.estimators.shadow.enhance import PostConfig, postprocess, skylight_test, sun_side_test
from appliance.estimators.shadow.foreground import Foreground, ForegroundConfig
from appliance.estimators.shadow.javed import JavedConfig, candidates, region_correlation, segment_regions
from appliance.estimators.shadow.physics import PhysicsConfig, SimilarityFeature

METHODS = ("javed", "enhanced")


@dataclass(frozen=True, slots=True)
class ShadowConfig:
    """``corr_threshold``: a region whose gradient-direction correlation exceeds it is cast
    shadow; ``reject_k``: the reject class is (k*threshold, threshold); ``cs_threshold``: a
    rejected region with CS above it is object."""

    method: str = "enhanced"
    corr_threshold: float = 0.5
    reject_k: float = 0.5
    cs_threshold: float = 30.0
    foreground: ForegroundConfig = field(default_factory=ForegroundConfig)
    javed: JavedConfig = field(default_factory=JavedConfig)
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    post: PostConfig = field(default_factory=PostConfig)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ConfigError(f"shadow method {self.method!r} is not one of {METHODS}")
        if not 0.0 <= self.reject_k <= 1.0:
            raise ConfigError(f"shadow reject_k {self.reject_k} is not in [0, 1]")


def _same_kind(key: str, current: Any, value: Any) -> Any:
    """``value`` for a setting now ``current``, refused when of another kind (a word for a
    number, a number for a switch)."""
    if current is None or value is None:
        return value
    if isinstance(current, bool):
        ok = isinstance(value, bool)
    elif isinstance(current, int | float):
        ok = isinstance(value, int | float) and not isinstance(value, bool) and \
            math.isfinite(value) and (isinstance(value, int) or isinstance(current, float))
    else:
        ok = isinstance(value, type(current))
    if not ok:
        raise ConfigError(f"--set {key}={value!r}: expected {type(current).__name__} like "
                          f"{current!r}")
    return value


def with_overrides(config: ShadowConfig, overrides: dict[str, Any]) -> ShadowConfig:
    """``{"javed.sigma": 10, "method": "javed"}`` -> a new config (dotted keys for sub-configs)."""
    top: dict[str, Any] = {}
    subs: dict[str, dict[str, Any]] = {}
    for key, value in overrides.items():
        if "." in key:
            part, name = key.split(".", 1)
            current = getattr(getattr(config, part, None), name, None)
            subs.setdefault(part, {})[name] = _same_kind(key, current, value)
        else:
            top[key] = _same_kind(key, getattr(config, key, None), value)
    try:
        for part, values in subs.items():
            top[part] = replace(getattr(config, part), **values)
        return replace(config, **top)
    except (TypeError, AttributeError) as exc:
        raise ConfigError(f"shadow configuration: {exc}") from exc


@dataclass(slots=True)
class FrameResult:
    labels: np.ndarray  # CDnet codes
    regions: np.ndarray  # candidate region labels (0 = none)
    correlation: np.ndarray  # per region
    similarity: np.ndarray | None  # CS per region (enhanced)
    background: np.ndarray


class ShadowSegmenter:
    """Feed frames in order; ``segment`` returns the labels of each."""

    def __init__(self, config: ShadowConfig = ShadowConfig()) -> None:
        self.config = config
        self.foreground = Foreground(config.foreground)
        self.similarity = SimilarityFeature(config.physics)

    def segment(self, frame: np.ndarray) -> np.ndarray:
        return self.process(frame).labels

    def process(self, frame: np.ndarray) -> FrameResult:
        fg, background = self.foreground.apply(frame)
        return self.classify(frame, fg, background)

    def classify(self, frame: np.ndarray, fg: np.ndarray, background: np.ndarray) -> FrameResult:
        """Label one frame given its foreground mask and the background image (float BGR)."""
        cfg = self.config
        cand = candidates(frame, background, fg, cfg.javed)
        regions = segment_regions(frame, cand, cfg.javed, background)
        corr = region_correlation(frame, background, regions, cfg.javed)
        is_shadow = corr > cfg.corr_threshold
        cs = None
        if cfg.method == "enhanced":
            self.similarity.observe(frame, background, fg)
            reject = (corr > cfg.reject_k * cfg.corr_threshold) & ~is_shadow
            if reject[1:].any():
                cs = self.similarity.per_region(frame, background, fg, regions, reject)
                is_shadow = is_shadow | (reject & (cs <= cfg.cs_threshold))
        is_shadow[0] = False
        if cfg.post.skylight_test:
            is_shadow = skylight_test(frame, background, regions, is_shadow, cfg.post.skylight_tolerance)
        labels = np.full(fg.shape, BACKGROUND, np.uint8)
        labels[fg] = OBJECT
        if cfg.post.shadow_direction_deg is not None:
            labels[is_shadow[regions]] = SHADOW
            is_shadow = sun_side_test(labels, regions, is_shadow, cfg.post.shadow_direction_deg,
                                      cfg.post.sun_margin)
            labels[fg] = OBJECT
        labels[is_shadow[regions]] = SHADOW
        labels = postprocess(labels, cfg.post)
        return FrameResult(labels, regions, corr, cs, background)
