"""The soak machinery on a short simulated run (the long soak is a benchmark, not a test)."""

from __future__ import annotations

from appliance import config as config_module
from appliance.soak import soak

CONFIG = """
[loop]
rate_hz = 10
[devices.cam]
url = "sim://testcard?fps=10"
[estimators.scene_stats]
camera = "cam"
"""


def test_soak_reports_growth_drift_and_counts():
    figures = soak(config_module.loads(CONFIG), hours=120 / 3600, sample_minutes=0.5)
    assert figures["ticks"] == 1200
    assert len(figures["windows"]) >= 4
    assert figures["estimator_errors"] == 0 and figures["overruns"] == 0
    assert figures["rss_end_mb"] > 0 and "tick_drift_pct" in figures
