"""The one worker mechanism: a command never lands in the middle of a step, whichever thread
sends it and wherever the step runs; queued commands run between steps and none is lost."""

from __future__ import annotations

import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pytest

from appliance.clock import SimClock
from appliance.errors import EstimatorError
from appliance.estimator import CommandSpec, Estimator, EstimatorContext, OutputSpec, Result
from appliance.loop import EstimatorRunner, Loop
from appliance.workers import Worker
from drivers.samples import DeviceKind, Frame
from tests.helpers import wait_for


@dataclass(frozen=True)
class LedgerParams:
    yields: int = 3  # GIL hand-overs inside a step, where a racing command would land


class Ledger(Estimator):
    """State a command changes (``total``); each step reads it at its start and its end and
    counts the steps in which it moved (a torn step). ``gate``, when set, holds a step open."""

    type_name = "ledger"
    inputs = {"camera": DeviceKind.CAMERA}
    outputs = (OutputSpec("start", "", "uint32", 0, 2**32 - 1, "total when the step began"),
               OutputSpec("end", "", "uint32", 0, 2**32 - 1, "total when the step ended"))
    commands = (CommandSpec("add", 0, 1000, "add the value to the total"),
                CommandSpec("fail", 0, 1, "raise"))
    needs_fresh_input = False
    Params = LedgerParams

    def __init__(self, params: LedgerParams, context: EstimatorContext) -> None:
        super().__init__(params, context)
        self.total = 0
        self.torn = 0
        self.steps = 0
        self.entered = threading.Event()
        self.gate: threading.Event | None = None

    def command(self, name: str, value: int) -> None:
        if name == "fail":
            raise EstimatorError("asked to fail")
        if name != "add":
            super().command(name, value)
        total = self.total
        time.sleep(0)  # a read-modify-write that a racing step could interleave with
        self.total = total + value

    def _estimate(self, inputs: Mapping[str, object], now: float) -> Result:
        start = self.total
        self.entered.set()
        if self.gate is not None:
            self.gate.wait(30)
        for _ in range(self.params.yields):
            time.sleep(0)
        end = self.total
        self.steps += 1
        self.torn += start != end
        return Result({"start": start, "end": end}, data_time=float(self.steps))


def _frame(sequence: int = 1) -> Frame:
    return Frame(np.zeros((2, 2), np.uint8), 1000.0 + sequence, sequence)


def _ledger(clock=None) -> Ledger:
    return Ledger(LedgerParams(), EstimatorContext("ledger", None, clock or SimClock(), 30.0))


class OneCamera:
    def __init__(self) -> None:
        self.sequence = 0

    def sample_for(self, consumer: str) -> Frame:
        self.sequence += 1
        return _frame(self.sequence)

    def status(self):
        from drivers.base import DeviceState, DeviceStatus

        return DeviceStatus("cam", "fake://", DeviceKind.CAMERA, DeviceState.OK, self.sequence,
                            0, 0, "", 0.0)


def test_a_command_sent_during_a_thread_step_runs_after_it():
    clock = SimClock()
    ledger = _ledger(clock)
    ledger.gate = threading.Event()
    runner = EstimatorRunner("ledger", ledger, 1, {"camera": "cam"}, worker_kind="thread")
    loop = Loop(clock, 30.0, [runner], {"cam": OneCamera()})
    try:
        loop.tick(clock.now())  # hands the step to the worker's thread, where it waits
        loop.slot += 1
        assert ledger.entered.wait(30)
        runner.worker.command("add", 5)  # as the bridge does, from the loop thread
        assert ledger.total == 0  # not in the middle of the step
        ledger.gate.set()
        assert wait_for(lambda: runner.pending is not None and runner.pending.done())
        published = loop.tick(clock.now()).published["ledger"]
        assert (published.values["start"], published.values["end"]) == (0, 0)
        assert ledger.total == 5  # run at the tick that found the worker idle
    finally:
        ledger.gate.set()
        loop.close()
    assert ledger.torn == 0


@pytest.mark.parametrize("kind", ["inline", "thread"])
def test_commands_hammered_while_steps_run_never_land_mid_step(kind):
    ledger = _ledger()
    worker = Worker(ledger, kind)
    sent = 2000
    stop = threading.Event()

    def hammer() -> None:
        for _ in range(sent):
            worker.command("add", 1)
        stop.set()

    sender = threading.Thread(target=hammer, name="test-hammer")
    try:
        sender.start()
        steps = 0
        while not stop.is_set() or steps < 50:
            inputs = {"camera": _frame(steps + 1)}
            if kind == "inline":
                worker.step(inputs, float(steps))
            else:
                worker.submit(worker.step, inputs, float(steps)).result(timeout=30)
            steps += 1
        sender.join(30)
        worker.flush()  # the commands queued during the last step
    finally:
        stop.set()
        sender.join(30)
        worker.close()
    assert ledger.steps == steps
    assert ledger.torn == 0  # no command ever changed the total in the middle of a step
    assert ledger.total == sent  # and none was lost or run twice


def test_a_queued_command_that_fails_is_logged_and_the_rest_still_run(caplog):
    ledger = _ledger()
    ledger.gate = threading.Event()
    worker = Worker(ledger, "thread")
    try:
        running = worker.submit(worker.step, {"camera": _frame()}, 0.0)
        assert ledger.entered.wait(30)
        worker.command("fail", 1)
        worker.command("add", 2)
        ledger.gate.set()
        running.result(timeout=30)
        worker.flush()
    finally:
        ledger.gate.set()
        worker.close()
    assert ledger.total == 2
    assert "queued command fail=1 failed: asked to fail" in caplog.text


def test_an_undeclared_command_is_refused_at_once():
    worker = Worker(_ledger())
    with pytest.raises(EstimatorError, match="no command 'nope'; commands: add, fail"):
        worker.command("nope", 1)
    worker.close()
    with pytest.raises(ValueError, match="not one of"):
        Worker(_ledger(), "fibre")
