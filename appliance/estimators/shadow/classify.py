"""The whole per-frame pipeline: foreground -> candidates -> regions -> correlation (Javed) ->
reject class decided by CS (enhanced) -> optional post-processing. Output is a CDnet label image.

Methods: ``javed`` (paper section 2.1, correlation threshold only) and ``enhanced`` (figure 4:
correlation <= k*threshold object, >= threshold shadow, in between CS decides).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np

from appliance.errors import ConfigError
from appliance.estimators.shadow import BACKGROUND, OBJECT, SHADOW
from appliance.estimators.shadow.consistency import ConsistencyConfig, ShadowRatio, consistency_test
from appliance.estimators.shadow.consistency import warm_up as consistency_warm_up
from appliance.estimators.shadow.enhance import (
    LightConfig,
    PostConfig,
    postprocess,
    ratio_distance,
    region_ratios,
    skylight_test,
    sun_side_test,
)
from appliance.estimators.shadow.foreground import Foreground, ForegroundConfig
from appliance.estimators.shadow.javed import JavedConfig, candidates, region_correlation, segment_regions
from appliance.estimators.shadow.light import Light
from appliance.estimators.shadow.physics import PhysicsConfig, SimilarityFeature
from appliance.estimators.shadow.ratio import PixelEvidence, RatioConfig, RatioModel
from appliance.estimators.shadow.scale import at_width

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
    light: LightConfig = field(default_factory=LightConfig)
    consistency: ConsistencyConfig = field(default_factory=ConsistencyConfig)
    ratio: RatioConfig = field(default_factory=RatioConfig)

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


@dataclass(frozen=True, slots=True)
class Ahead:
    """A frame's stages found ahead of its classification (``ShadowSegmenter.ahead``)."""

    fg: np.ndarray  # bool, the foreground
    background: np.ndarray  # float32 BGR
    evidence: PixelEvidence | None  # the ratio model's (None: the model is off)
    regions: np.ndarray | None = None  # candidate regions (None: the region tests do not run)
    correlation: np.ndarray | None = None  # per region


class ShadowSegmenter:
    """Feed frames in order; ``segment`` returns the labels of each. ``config`` is written for a
    frame ``scale.NOMINAL_WIDTH`` px wide; ``sized`` is it scaled to the first frame's width."""

    def __init__(self, config: ShadowConfig = ShadowConfig()) -> None:
        self.config = config
        self.sized: ShadowConfig | None = None
        self.foreground: Foreground | None = None
        self.similarity = SimilarityFeature(config.physics)
        self._ratios: deque[np.ndarray] = deque(maxlen=20 * config.light.learn_regions)
        self.shadow_ratio = ShadowRatio(config.consistency)
        self.ratio_model = RatioModel(config.ratio)
        # stage name -> label image after that stage, for the last frame (None: not kept)
        self.trace: dict[str, np.ndarray] | None = None
        if config.consistency.on:
            consistency_warm_up()

    def _size_to(self, width: int) -> ShadowConfig:
        if self.sized is None:
            self.sized = at_width(self.config, width)
            self.similarity.config = self.sized.physics
        return self.sized

    def segment(self, frame: np.ndarray, light: Light | None = None) -> np.ndarray:
        return self.process(frame, light).labels

    def process(self, frame: np.ndarray, light: Light | None = None) -> FrameResult:
        fg, background = self.foreground_of(frame)
        return self.classify(frame, fg, background, light)

    def foreground_of(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The next frame's foreground mask and background image (float BGR), ``process``'s
        first stage."""
        cfg = self._size_to(frame.shape[1])
        if self.foreground is None:
            self.foreground = Foreground(cfg.foreground)
        return self.foreground.apply(frame)

    def ahead(self, frame: np.ndarray, light: Light | None = None,
              found: tuple[np.ndarray, np.ndarray] | None = None) -> Ahead:
        """The next frame's stages that do not depend on the labels of the frames before it,
        so they may run ahead of ``classify`` (each from one thread, frames in order): the
        foreground (or ``found``, this frame's ``foreground_of``), its colour regions and their
        correlation, and the ratio model's shadow-like pixels."""
        fg, background = self.foreground_of(frame) if found is None else found
        cfg = self._size_to(frame.shape[1])
        evidence = regions = corr = None
        if cfg.ratio.on:
            evidence = self.ratio_model.pixel_evidence(frame, background, fg,
                                                       light.ratio if light else None)
        if not (cfg.ratio.on and cfg.ratio.mode == "physical"):
            regions, corr = self._regions(frame, fg, background)
        return Ahead(fg, background, evidence, regions, corr)

    def _regions(self, frame: np.ndarray, fg: np.ndarray,
                 background: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The candidate regions (labels, 0 = none) and their gradient correlation (Javed)."""
        cfg = self._size_to(frame.shape[1])
        cand = candidates(frame, background, fg, cfg.javed)
        regions = segment_regions(frame, cand, cfg.javed, background)
        return regions, region_correlation(frame, background, regions, cfg.javed)

    def classify(self, frame: np.ndarray, fg: np.ndarray, background: np.ndarray,
                 light: Light | None = None, ahead: Ahead | None = None) -> FrameResult:
        """Label one frame given its foreground mask, the background image (float BGR), what
        the light says about shadows in it (see ``light.py``) and, when found ahead, its
        stages that need no labels (``ahead``, of this very frame)."""
        cfg = self._size_to(frame.shape[1])
        evidence = ahead.evidence if ahead is not None else None
        if cfg.ratio.on and cfg.ratio.mode == "physical":
            return self._physical(frame, fg, background, light, evidence)
        if ahead is not None and ahead.regions is not None and ahead.correlation is not None:
            regions, corr = ahead.regions, ahead.correlation
        else:
            regions, corr = self._regions(frame, fg, background)
        is_shadow = corr > cfg.corr_threshold
        self._keep("correlation", fg, regions, is_shadow)
        cs = None
        if cfg.method == "enhanced":
            self.similarity.observe(frame, background, fg)
            reject = (corr > cfg.reject_k * cfg.corr_threshold) & ~is_shadow
            if reject[1:].any():
                cs = self.similarity.per_region(frame, background, fg, regions, reject)
                is_shadow = is_shadow | (reject & (cs <= cfg.cs_threshold))
        is_shadow[0] = False
        self._keep("similarity", fg, regions, is_shadow)
        if cfg.post.skylight_test:
            is_shadow = skylight_test(frame, background, regions, is_shadow, cfg.post.skylight_tolerance)
            self._keep("skylight", fg, regions, is_shadow)
        if cfg.consistency.on and is_shadow[1:].any():
            is_shadow = consistency_test(frame, background, fg, regions, is_shadow, self.shadow_ratio,
                                         cfg.javed.min_region)
        self._keep("consistency", fg, regions, is_shadow)
        ratio = light.ratio if light is not None else None
        if ratio is None and cfg.light.learn:
            ratio = self._learnt_ratio(frame, background, regions, is_shadow)
        if ratio is not None:
            is_shadow = self._ratio_tests(frame, background, regions, corr, is_shadow, ratio)
        direction = cfg.post.shadow_direction_deg
        if light is not None and light.direction_deg is not None:
            direction = light.direction_deg
        if direction is not None:
            is_shadow = sun_side_test(_label_image(fg, regions, is_shadow), regions, is_shadow, direction,
                                      cfg.post.sun_margin)
        labels = _label_image(fg, regions, is_shadow)
        self._keep("regions", labels=labels)
        if cfg.ratio.on:
            labels = self.ratio_model.relabel(frame, background, labels, light.ratio if light else None,
                                              direction, evidence)
            self._keep("ratio", labels=labels)
        labels = postprocess(labels, cfg.post)
        self._keep("post", labels=labels)
        return FrameResult(labels, regions, corr, cs, background)

    def _physical(self, frame: np.ndarray, fg: np.ndarray, background: np.ndarray,
                  light: Light | None, evidence: PixelEvidence | None = None) -> FrameResult:
        """The ratio model alone (``ratio.mode = "physical"``): the region tests do not run;
        every foreground pixel is object until the ratio and the split say shadow."""
        cfg = self._size_to(frame.shape[1])
        direction = cfg.post.shadow_direction_deg
        if light is not None and light.direction_deg is not None:
            direction = light.direction_deg
        labels = np.where(fg, OBJECT, BACKGROUND).astype(np.uint8)
        labels = self.ratio_model.relabel(frame, background, labels, light.ratio if light else None,
                                          direction, evidence)
        self._keep("ratio", labels=labels)
        labels = postprocess(labels, cfg.post)
        self._keep("post", labels=labels)
        return FrameResult(labels, np.zeros(fg.shape, np.int32), np.zeros(1), None, background)

    def _keep(self, stage: str, fg: np.ndarray | None = None, regions: np.ndarray | None = None,
              is_shadow: np.ndarray | None = None, labels: np.ndarray | None = None) -> None:
        """Keep the labels as they stand after ``stage`` when tracing (``trace`` not None)."""
        if self.trace is None:
            return
        if labels is None:
            assert fg is not None and regions is not None and is_shadow is not None
            labels = _label_image(fg, regions, is_shadow)
        self.trace[stage] = labels

    def _learnt_ratio(self, frame: np.ndarray, background: np.ndarray, regions: np.ndarray,
                      is_shadow: np.ndarray) -> tuple[float, float, float] | None:
        """The median ratio of the regions labelled shadow so far (each at least twice
        ``min_region`` px), once ``learn_regions`` have been seen; None before."""
        cfg = self._size_to(frame.shape[1])
        means, n = region_ratios(frame, background, regions)
        big = is_shadow & (n >= 2 * cfg.javed.min_region)
        self._ratios.extend(np.log(np.maximum(means[big], 1e-3)))
        if len(self._ratios) < cfg.light.learn_regions:
            return None
        b, g, r = np.exp(np.median(np.asarray(self._ratios), axis=0))
        return (float(b), float(g), float(r))

    def _ratio_tests(self, frame: np.ndarray, background: np.ndarray, regions: np.ndarray,
                     corr: np.ndarray, is_shadow: np.ndarray,
                     expected: tuple[float, float, float]) -> np.ndarray:
        lc = self.config.light
        if lc.reject_distance is None and lc.accept_distance is None:
            return is_shadow
        distance = ratio_distance(frame, background, regions, expected)
        if lc.reject_distance is not None:
            is_shadow = is_shadow & ~(distance > lc.reject_distance)
        if lc.accept_distance is not None:
            is_shadow = is_shadow | ((distance < lc.accept_distance) & (corr > lc.accept_corr_min))
        is_shadow[0] = False
        return is_shadow


def _label_image(fg: np.ndarray, regions: np.ndarray, is_shadow: np.ndarray) -> np.ndarray:
    """CDnet codes: foreground object, the regions decided shadow shadow, the rest background
    (set inside the foreground's box only: regions lie inside the foreground)."""
    labels = np.full(fg.shape, BACKGROUND, np.uint8)
    x, y, w, h = cv2.boundingRect(fg.view(np.uint8))
    if w and h:
        box = (slice(y, y + h), slice(x, x + w))
        sub = np.where(fg[box], OBJECT, BACKGROUND).astype(np.uint8)
        sub[is_shadow[regions[box]]] = SHADOW
        labels[box] = sub
    return labels
