"""The output interface: ``publish`` is called by the loop after every tick and must not block."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
from abc import ABC, abstractmethod
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from appliance.estimator import OutputSpec
from appliance.snapshot import Snapshot

if TYPE_CHECKING:
    from appliance.outputs.state import PublishedState


@dataclass(frozen=True, slots=True)
class ApplianceInfo:
    """What an output knows of the appliance: each estimator instance's type and declared
    outputs, the device names, the config, a way to send it commands (name, estimator, value),
    the published state the appliance keeps (None: an output built alone keeps its own),
    ``samples(device, consumer)``, which reads a device's newest sample without blocking (a
    tracker's records since that consumer's last read), and ``documents``: name -> text of what
    the appliance can describe of itself (``registers``: the register map's JSON, ``config``:
    the resolved config)."""

    estimators: Mapping[str, tuple[str, tuple[OutputSpec, ...]]]
    devices: tuple[str, ...]
    config: Any = None
    command: Callable[[str, str, int], None] | None = None
    state: PublishedState | None = None
    samples: Callable[[str, str], Any] | None = None
    documents: Mapping[str, Callable[[], str]] = field(default_factory=dict)

    @property
    def site(self) -> str:
        """The site's name (``site`` when there is no config)."""
        return self.config.site.name if self.config is not None else "site"

    def section(self, kind: str) -> Any:
        """The ``[outputs.<kind>]`` settings of the config, or None."""
        return self.config.outputs.get(kind) if self.config is not None else None


class Output(ABC):
    def __init__(self, config: Any, info: ApplianceInfo) -> None:
        self.config = config
        self.info = info
        self.log = logging.getLogger(f"fieldsense.output.{type(self).__name__}")

    def start(self) -> None:
        """Open files, start servers."""

    @abstractmethod
    def publish(self, snapshot: Snapshot) -> None:
        """Take one tick's snapshot; must return at once."""

    def reopen(self) -> None:
        """Reopen files (SIGHUP, after log rotation); must return at once. Default: nothing."""

    def close(self) -> None:
        """Flush and stop; safe to call twice."""



class AsyncioThread:
    """One coroutine, ``main(stop)``, on its own asyncio loop in a daemon thread: the servers'
    (web, OPC UA, Modbus) common start and stop. ``main`` sets ``ready`` once it has tried to
    serve; ``start`` waits for that (or for ``main`` to end, its exception kept in ``error``);
    ``stop`` sets ``stop`` from any thread and joins, logging a thread that does not end."""

    def __init__(self, name: str, what: str,
                 main: Callable[[asyncio.Event], Awaitable[None]], log: logging.Logger) -> None:
        self.name = name
        self.what = what
        self._main = main
        self._log = log
        self.ready = threading.Event()
        self.error: BaseException | None = None
        self.loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._thread: threading.Thread | None = None

    def start(self, timeout_s: float) -> bool:
        """Start the thread; True once ``ready`` within ``timeout_s``."""
        self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
        self._thread.start()
        return self.ready.wait(timeout_s)

    def _run(self) -> None:
        loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        self.loop = loop
        self._stop = asyncio.Event()
        try:
            loop.run_until_complete(self._main(self._stop))
        except BaseException as exc:  # reported by the owner's start() when it happens there
            self.error = exc
            if self.ready.is_set():
                self._log.exception("%s: server stopped", self.what)
        finally:
            self.ready.set()
            with contextlib.suppress(Exception):
                _finish_tasks(loop)
                loop.run_until_complete(loop.shutdown_asyncgens())
            asyncio.set_event_loop(None)
            loop.close()

    def call_soon(self, callback: Callable[[], object]) -> None:
        """Run ``callback`` on the loop (from any thread); nothing once the loop has closed."""
        loop = self.loop
        if loop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):  # closing meanwhile
                loop.call_soon_threadsafe(callback)

    def stop(self, timeout_s: float = 15.0) -> None:
        """Ask ``main`` to return and join; safe to call twice."""
        thread, stop = self._thread, self._stop
        if thread is None:
            return
        self._thread = None
        if stop is not None:
            self.call_soon(stop.set)
        thread.join(timeout=timeout_s)
        if thread.is_alive():
            self._log.error("%s: server thread did not stop", self.what)


def _finish_tasks(loop: asyncio.AbstractEventLoop) -> None:
    """Cancel the tasks ``main`` left running and let them end."""
    pending = [task for task in asyncio.all_tasks(loop) if not task.done()]
    for task in pending:
        task.cancel()
    if pending:
        loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
