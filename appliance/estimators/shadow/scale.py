"""Settings that depend on the frame's size, scaled to it.

Pixel lengths, areas and per-pixel gradients in ``ShadowConfig`` are written for a frame
``NOMINAL_WIDTH`` px wide (QVGA, a unit like "per 320 px", not any one video's size); a frame
``W`` px wide scales lengths by ``s = W / NOMINAL_WIDTH``, areas by ``s^2`` and gradient
thresholds (DN/px: the same edge spread over more pixels) by ``1 / s``.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from appliance.estimators.shadow.classify import ShadowConfig

NOMINAL_WIDTH = 320


def odd(value: float) -> int:
    """An odd kernel size for ``value`` px (the odd number in [value - 1, value + 1)); 0 stays 0."""
    if value <= 0:
        return 0
    return 2 * math.floor(value / 2) + 1


def at_width(config: ShadowConfig, width: int) -> ShadowConfig:
    """``config`` with every size-dependent setting scaled to a frame ``width`` px wide."""
    s = width / NOMINAL_WIDTH
    area = s * s
    javed = replace(config.javed, min_region=max(1, round(config.javed.min_region * area)),
                    gradient_min=config.javed.gradient_min / s,
                    frame_gradient_min=config.javed.frame_gradient_min / s)
    physics = replace(config.physics, margin=max(1, round(config.physics.margin * s)),
                      edge_dilate=max(0, round(config.physics.edge_dilate * s)),
                      min_pixels=max(1, round(config.physics.min_pixels * area)))
    post = replace(config.post, smooth=odd(config.post.smooth * s) if config.post.smooth > 1 else 0,
                   speckle_min=round(config.post.speckle_min * area),
                   sun_margin=config.post.sun_margin * s)
    median = config.foreground.median
    foreground = replace(config.foreground, median=odd(median * s) if median > 1 else 0)
    return replace(config, javed=javed, physics=physics, post=post, foreground=foreground)
