"""The ghost test: the place an object left is background; an object that is there is not."""

import numpy as np
import pytest

from appliance.errors import ConfigError
from appliance.estimators.shadow.foreground import Foreground, ForegroundConfig
from appliance.estimators.shadow.ghosts import ghost_mask

from .conftest import textured_background

CAR = (slice(30, 60), slice(50, 90))  # where a parked car stands


def _ground() -> np.ndarray:
    return textured_background(96, 160, cell=16)


def _with_car(ground: np.ndarray) -> np.ndarray:
    out = ground.copy()
    out[CAR] = (40.0, 45.0, 60.0)  # a dark car body, BGR
    return out


def _car_mask() -> np.ndarray:
    mask = np.zeros((96, 160), np.uint8)
    mask[CAR] = 255
    return mask


def test_the_place_an_object_left_is_a_ghost():
    ground = _ground()
    ghosts = ghost_mask(ground.astype(np.uint8), _with_car(ground), _car_mask(), 0.7)
    assert ghosts is not None
    assert (ghosts[CAR] == 255).mean() > 0.99
    assert not ghosts[_car_mask() == 0].any()


def test_an_object_that_is_there_is_not_a_ghost():
    ground = _ground()
    assert ghost_mask(_with_car(ground).astype(np.uint8), ground, _car_mask(), 0.7) is None


def test_an_empty_mask_has_no_ghosts():
    ground = _ground()
    assert ghost_mask(ground.astype(np.uint8), ground, np.zeros((96, 160), np.uint8), 0.7) is None


def _frames(parked: int, gone: int, arrives: int | None = None, seed: int = 0):
    """The car parked from the first frame for ``parked`` frames, then gone for ``gone`` frames
    (with ``arrives``: the empty scene first, the car standing from that frame on)."""
    ground = _ground()
    rng = np.random.default_rng(seed)
    for index in range(parked + gone):
        there = index >= arrives if arrives is not None else index < parked
        frame = (_with_car(ground) if there else ground) + rng.normal(0, 2.0, ground.shape)
        yield np.clip(frame, 0, 255).astype(np.uint8)


SLOW = {"subtractor": "knn", "history": 60, "slow_rate": 0.05, "slow_threshold": 900.0, "slow_warmup": 20}


def _last_share(config: ForegroundConfig, frames) -> float:
    model = Foreground(config)
    for frame in frames:
        fg, _ = model.apply(frame)
    return float(fg[CAR].mean())


@pytest.mark.parametrize("standing_only", [False, True])
def test_the_slow_background_forgets_a_car_that_left_with_the_ghost_test(standing_only):
    plain = _last_share(ForegroundConfig(**SLOW), _frames(60, 150))
    assert plain > 0.5  # learnt during the warm-up, the car's place stays a standing object
    config = ForegroundConfig(**SLOW, ghost_edges=0.7, ghost_standing_only=standing_only)
    assert _last_share(config, _frames(60, 150)) < 0.05


@pytest.mark.parametrize("standing_only", [False, True])
def test_a_car_that_arrives_and_stands_stays_foreground_with_the_ghost_test(standing_only):
    config = ForegroundConfig(**SLOW, ghost_edges=0.7, ghost_standing_only=standing_only)
    assert _last_share(config, _frames(60, 150, arrives=40)) > 0.95


def test_standing_only_leaves_the_subtractors_own_ghost_alone():
    """Right after the car leaves the subtractor still holds it: its place is the subtractor's
    foreground, which only the full test drops."""
    full = _last_share(ForegroundConfig(**SLOW, ghost_edges=0.7), _frames(60, 4))
    only = ForegroundConfig(**SLOW, ghost_edges=0.7, ghost_standing_only=True)
    standing = _last_share(only, _frames(60, 4))
    assert full < 0.05
    assert standing > 0.9


def test_a_ghost_ratio_must_be_positive():
    with pytest.raises(ConfigError, match="ghost_edges"):
        Foreground(ForegroundConfig(**SLOW, ghost_edges=0.0))
