"""Estimators that read another estimator's results: config checks and ordering, the loop hands
the latest Result over within the same tick."""

from __future__ import annotations

from collections.abc import Mapping

import pytest

from appliance import config as config_module
from appliance.clock import SimClock
from appliance.errors import ConfigError
from appliance.estimator import Estimator, EstimatorContext, OutputSpec, Result
from appliance.loop import EstimatorRunner, Loop
from drivers.samples import DeviceKind
from tests.appliance.test_loop import FakeCamera

BASE = """
[loop]
rate_hz = 10
[devices.cam]
url = "sim://surveillance?seed=1"
[estimators.shadow]
camera = "cam"
{light}
[estimators.sun]
type = "illumination"
camera = "cam"
scene = "builtin:outdoor_site"
[estimators.stats]
type = "scene_stats"
camera = "cam"
"""


def test_config_orders_an_estimator_after_the_one_whose_results_it_reads():
    config = config_module.loads(BASE.format(light='light = "sun"'))
    assert config.estimators["shadow"].results == {"light": "sun"}
    names = list(config.estimators)
    assert names.index("sun") < names.index("shadow")
    plain = config_module.loads(BASE.format(light=""))
    assert next(iter(plain.estimators)) == "shadow" and plain.estimators["shadow"].results == {}
    assert 'light = "sun"' in config_module.describe_config(config)


@pytest.mark.parametrize(("light", "problem"), [
    ('light = "nowhere"', "estimators.shadow.light: no estimator 'nowhere'"),
    ('light = "stats"', "estimator 'stats' is a scene_stats, shadow reads a illumination"),
    ("light = 3", "estimators.shadow.light: 3 is not the name of an estimator"),
])
def test_config_names_a_bad_result_input(light: str, problem: str):
    with pytest.raises(ConfigError) as caught:
        config_module.loads(BASE.format(light=light))
    assert problem in str(caught.value)


class Source(Estimator):
    type_name = "source"
    inputs = {"camera": DeviceKind.CAMERA}
    outputs = (OutputSpec("count", "", "uint32", 0, 2**32 - 1, "steps so far"),)

    def _estimate(self, inputs: Mapping[str, object], now: float) -> Result:
        self.count = getattr(self, "count", 0) + 1
        return Result({"count": self.count})


class Reader(Estimator):
    type_name = "reader"
    inputs = {"camera": DeviceKind.CAMERA}
    result_inputs = {"upstream": "source"}
    outputs = (OutputSpec("seen", "", "uint32", 0, 2**32 - 1, "upstream count seen"),)

    def _estimate(self, inputs: Mapping[str, object], now: float) -> Result:
        upstream = inputs.get("upstream")
        return Result({"seen": int(upstream.values["count"]) if isinstance(upstream, Result) else 0})


def test_the_loop_passes_the_latest_result_of_the_same_tick():
    clock = SimClock()
    context = EstimatorContext("x", None, clock, 10.0)
    runners = [EstimatorRunner("src", Source(None, context), 1, {"camera": "cam"}),
               EstimatorRunner("reader", Reader(None, context), 2, {"camera": "cam"},
                               result_sources={"upstream": "src"})]
    loop = Loop(clock, 10.0, runners, {"cam": FakeCamera()})
    counts = []
    for _ in range(6):
        snapshot = loop.tick(clock.now())
        loop.slot += 1
        if "reader" in snapshot.published:
            counts.append(snapshot.published["reader"].values["seen"])
    assert counts == [1, 3, 5]  # every other tick, the source's step of that same tick
