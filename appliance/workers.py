"""``worker = "process"``: an estimator whose steps run in a child process of their own.

A thread worker keeps a slow step off the tick, but an estimator that spends its time in Python
(the eye's template fits: BFGS over scipy splines, GIL held throughout) still takes the GIL from
the tick and from the device threads. In a process it has an interpreter of its own. The loop
treats it like a thread worker (a one-thread executor runs the step); that thread only sends
the inputs to the child and waits on the socket, which releases the GIL.

The child is a fresh interpreter (``python -m appliance.workers FD``: forking a process with
running threads is unsafe, and multiprocessing's spawn would leave its resource tracker process
behind) talking over a socket pair with multiprocessing's ``Connection`` (pickled messages). It
builds its own instance of the estimator from the same parameters, so ``_estimate`` and
``command`` run there with the state they need; the parent's instance keeps the declarations
(outputs, commands) and the step bookkeeping of ``Estimator.step``. Results keep the
``data_time`` of the data they used. The child reads the real clock for anything it asks
``context.clock`` itself (the loop's time of each step is passed in). A child that dies or stops
answering is an estimator error; the next step starts a new one.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Mapping
from multiprocessing.connection import Connection
from typing import Any

from appliance.errors import EstimatorError
from appliance.estimator import Estimator, EstimatorContext, Result
from drivers.samples import Sample

log = logging.getLogger("fieldsense.workers")
START_TIMEOUT_S = 120.0  # importing and building the estimator in a fresh interpreter
STEP_TIMEOUT_S = 60.0  # a step that takes longer than this is a hung child
CLOSE_TIMEOUT_S = 5.0


def _serve(conn: Connection) -> None:
    """The child: receive (type name, params, instance name, site, rate), build the estimator,
    then answer ("estimate", inputs, now) and ("command", name, value) until ("close",)."""
    from appliance.clock import RealClock
    from appliance.daemon import one_blas_thread
    from appliance.estimator import estimator_class

    one_blas_thread()

    type_name, params, name, site, rate_hz = conn.recv()
    try:
        estimator = estimator_class(type_name)(params, EstimatorContext(name, site, RealClock(), rate_hz))
    except Exception as exc:
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("ready", None))
    try:
        while True:
            message = conn.recv()
            if message[0] == "close":
                break
            try:
                if message[0] == "estimate":
                    answer = estimator._estimate(message[1], message[2])
                else:
                    answer = estimator.command(message[1], message[2])
                conn.send(("ok", answer))
            except Exception as exc:  # reported to the parent, which raises it as an estimator error
                conn.send(("error", f"{type(exc).__name__}: {exc}"))
    except (EOFError, OSError):  # the parent went away
        pass
    finally:
        estimator.close()


LIVE: dict[str, int] = {}  # instance name -> pid of its live worker process (for CPU figures)


class ProcessWorker:
    """The parent's end: one child process running one estimator instance."""

    def __init__(self, estimator: Estimator) -> None:
        self.estimator = estimator
        self.name = estimator.context.name
        self._lock = threading.Lock()
        self._process: subprocess.Popen | None = None
        self._conn: Connection | None = None
        self._ready = False
        self.restarts = 0

    def start(self) -> None:
        """Start the child (it builds the estimator while the caller goes on)."""
        ours, theirs = socket.socketpair()
        try:
            self._process = subprocess.Popen(
                [sys.executable, "-m", "appliance.workers", str(theirs.fileno())],
                pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL)
        finally:
            theirs.close()
        self._conn, self._ready = Connection(ours.detach()), False
        e = self.estimator
        self._conn.send((e.type_name, e.params, self.name, e.context.site, e.context.rate_hz))
        LIVE[self.name] = self._process.pid

    def estimate(self, inputs: Mapping[str, Sample | None], now: float) -> Result:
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
        if conn is not None:
            with contextlib.suppress(BrokenPipeError, OSError):
                conn.send(("close",))
        if process is not None:
            LIVE.pop(self.name, None)
            try:
                process.wait(CLOSE_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(CLOSE_TIMEOUT_S)
        if conn is not None:
            conn.close()

    def close(self) -> None:
        with self._lock:
            self._stop()


def run_in_process(estimator: Estimator) -> ProcessWorker:
    """Route ``estimator``'s ``_estimate``, ``command`` and ``close`` to a child process."""
    worker = ProcessWorker(estimator)
    own_close = estimator.close

    def close() -> None:
        worker.close()
        own_close()

    estimator._estimate = worker.estimate  # type: ignore[method-assign]
    estimator.command = worker.command  # type: ignore[method-assign]
    estimator.close = close  # type: ignore[method-assign]
    estimator.process_worker = worker  # type: ignore[attr-defined]
    worker.start()
    return worker


if __name__ == "__main__":
    # The parent owns this process's life (it ends on "close" or when the socket closes): a
    # SIGTERM to the whole group (systemctl stop, timeout) or Ctrl-C on the terminal must not
    # kill a step under way before the parent has stopped asking for them.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _serve(Connection(int(sys.argv[1])))
