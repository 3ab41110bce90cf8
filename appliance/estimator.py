"""The estimator interface every estimator implements, and the registry of estimator types.

An estimator declares its inputs (role -> device kind), the results of other estimators it reads
(role -> estimator type; the config names the instance, the loop runs that one first and passes
its latest Result, or None before it has one), its outputs (name, unit, type, valid
range: the Modbus register map is built from these) and parameters (a frozen dataclass). The
public ``step`` lives here; an estimator fills in ``_estimate``. Estimators start no threads of
their own: the loop's worker (``appliance/workers.py``) decides where steps run, and never runs a
command while a step is under way.
"""

from __future__ import annotations

import importlib
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any, ClassVar

from appliance.clock import Clock
from appliance.errors import ConfigError, EstimatorError
from drivers.samples import DeviceKind, Sample

# type name -> (module, class). Later estimators add one line each.
ESTIMATORS: dict[str, tuple[str, str]] = {
    "scene_stats": ("appliance.estimators.scene_stats", "SceneStats"),
    "gesture": ("appliance.estimators.gesture.estimator", "GestureEstimator"),
    "egomotion": ("appliance.estimators.egomotion.estimator", "Egomotion"),
    "illumination": ("appliance.estimators.illumination.estimator", "IlluminationEstimator"),
    "eye": ("appliance.estimators.eye.estimator", "EyeEstimator"),
    "shadow": ("appliance.estimators.shadow.estimator", "ShadowEstimator"),
    "visitor": ("appliance.estimators.visitor.estimator", "VisitorEstimator"),
    "objects": ("appliance.estimators.objects.estimator", "ObjectsEstimator"),
}

DTYPES = ("float32", "int16", "uint16", "int32", "uint32")


class Status(IntEnum):
    """Result status codes (published as the block status word)."""

    NO_DATA = 0  # no input yet
    VALID = 1
    STALE = 2  # inputs stopped arriving; values are the last good ones
    ERROR = 3  # the estimator raised; see the log and error count
    CALIBRATING = 4
    DISABLED = 5
    NOT_VISIBLE = 6  # nothing to measure (sun below horizon, eye closed, too few points)


@dataclass(frozen=True, slots=True)
class OutputSpec:
    """One declared output value. ``low``/``high`` bound valid values (in ``unit``);
    ``labels`` name the values of an enumerated integer output."""

    name: str
    unit: str
    dtype: str
    low: float
    high: float
    description: str
    labels: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.dtype not in DTYPES:
            raise ValueError(f"output {self.name}: dtype {self.dtype!r} not in {DTYPES}")
        if not self.low <= self.high:
            raise ValueError(f"output {self.name}: low {self.low} > high {self.high}")


@dataclass(frozen=True, slots=True)
class CommandSpec:
    """One operator command an estimator accepts through ``Estimator.command(name, value)``:
    the integer values allowed (inclusive) and what it does. The bridge gives each one a
    holding register and refuses values outside ``low``..``high``."""

    name: str
    low: int
    high: int
    description: str


@dataclass(frozen=True, slots=True)
class Result:
    """What one step produced. ``data_time`` is the epoch time of the newest data used;
    ``extra`` carries what does not fit registers (images, light descriptions)."""

    values: Mapping[str, float | int]
    status: Status = Status.VALID
    quality: float = 1.0
    data_time: float | None = None
    message: str = ""
    extra: Mapping[str, Any] = field(default_factory=dict)

    def with_status(self, status: Status, message: str = "") -> Result:
        return Result(self.values, status, self.quality, self.data_time,
                      message or self.message, self.extra)


@dataclass(frozen=True, slots=True)
class NoParams:
    """For estimators without parameters."""


@dataclass(frozen=True, slots=True)
class EstimatorContext:
    """What an estimator gets besides its parameters: its instance name, the site, the clock."""

    name: str
    site: Any
    clock: Clock
    rate_hz: float


class Steps:
    """The step bookkeeping of one estimator instance, from its class's declarations alone:
    inputs missing (NO_DATA), unchanged (STALE after ``stale_after_s``), the result checked
    against the declared outputs and given the data time. A process worker keeps one in the
    parent while the estimator itself lives in the child."""

    def __init__(self, declared: type[Estimator] | Estimator, context: EstimatorContext) -> None:
        """``declared``: the class, or the instance (whose attributes may stand in for it)."""
        self.declared = declared
        self.context = context
        self._last_sequences: dict[str, int] = {}
        self._last_result: Result | None = None
        self._last_fresh: float | None = None

    def step(self, inputs: Mapping[str, Sample | Result | None], now: float,
             estimate: Callable[[Mapping[str, Any], float], Result]) -> Result | None:
        """Run once on the latest ``inputs`` (role -> sample; result-input role -> the other
        estimator's latest Result or None) at loop time ``now`` (s); ``estimate`` computes the
        Result from fresh inputs."""
        roles = self.declared.inputs
        missing = [role for role in roles if inputs.get(role) is None]
        if missing:
            return self._idle(Status.NO_DATA, f"waiting for {', '.join(missing)}", now)
        if self.unchanged(inputs):
            return self._idle(Status.STALE, "inputs stopped", now)
        self._last_sequences = {role: inputs[role].sequence for role in roles}  # type: ignore[union-attr]
        result = estimate(inputs, now)
        self._check(result)
        if result.data_time is None:
            stamps = [inputs[role].timestamp for role in roles]  # type: ignore[union-attr]
            result = Result(result.values, result.status, result.quality,
                            max(stamps) if stamps else self.context.clock.wall(),
                            result.message, result.extra)
        self._last_result = result
        self._last_fresh = now
        return result

    def unchanged(self, inputs: Mapping[str, Sample | Result | None]) -> bool:
        """True when the estimator needs fresh input and every device input in ``inputs`` is
        the sample its last step was handed (same sequence numbers)."""
        roles = self.declared.inputs
        if not self.declared.needs_fresh_input or not roles:
            return False
        samples = [inputs.get(role) for role in roles]
        return all(sample is not None for sample in samples) and self._last_sequences == {
            role: sample.sequence for role, sample in zip(roles, samples, strict=True)}  # type: ignore[union-attr]

    def _idle(self, status: Status, message: str, now: float) -> Result | None:
        if self._last_result is None:
            if self._last_fresh is None:
                self._last_fresh = now
                return Result({}, status, 0.0, None, message)
            return None
        if self._last_fresh is not None and now - self._last_fresh > self.declared.stale_after_s:
            if self._last_result.status == Status.STALE:
                return None
            self._last_result = self._last_result.with_status(Status.STALE, message)
            return self._last_result
        return None

    def _check(self, result: Result) -> None:
        declared = {spec.name for spec in self.declared.outputs}
        unknown = set(result.values) - declared
        if unknown:
            raise EstimatorError(f"{self.context.name}: undeclared outputs {sorted(unknown)}")
        for name, value in result.values.items():
            if isinstance(value, float) and not math.isfinite(value):
                raise EstimatorError(f"{self.context.name}: output {name} is {value}")


class Estimator(ABC):
    """Base of all estimators. ``step`` returns a Result to publish, or None when there is
    nothing new (inputs unchanged and not yet stale). Everything the rest of the appliance needs
    to know (inputs, outputs, commands, labels) is declared on the class: ``declared_outputs``
    gives the outputs for a set of parameters without building the estimator."""

    type_name: ClassVar[str]
    inputs: ClassVar[Mapping[str, DeviceKind]] = {}
    result_inputs: ClassVar[Mapping[str, str]] = {}  # role -> estimator type; optional inputs
    outputs: ClassVar[tuple[OutputSpec, ...]] = ()
    commands: ClassVar[tuple[CommandSpec, ...]] = ()
    Params: ClassVar[type] = NoParams
    needs_fresh_input: ClassVar[bool] = True
    stale_after_s: ClassVar[float] = 2.0
    default_worker: ClassVar[str] = "inline"  # when the config names none (config.WORKERS)

    def __init__(self, params: Any, context: EstimatorContext) -> None:
        self.params = params
        self.context = context
        self._steps = Steps(self, context)

    @classmethod
    def declared_outputs(cls, params: Any) -> tuple[OutputSpec, ...]:
        """The outputs an instance with ``params`` publishes (default: ``outputs``); cheap, and
        the same numbers and labels the built instance publishes."""
        return cls.outputs

    def step(self, inputs: Mapping[str, Sample | Result | None], now: float) -> Result | None:
        """Run once on the latest ``inputs`` at loop time ``now`` (s); see ``Steps.step``."""
        return self._steps.step(inputs, now, self._estimate)

    def unchanged(self, inputs: Mapping[str, Sample | Result | None]) -> bool:
        """True when every device input is the sample the last step was handed."""
        return self._steps.unchanged(inputs)

    def estimate(self, inputs: Mapping[str, Sample | Result | None], now: float) -> Result:
        """Compute a Result from fresh inputs, without the step bookkeeping (what a process
        worker's child runs; its parent keeps the ``Steps``)."""
        # result-input roles hold Results (``result_inputs``); device roles hold samples
        return self._estimate(inputs, now)  # type: ignore[arg-type]  # the declared roles, see above

    def command(self, name: str, value: int) -> None:
        """Act on an operator command (the bridge's command area); unknown ones raise."""
        raise EstimatorError(f"{self.context.name}: no command {name!r}")

    def close(self) -> None:
        """Release resources (workers, files)."""

    @abstractmethod
    def _estimate(self, inputs: Mapping[str, Sample | None], now: float) -> Result:
        """Compute a Result from fresh inputs; raise EstimatorError on bad input."""


@dataclass(frozen=True, slots=True)
class EstimatorRecipe:
    """An estimator not built yet: its class (the declarations), parameters and context. A
    process worker builds it only in its child."""

    cls: type[Estimator]
    params: Any
    context: EstimatorContext
    type_name: str = ""  # the registry name the child looks up (default: the class's)

    @classmethod
    def of(cls, estimator: Estimator) -> EstimatorRecipe:
        """The recipe of an estimator already built (tests hand workers instances)."""
        return cls(type(estimator), estimator.params, estimator.context, estimator.type_name)

    @property
    def registered(self) -> str:
        return self.type_name or self.cls.type_name

    def build(self) -> Estimator:
        return self.cls(self.params, self.context)


def estimator_class(type_name: str) -> type[Estimator]:
    """Import and return the estimator class registered as ``type_name``."""
    try:
        module_name, attribute = ESTIMATORS[type_name]
    except KeyError:
        raise ConfigError(
            f"unknown estimator type {type_name!r}; known: {', '.join(sorted(ESTIMATORS))}"
        ) from None
    return getattr(importlib.import_module(module_name), attribute)
