"""The egomotion bench's --set: dotted OdometryParams settings, refused by name when wrong."""

import pytest

from appliance.errors import ConfigError
from appliance.estimators.egomotion.odometry import OdometryParams
from appliance.harness.bench.egomotion import with_settings


def test_dotted_settings_replace_nested_params():
    params = with_settings(OdometryParams(), ["ransac.gate=False", "window.size=5", "scaling=False"])
    assert params.ransac.gate is False and params.window.size == 5 and params.scaling is False
    assert params.features == OdometryParams().features


@pytest.mark.parametrize(("setting", "message"), [("ransac.gat=1", "no 'gat'"),
                                                  ("window.size=five", "not a Python literal")])
def test_bad_settings_are_refused_by_name(setting, message):
    with pytest.raises(ConfigError, match=message):
        with_settings(OdometryParams(), [setting])
