"""Where an estimator's steps and commands run: the loop's one worker mechanism.

``worker = "inline"`` runs each step in the tick. ``"thread"`` runs it in a thread of the
estimator's own: the tick hands over the inputs and takes the result at the first tick after
the step finishes, so a slow step never holds up the tick. ``"process"`` is a thread worker
whose ``estimate`` and ``command`` run in a child process: an estimator that spends its time in
Python (the eye's template fits: BFGS over scipy splines, GIL held throughout) has an
interpreter of its own there, and the thread only waits on the socket, which releases the GIL.
Estimators start no threads of their own.

A step and a command never overlap, whichever thread sends the command (the bridge runs them in
the loop thread, a test from its own): a command sent while a step is under way waits in a
queue and runs before the next step, or at the next tick if the worker is idle by then.

The child is a fresh interpreter (``python -m appliance.workers FD``: forking a process with
running threads is unsafe, and multiprocessing's spawn would leave its resource tracker process
behind) talking over a socket pair with multiprocessing's ``Connection`` (pickled messages). Only
the child builds the estimator (from its class, parameters and context: ``EstimatorRecipe``), so
``estimate`` and ``command`` run there with the state they need; the parent holds a
``RemoteEstimator``: the class's declarations and the step bookkeeping (``Steps``). Results keep the
``data_time`` of the data they used. The child reads the real clock for anything it asks
``context.clock`` itself (the loop's time of each step is passed in). A child that dies or stops
answering is an estimator error; the next step starts a new one.
"""

from __future__ import annotations

import logging
import subprocess
import threading
from collections import deque
from collections.abc import Callable, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from multiprocessing.connection import Connection
from typing import Any, TypeVar

from appliance.blas import one_blas_thread
from appliance.child_process import serve_child, spawn, stop
from appliance.errors import EstimatorError
from appliance.estimator import Estimator, EstimatorContext, EstimatorRecipe, Result, Steps
from appliance.heap import freeze_start_up
from drivers.samples import Sample

log = logging.getLogger("fieldsense.workers")
KINDS = ("inline", "thread", "process")
START_TIMEOUT_S = 120.0  # importing and building the estimator in a fresh interpreter
STEP_TIMEOUT_S = 60.0  # a step that takes longer than this is a hung child
CLOSE_TIMEOUT_S = 5.0


def _serve(conn: Connection) -> None:
    """The child: receive (type name, params, instance name, site, rate), build the estimator,
    then answer ("estimate", inputs, now) and ("command", name, value) until ("close",)."""
    from appliance.clock import RealClock
    from appliance.estimator import estimator_class

    one_blas_thread()

    type_name, params, name, site, rate_hz = conn.recv()
    try:
        estimator = estimator_class(type_name)(params, EstimatorContext(name, site, RealClock(), rate_hz))
    except Exception as exc:
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    freeze_start_up()  # the interpreter, its imports and the estimator: never scanned again
    conn.send(("ready", None))
    try:
        while True:
            message = conn.recv()
            if message[0] == "close":
                break
            try:
                answer: Result | None = None
                if message[0] == "estimate":
                    answer = estimator.estimate(message[1], message[2])
                else:
                    estimator.command(message[1], message[2])
                conn.send(("ok", answer))
            except Exception as exc:  # reported to the parent, which raises it as an estimator error
                conn.send(("error", f"{type(exc).__name__}: {exc}"))
    except (EOFError, OSError):  # the parent went away
        pass
    finally:
        estimator.close()


T = TypeVar("T")


class RemoteEstimator:
    """The parent's stand-in for an estimator that only a process worker's child builds: its
    class's declarations, the step bookkeeping, and ``estimate``/``command`` sent to the child."""

    def __init__(self, recipe: EstimatorRecipe) -> None:
        declared = recipe.cls
        self.type_name = recipe.registered
        self.inputs, self.commands = declared.inputs, declared.commands
        self.outputs = declared.declared_outputs(recipe.params)
        self.params, self.context = recipe.params, recipe.context
        self.process = ProcessWorker(recipe)
        self._steps = Steps(declared, recipe.context)

    def step(self, inputs: Mapping[str, Sample | Result | None], now: float) -> Result | None:
        return self._steps.step(inputs, now, self.process.estimate)

    def unchanged(self, inputs: Mapping[str, Sample | Result | None]) -> bool:
        return self._steps.unchanged(inputs)

    def command(self, name: str, value: int) -> None:
        self.process.command(name, value)

    def close(self) -> None:
        self.process.close()


class Worker:
    """Runs one estimator's steps and operator commands, one at a time, as ``kind`` (KINDS) says.
    ``estimator``: built, or a recipe (built here, or for ``process`` only in the child);
    ``self.estimator`` is then the built one or its ``RemoteEstimator``."""

    def __init__(self, estimator: Estimator | EstimatorRecipe, kind: str = "inline") -> None:
        if kind not in KINDS:
            raise ValueError(f"worker kind {kind!r} is not one of {', '.join(KINDS)}")
        self._process: ProcessWorker | None = None
        if kind == "process":
            remote = RemoteEstimator(estimator if isinstance(estimator, EstimatorRecipe)
                                     else EstimatorRecipe.of(estimator))
            self._process = remote.process
            self.estimator: Estimator | RemoteEstimator = remote
        else:
            self.estimator = estimator.build() if isinstance(estimator, EstimatorRecipe) else estimator
        self.kind = kind
        self.name = self.estimator.context.name
        self._lock = threading.Lock()  # held by the step or the command under way
        self._queued: deque[tuple[str, int]] = deque()  # commands sent during a step
        self._executor = (None if kind == "inline" else
                          ThreadPoolExecutor(1, thread_name_prefix=f"estimator-{self.name}"))

    @property
    def pid(self) -> int | None:
        """The process id of a ``process`` worker's live child (None otherwise)."""
        return self._process.pid if self._process is not None else None

    @property
    def restarts(self) -> int:
        """Children started again after one ended (``process`` workers)."""
        return self._process.restarts if self._process is not None else 0

    def start(self) -> None:
        """Start a ``process`` worker's child now (it builds the estimator while the caller goes
        on); otherwise the first step starts it."""
        if self._process is not None:
            self._process.start()

    def step(self, inputs: Mapping[str, Sample | Result | None], now: float) -> Result | None:
        """One step in the calling thread (the tick's, or this worker's through ``submit``),
        after the commands queued meanwhile."""
        with self._lock:
            self._run_queued()
            return self.estimator.step(inputs, now)

    def submit(self, call: Callable[..., T], *args: Any) -> Future[T]:
        """Run ``call(*args)`` (a function that calls ``step``) in this worker's thread."""
        if self._executor is None:
            raise RuntimeError(f"{self.name}: an inline worker has no thread")
        return self._executor.submit(call, *args)

    def command(self, name: str, value: int) -> None:
        """Run an operator command now; while a step is under way, queue it for the next pause
        (an error of a queued command is logged, as the sender has gone on)."""
        if name not in {spec.name for spec in self.estimator.commands}:
            known = ", ".join(spec.name for spec in self.estimator.commands) or "none"
            raise EstimatorError(f"{self.name}: no command {name!r}; commands: {known}")
        if not self._lock.acquire(blocking=False):
            self._queued.append((name, value))
            log.info("%s: command %s=%d waits for the step under way", self.name, name, value)
            return
        try:
            self._run_queued()
            self._command(name, value)
        finally:
            self._lock.release()

    def flush(self) -> None:
        """Run queued commands unless a step is under way (the loop calls this every tick)."""
        if self._queued and self._lock.acquire(blocking=False):
            try:
                self._run_queued()
            finally:
                self._lock.release()

    def close(self) -> None:
        """Wait for a step under way, then stop the thread and the child; safe to call twice."""
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
        if self._process is not None:
            self._process.close()
        if self._queued:
            log.warning("%s: %d queued command(s) dropped at close", self.name, len(self._queued))
            self._queued.clear()

    def _run_queued(self) -> None:
        while self._queued:
            name, value = self._queued.popleft()
            try:
                self._command(name, value)
            except Exception as exc:  # the sender has gone on: report it here
                log.error("%s: queued command %s=%d failed: %s", self.name, name, value, exc)

    def _command(self, name: str, value: int) -> None:
        self.estimator.command(name, value)


class ProcessWorker:
    """The parent's end: one child process running one estimator instance."""

    def __init__(self, recipe: EstimatorRecipe) -> None:
        self.recipe = recipe
        self.name = recipe.context.name
        self._lock = threading.Lock()
        self._process: subprocess.Popen | None = None
        self._conn: Connection | None = None
        self._ready = False
        self.restarts = 0

    def start(self) -> None:
        """Start the child (it builds the estimator while the caller goes on)."""
        self._process, self._conn = spawn("appliance.workers")
        self._ready = False
        r = self.recipe
        self._conn.send((r.registered, r.params, self.name, r.context.site, r.context.rate_hz))

    @property
    def pid(self) -> int | None:
        """The child's process id while it runs (CPU figures read /proc with it)."""
        process = self._process
        return process.pid if process is not None and process.poll() is None else None

    def estimate(self, inputs: Mapping[str, Sample | Result | None], now: float) -> Result:
        result = self._call(("estimate", dict(inputs), now), STEP_TIMEOUT_S)
        if not isinstance(result, Result):
            raise EstimatorError(f"{self.name}: worker process answered {type(result).__name__}")
        return result

    def command(self, name: str, value: int) -> None:
        self._call(("command", name, value), STEP_TIMEOUT_S)

    def _call(self, message: tuple, timeout: float) -> Any:
        with self._lock:
            if self._process is None or self._process.poll() is not None:
                if self._process is not None:
                    self.restarts += 1
                    log.error("%s: worker process ended (exit code %s); starting a new one",
                              self.name, self._process.returncode)
                    self._stop()
                self.start()
            assert self._conn is not None
            if not self._ready:
                kind, payload = self._receive(START_TIMEOUT_S, "start")
                if kind != "ready":
                    self._stop()
                    raise EstimatorError(f"{self.name}: worker process could not build the estimator: "
                                         f"{payload}")
                self._ready = True
            try:
                self._conn.send(message)
            except (BrokenPipeError, OSError) as exc:
                self._stop()
                raise EstimatorError(f"{self.name}: worker process gone ({exc})") from exc
            kind, payload = self._receive(timeout, message[0])
            if kind == "error":
                raise EstimatorError(f"{self.name}: {payload}")
            return payload

    def _receive(self, timeout: float, what: str) -> tuple[str, Any]:
        assert self._conn is not None
        try:
            if self._conn.poll(timeout):
                return self._conn.recv()
        except (EOFError, OSError) as exc:
            self._stop()
            raise EstimatorError(f"{self.name}: worker process died during {what}") from exc
        self._stop()
        raise EstimatorError(f"{self.name}: worker process did not answer {what} within {timeout:g} s")

    def _stop(self) -> None:
        """Ask the child to finish, then make sure it has."""
        process, conn = self._process, self._conn
        self._process = self._conn = None
        stop(process, conn, CLOSE_TIMEOUT_S)

    def close(self) -> None:
        with self._lock:
            self._stop()


if __name__ == "__main__":  # a step under way is not killed before the parent stops asking
    serve_child(_serve)
