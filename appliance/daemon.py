"""The appliance: devices, estimators, loop and outputs built from a config, run and closed."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from appliance.blas import one_blas_thread
from appliance.clock import Clock, RealClock
from appliance.config import Config, describe_config
from appliance.errors import FieldsenseError
from appliance.estimator import EstimatorContext, EstimatorRecipe, estimator_class
from appliance.heap import freeze_start_up, thaw
from appliance.loop import EstimatorRunner, Loop
from appliance.outputs import ApplianceInfo, Output, output_class
from appliance.outputs.state import PublishedState, build_catalogue
from appliance.snapshot import Snapshot
from drivers import Device, DeviceKind, DeviceUrl, open_device
from drivers.base import UnavailableDevice

log = logging.getLogger("fieldsense.daemon")


class Appliance:
    """Build with a Config; ``start()``, ``run()``, ``close()`` (or use as a context manager)."""

    def __init__(
        self,
        config: Config,
        clock: Clock | None = None,
        tick_hooks: list[Callable[[Snapshot], None]] | None = None,
        extra_outputs: list[Output] | None = None,
    ) -> None:
        one_blas_thread()
        self.config = config
        self.clock = clock or RealClock(config.site.clock_offset_s())  # site_time: a demo clock
        self.devices: dict[str, Device] = {}
        self.runners: list[EstimatorRunner] = []
        self.outputs: list[Output] = []
        self._closed = False
        try:  # whatever fails, what was built so far is closed (worker children, devices)
            self._build_devices()
            self._build_runners()
            estimators = {name: (spec.type, estimator_class(spec.type).declared_outputs(spec.params))
                          for name, spec in config.estimators.items()}
            self.published = PublishedState(build_catalogue(estimators, tuple(self.devices)),
                                            self.command)
            self.info = ApplianceInfo(estimators, tuple(self.devices), config, self.command,
                                      self.published, samples=self._sample_of,
                                      documents={"registers": self._register_map_json,
                                                 "config": lambda: describe_config(config)})
            for name, spec in config.outputs.items():
                cls = output_class(name)
                if cls is not None:  # a settings section ([outputs.modbus])
                    self.outputs.append(cls(spec, self.info))
            self.outputs += extra_outputs or []
            from appliance.recording.live import LiveRecorder

            self.recorder = LiveRecorder(config.record, self.info, self.devices, self.clock,
                                         self.runners)  # the record command ([record])
            self.outputs.append(self.recorder)
            self.loop = Loop(self.clock, config.loop.rate_hz, self.runners, self.devices,
                             self.outputs, config.loop.overrun, tick_hooks, self.published)
            self.loop.step_observers.append(self.recorder.observe_step)
        except BaseException:
            self.close()
            raise

    def _build_devices(self) -> None:
        for name, device in self.config.devices.items():
            if device.unavailable:
                log.error("device %s (%s): %s; running without it", name, device.url,
                          device.unavailable)
                self.devices[name] = UnavailableDevice(
                    DeviceUrl.parse(device.url), device.unavailable, self._wanted_kind(name),
                    name=name, clock=self.clock, supervision=device.supervision)
                continue
            if device.rate_rule:  # a declared degradation: said at start-up, never silent
                log.warning("device %s runs at a declared lower frame rate: %s (%s)", name,
                            device.rate_rule, device.url)
            self.devices[name] = open_device(device.url, name=name, clock=self.clock,
                                             supervision=device.supervision)

    def _wanted_kind(self, device: str) -> DeviceKind:
        """The kind the estimators wired to ``device`` expect (camera when none is)."""
        for spec in self.config.estimators.values():
            for role, name in spec.devices.items():
                if name == device:
                    return estimator_class(spec.type).inputs[role]
        return DeviceKind.CAMERA

    def _build_runners(self) -> None:
        """Each estimator and its worker, started, into ``self.runners`` (so ``close`` stops
        the ones built when a later one fails)."""
        for name, spec in self.config.estimators.items():
            cls = estimator_class(spec.type)
            context = EstimatorContext(name, self.config.site, self.clock, spec.rate_hz)
            recipe = EstimatorRecipe(cls, spec.params, context)  # a process worker: built in its child
            runner = EstimatorRunner(name, recipe, spec.divisor, spec.devices,
                                     enabled=spec.enabled, worker_kind=spec.worker,
                                     result_sources=spec.results, rate_rule=spec.rate_rule)
            if spec.rate_rule:  # a declared degradation: said at start-up, never silent
                log.warning("estimator %s runs at a declared lower rate: %s", name, spec.rate_rule)
            self.runners.append(runner)
            runner.worker.start()

    def start(self) -> Appliance:
        for device in self.devices.values():
            device.start()
        started: list[Output] = []
        try:
            for output in self.outputs:
                output.start()
                started.append(output)
        except BaseException:
            for output in started:
                output.close()
            self.outputs = []
            self.close()
            raise
        frozen = freeze_start_up()  # the start-up's objects out of the collector's way
        log.info("start-up done: %d objects frozen for the garbage collector", frozen)
        return self

    def run(self, duration: float | None = None, max_ticks: int | None = None) -> None:
        self.loop.run(duration=duration, max_ticks=max_ticks)

    def stop(self) -> None:
        self.loop.stop()

    def reopen_outputs(self) -> None:
        """Ask every output to reopen its files (SIGHUP after logrotate); returns at once."""
        for output in self.outputs:
            output.reopen()

    def _sample_of(self, device: str, consumer: str) -> Any:
        """``device``'s newest sample for ``consumer`` (never blocks; None before the first)."""
        return self.devices[device].sample_for(consumer)

    def _register_map_json(self) -> str:
        from firmware_bridge.mapdoc import to_json
        from firmware_bridge.regmap import map_for_info

        return to_json(map_for_info(self.info))

    def command(self, name: str, estimator: str, value: int) -> None:
        """Operator commands: ``enable`` (value 1/0) or one the estimator declares (run by its
        worker: now, or after the step under way); ``record`` (seconds, 0 stops)."""
        if name == "record" and not estimator:
            self.recorder.command(value)
            return
        if estimator not in self.info.estimators:
            raise FieldsenseError(f"no estimator {estimator!r}")
        if name == "enable":
            self.loop.set_enabled(estimator, bool(value))
            return
        runner = next(r for r in self.loop.runners if r.name == estimator)
        runner.worker.command(name, value)

    def close(self) -> None:
        """Stop outputs, estimators and devices; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        for output in self.outputs:
            _quietly(output.close, f"output {type(output).__name__}")
        loop = getattr(self, "loop", None)
        if loop is not None:
            _quietly(loop.close, "estimator workers")
        else:  # the constructor failed before the loop: stop the workers it started
            for runner in self.runners:
                _quietly(runner.worker.close, f"worker of estimator {runner.name}")
        for runner in self.runners:
            _quietly(runner.worker.estimator.close, f"estimator {runner.name}")
        for device in self.devices.values():
            _quietly(device.close, f"device {device.name}")
        thaw()

    def __enter__(self) -> Appliance:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _quietly(action: Callable[[], None], what: str) -> None:
    try:
        action()
    except Exception as exc:
        log.error("%s: error while closing: %s", what, exc)
