"""``sim://outdoor_small`` through the appliance loop into the ``illumination`` estimator."""

from appliance import config as config_module
from appliance.daemon import Appliance
from appliance.estimator import Status
from simulator.outdoor import write_sequence

CONFIG = """
[site]
latitude = 57.0488
longitude = 9.9217
[loop]
rate_hz = 10.0
[devices.cam]
url = "sim://outdoor_small?fps=5&seed=3"
[estimators.light]
type = "illumination"
camera = "cam"
rate_hz = 5.0
scene = "{scene}"
samples = 60
"""


def test_live_simulated_site_feeds_the_estimator(tmp_path):
    write_sequence(tmp_path, 1, scenario="outdoor_small")
    config = config_module.loads(CONFIG.format(scene=tmp_path / "scene.toml"), source="test")
    with Appliance(config) as appliance:
        appliance.devices["cam"].read(timeout=10.0)
        appliance.run(duration=1.5)
        runner = appliance.loop.runners[0]
        result = runner.last_result
    assert runner.errors == 0, runner.last_error
    assert result is not None and result.status in (Status.VALID, Status.NOT_VISIBLE)
    assert set(result.extra["light"]) == {"frame", "sun_direction", "direct_rgb", "ambient_rgb", "valid"}
    assert 0.0 <= result.values["sun_azimuth_deg"] <= 360.0
