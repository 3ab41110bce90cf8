"""The confidence model tells a fit on the pupil from one slipped onto the iris or on skin, and
does not change much when the image's gain and offset do. (A fit locked on the whole iris is
concentric with the pupil, so by the 5 px centre criterion it is a hit, not a wrong fit.)"""

import numpy as np
import pytest

from appliance.estimators.eye import confidence as confidence_model
from appliance.estimators.eye.ellipse import Ellipse
from appliance.estimators.eye.image import prepare
from appliance.estimators.eye.template import Template
from simulator.eye import EyeScene
from simulator.scenario import load_scenario


def _confidence(image: np.ndarray, ellipse: Ellipse) -> float:
    prep = prepare(image)
    template = Template(prep.smooth, n=300)
    mp, mb = template.contrast(ellipse.vector())
    return confidence_model.confidence(confidence_model.features(ellipse, prep, mp, mb, template))


@pytest.fixture(scope="module")
def frame():
    scene = EyeScene(load_scenario("eye"), seed=3)
    t = 0.1
    truth = scene.truth(t)
    assert truth["visible"] > 0.9
    pupil = Ellipse(truth["cx"], truth["cy"], truth["axis1"] / 2, truth["axis2"] / 2,
                    np.radians(truth["angle_deg"]))
    return scene.render(t, 1), pupil, scene.iris_r / scene.pupil_r


def test_pupil_fit_is_confident_and_wrong_fits_are_not(frame):
    image, pupil, _ = frame
    iris = Ellipse(pupil.cx + 1.6 * pupil.a, pupil.cy, pupil.a, pupil.b, pupil.theta)  # on the iris ring
    skin = Ellipse(15.0, 15.0, pupil.a, pupil.a, 0.0)
    right = _confidence(image, pupil)
    assert right > 0.8
    assert _confidence(image, iris) < 0.5 < right
    assert _confidence(image, skin) < 0.2


def test_confidence_ignores_gain_and_offset(frame):
    image, pupil, _ = frame
    dimmer = np.clip(image.astype(np.float32) * 0.6 + 20, 0, 255).astype(np.uint8)
    assert _confidence(dimmer, pupil) == pytest.approx(_confidence(image, pupil), abs=0.1)
