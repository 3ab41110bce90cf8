"""``worker = "process"``: the step runs in a child process, results keep their data time,
errors come back as estimator errors, a dead child is replaced, the loop exposes its pid."""

import os

import numpy as np
import pytest

from appliance import config as config_module
from appliance.clock import RealClock
from appliance.daemon import Appliance
from appliance.errors import EstimatorError
from appliance.estimator import EstimatorContext, Status, estimator_class
from appliance.workers import Worker
from drivers.samples import Frame, Intrinsics, TrackerBatch
from tests.helpers import wait_for

CONFIG = """
[loop]
rate_hz = 30.0
[devices.cam]
url = "sim://testcard?seed=1&fps=30"
[estimators.stats]
type = "scene_stats"
camera = "cam"
rate_hz = 10.0
worker = "process"
"""


def _frame(sequence: int, stamp: float, level: int = 100) -> Frame:
    image = np.full((48, 64, 3), level, np.uint8)
    return Frame(image, stamp, sequence, Intrinsics(50.0, 50.0, 32.0, 24.0, 64, 48), "test")


def _scene_stats():
    cls = estimator_class("scene_stats")
    return cls(cls.Params(), EstimatorContext("stats", None, RealClock(), 10.0))


def test_steps_run_in_a_child_and_keep_the_data_time():
    worker = Worker(_scene_stats(), "process")
    try:
        result = worker.step({"camera": _frame(1, 1234.5, level=80)}, 0.0)
        assert worker.pid is not None and worker.pid != os.getpid()
        assert result.status == Status.VALID
        assert result.data_time == 1234.5
        assert abs(result.values["mean_r"] - 80) < 1e-3
        with pytest.raises(EstimatorError, match="no command"):
            worker.command("no_such_command", 1)  # not declared: refused before it is sent
        records = TrackerBatch((), timestamp=2.0, sequence=2)  # not a frame
        with pytest.raises(EstimatorError, match="AssertionError"):
            worker.step({"camera": records}, 0.1)  # raised in the child, reported here
    finally:
        worker.close()
    assert worker.pid is None


def test_a_dead_child_is_replaced_by_the_next_step():
    worker = Worker(_scene_stats(), "process")
    try:
        worker.step({"camera": _frame(1, 1.0)}, 0.0)
        first = worker.pid
        os.kill(first, 9)
        assert wait_for(lambda: worker.pid is None)
        result = worker.step({"camera": _frame(2, 2.0)}, 0.1)
        assert result.data_time == 2.0 and worker.restarts == 1 and worker.pid not in (None, first)
    finally:
        worker.close()


def test_a_child_that_cannot_build_the_estimator_is_an_estimator_error():
    estimator = _scene_stats()
    estimator.type_name = "no_such_type"  # the child looks the type up by name
    worker = Worker(estimator, "process")
    worker.start()
    try:
        with pytest.raises(EstimatorError, match="could not build"):
            worker.step({"camera": _frame(1, 1.0)}, 0.0)
    finally:
        worker.close()


def test_the_loop_runs_a_process_worker():
    config = config_module.loads(CONFIG, source="test")
    assert config.estimators["stats"].worker == "process"
    with Appliance(config) as appliance:
        appliance.devices["cam"].read(timeout=10.0)
        appliance.run(duration=4.0)  # the child's start (a fresh interpreter) takes a second or two
        runner = appliance.loop.runners[0]
        assert runner.worker.kind == "process" and runner.worker.pid not in (None, os.getpid())
        result = runner.last_result
    assert runner.errors == 0, runner.last_error
    assert result is not None and result.status == Status.VALID
    assert result.data_time is not None and result.values["frame_sequence"] > 0


def test_a_failing_later_estimator_stops_the_worker_processes_already_started(tmp_path):
    from appliance.errors import ConfigError

    broken = CONFIG + f"""
[estimators.light]
type = "illumination"
camera = "cam"
scene = "{tmp_path / 'missing' / 'scene.toml'}"
"""
    config = config_module.loads(broken, source="test")
    with pytest.raises(ConfigError, match="cannot read"):
        Appliance(config)
    # the suite's guard fails this test if the stats worker process were left running


def test_with_a_process_worker_only_the_child_builds_the_estimator(monkeypatch):
    cls = estimator_class("scene_stats")

    def refuse(*_args, **_kwargs):
        raise AssertionError("the parent built the estimator")

    monkeypatch.setattr(cls, "__init__", refuse)  # this interpreter only; the child is a fresh one
    config = config_module.loads(CONFIG, source="test")
    with Appliance(config) as appliance:
        appliance.devices["cam"].read(timeout=10.0)
        appliance.run(duration=4.0)
        runner = appliance.loop.runners[0]
        assert runner.estimator.outputs == cls.outputs  # the declarations, from the class
        result = runner.last_result
    assert runner.errors == 0, runner.last_error
    assert result is not None and result.status == Status.VALID


def test_an_output_that_fails_to_build_stops_the_workers_and_devices_started():
    from appliance.errors import ConfigError

    # a site name MQTT cannot use as its edge node: the output refuses it when built, after the
    # device and the worker process have started
    config = config_module.loads('[site]\nname = "north/gate"\n' + CONFIG +
                                 '[outputs.mqtt]\nurl = "mqtt://127.0.0.1:1"\n', source="test")
    with pytest.raises(ConfigError, match="edge_node"):
        Appliance(config)
    # the suite's guard fails this test if the worker process or a device thread were left
