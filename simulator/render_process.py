"""A simulated scene rendered in a child process (``render=process`` on a ``sim://`` URL).

Real cameras (an OAK through depthai, V4L2) deliver frames from outside the interpreter; a
scene rendered on the device's reader thread competes with the daemon for its GIL instead.
``SceneProcess`` has the interface of a scene (``render(t, index)``, ``fps``, ``intrinsics`` /
``calibration``, ``live_start``, ``start_epoch``, ``prepare``/``start``/``close``,
``counters()``), and its child builds the same scene from the same scenario, seed and
overrides, so the frames are the same arrays.

The child is a fresh interpreter (``python -m simulator.render_process FD``, as
``appliance.workers`` starts its workers: no fork of a process with running threads, no
multiprocessing spawn and its resource tracker) talking over a socket pair with
multiprocessing's ``Connection``. It renders into a memory file (``os.memfd_create``) whose
descriptor it passes once over the socket; the parent maps it and copies each frame out.
While it waits for the answer the parent's thread holds no GIL. (``multiprocessing.shared_memory``
on Python 3.11 registers every segment with a resource tracker process, started in both
interpreters: the memory file needs none.) The child ends on ``close`` or when the socket
closes (its parent died); a child that dies is a ``DeviceReadError``, and ``restart`` (the
device's next open) starts a new one with the same hooks run again.
"""

from __future__ import annotations

import contextlib
import mmap
import os
import subprocess
import threading
import time
from multiprocessing.connection import Connection
from multiprocessing.reduction import recv_handle, send_handle
from typing import Any

import numpy as np

from appliance.child_process import serve_child, spawn, stop
from appliance.errors import DeviceOpenError, DeviceReadError

START_TIMEOUT_S = 120.0  # importing and building the scene in a fresh interpreter
CALL_TIMEOUT_S = 120.0  # a render or hook (the outdoor scene's prepare takes ~6 s) longer: hung
CLOSE_TIMEOUT_S = 5.0
HOOKS = ("prepare", "start", "close", "counters")
SCENE_ATTRIBUTES = ("fps", "intrinsics", "calibration", "live_start", "start_epoch")


class _Buffer:
    """A memory file mapped in this process: the child's frames, laid end to end."""

    def __init__(self, fd: int, size: int) -> None:
        self.fd, self.size = fd, size
        self.map = mmap.mmap(fd, size)

    def close(self) -> None:
        self.map.close()
        os.close(self.fd)


def _serve(conn: Connection) -> None:
    """The child: build the scene from (scenario, seed, overrides), answer ("ready", its
    attributes), then ("render", t, index), ("hook", name), ("set", name, value) until
    ("close",) or the end of the socket."""
    from appliance.blas import one_blas_thread
    from simulator.scenario import scene_class

    one_blas_thread()
    scenario, seed, overrides = conn.recv()
    try:
        scene = scene_class(scenario.scene)(scenario, seed, **overrides)
    except Exception as exc:
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("ready", {name: getattr(scene, name) for name in SCENE_ATTRIBUTES if hasattr(scene, name)}))
    buffer: _Buffer | None = None
    try:
        while True:
            message = conn.recv()
            if message[0] == "close":
                break
            try:
                if message[0] == "render":
                    buffer = _render_into(conn, scene, buffer, message[1], message[2])
                    continue
                if message[0] == "hook":
                    answer = getattr(scene, message[1])()
                else:
                    setattr(scene, message[1], message[2])
                    answer = None
                conn.send(("ok", answer))
            except Exception as exc:  # reported to the parent, which raises it as a read error
                conn.send(("error", f"{type(exc).__name__}: {exc}"))
    except (EOFError, OSError):  # the parent went away
        pass
    finally:
        close = getattr(scene, "close", None)
        if close is not None:
            close()


def _render_into(conn: Connection, scene: Any, buffer: _Buffer | None, t: float,
                 index: int) -> _Buffer:
    """Render one frame into ``buffer`` (a larger new one when it does not fit, its descriptor
    sent after the answer) and answer ("frame", layout, CPU s of the render, new buffer?)."""
    cpu = time.thread_time()
    rendered = scene.render(t, index)
    images = rendered if isinstance(rendered, tuple) else (rendered,)
    size = sum(image.nbytes for image in images)
    grown = buffer is None or buffer.size < size
    if grown:
        if buffer is not None:
            buffer.close()
        fd = os.memfd_create("fieldsense-render")
        os.ftruncate(fd, size)
        buffer = _Buffer(fd, size)
    assert buffer is not None
    layout, offset = [], 0
    for image in images:
        np.frombuffer(buffer.map, image.dtype, image.size, offset).reshape(image.shape)[...] = image
        layout.append((image.shape, image.dtype.str, offset))
        offset += image.nbytes
    conn.send(("frame", (layout, isinstance(rendered, tuple)), time.thread_time() - cpu,
               buffer.size if grown else 0))
    if grown:
        send_handle(conn, buffer.fd, os.getppid())
    return buffer


class SceneProcess:
    """The parent's end: a scene whose renders run in a child process (see the module)."""

    def __init__(self, scenario: Any, seed: int, overrides: dict[str, Any]) -> None:
        from simulator.scenario import scene_class

        self._build = (scenario, seed, dict(overrides))
        self._lock = threading.Lock()
        self._process: subprocess.Popen | None = None
        self._conn: Connection | None = None
        self._buffer: _Buffer | None = None
        self._hooks_run: list[str] = []  # prepare/start as called: run again in a new child
        self._started = False
        self._exit_code: int | None = None  # of the last child, once it ended
        self.restarts = 0  # children started again after one died
        self.last_render_cpu_s = 0.0  # the child's CPU time of the last render
        # the scene's attributes from one built here and dropped (as a device built only to
        # check a config builds it today); the child starts at the first hook or render
        local = scene_class(scenario.scene)(scenario, seed, **overrides)
        self._attributes = {name: getattr(local, name) for name in SCENE_ATTRIBUTES if hasattr(local, name)}
        self._scene_hooks = tuple(h for h in HOOKS if callable(getattr(local, h, None)))
        del local

    # -- the scene's interface ---------------------------------------------------------------
    def __getattr__(self, name: str) -> Any:
        if name in SCENE_ATTRIBUTES:
            attributes = self.__dict__.get("_attributes", {})
            if name in attributes:
                return attributes[name]
        if name in HOOKS and name in self.__dict__.get("_scene_hooks", ()):  # as the scene has them
            return lambda: self._hook(name)
        raise AttributeError(name)

    def __setattr__(self, name: str, value: Any) -> None:
        if name == "start_epoch":  # a live scene's start: set by the device from its clock
            with self._lock:
                self._attributes[name] = value
                if self._alive():
                    self._call(("set", name, value))
            return
        super().__setattr__(name, value)

    def render(self, t: float, index: int) -> Any:
        """The scene's frame at scene time ``t``: rendered by the child, copied out here."""
        with self._lock:
            if self._started and not self._alive():  # died: the device reopens (``restart``)
                raise DeviceReadError(self._gone("ended"))
            self._ensure()
            layout, cpu, grown = self._call(("render", t, index), expect="frame")
            if grown:
                self._take_buffer(grown)
            self.last_render_cpu_s = cpu
            assert self._buffer is not None
            images = tuple(np.frombuffer(self._buffer.map, dtype, int(np.prod(shape)), offset)
                           .reshape(shape).copy() for shape, dtype, offset in layout[0])
            return images if layout[1] else images[0]

    # -- the child's life ----------------------------------------------------------------------
    @property
    def pid(self) -> int | None:
        """The child's process id while it runs (CPU and memory figures read /proc with it)."""
        process = self._process
        return process.pid if process is not None and process.poll() is None else None

    def restart(self) -> None:
        """Start the child if it is not running (the device's open): after one died, a new one
        that runs the hooks the last one had run."""
        with self._lock:
            self._ensure()

    def close_process(self) -> None:
        """Stop the child (after the scene's own ``close``); safe to call twice."""
        with self._lock:
            self._stop()

    def _ensure(self) -> None:
        if self._alive():
            return
        if self._started:
            self.restarts += 1
        self._stop()
        self._start_locked()
        for hook in list(self._hooks_run):
            self._call(("hook", hook))

    def _start_locked(self) -> None:
        self._process, self._conn = spawn("simulator.render_process")
        self._conn.send(self._build)
        kind, payload = self._receive(START_TIMEOUT_S, "start")
        if kind != "ready":
            self._stop()
            raise DeviceOpenError(f"render process could not build the scene: {payload}")
        self._started = True
        if "start_epoch" in self._attributes:  # the device's start (live scenes), or the same
            self._call(("set", "start_epoch", self._attributes["start_epoch"]))

    def _hook(self, name: str) -> Any:
        with self._lock:
            if name == "close":
                if self._alive():
                    self._call(("hook", name))
                self._hooks_run.clear()
                return None
            if name == "counters" and not self._alive():
                return {}
            self._ensure()
            answer = self._call(("hook", name))
            if name in ("prepare", "start") and name not in self._hooks_run:
                self._hooks_run.append(name)
            return answer

    def _alive(self) -> bool:
        return self._process is not None and self._process.poll() is None and self._conn is not None

    def _gone(self, what: str) -> str:
        code = self._exit_code if self._process is None else self._process.poll()
        return f"render process {what}" + (f" (exit code {code})" if code is not None else "")

    def _call(self, message: tuple, expect: str = "ok") -> Any:
        assert self._conn is not None
        try:
            self._conn.send(message)
        except OSError as exc:
            self._stop()
            raise DeviceReadError(self._gone(f"gone ({exc})")) from exc
        kind, *payload = self._receive(CALL_TIMEOUT_S, message[0])
        if kind == "error":
            raise DeviceReadError(f"render process: {payload[0]}")
        return payload if expect == "frame" else payload[0]

    def _receive(self, timeout: float, what: str) -> tuple:
        assert self._conn is not None
        try:
            if self._conn.poll(timeout):
                return self._conn.recv()
        except (EOFError, OSError) as exc:
            self._stop()
            raise DeviceReadError(self._gone(f"died during {what}")) from exc
        self._stop()
        raise DeviceReadError(self._gone(f"did not answer {what} within {timeout:g} s"))

    def _take_buffer(self, size: int) -> None:
        assert self._conn is not None
        fd = recv_handle(self._conn)
        if self._buffer is not None:
            self._buffer.close()
        self._buffer = _Buffer(fd, size)

    def _stop(self) -> None:
        """Ask the child to finish, then make sure it has; let go of the buffer."""
        process, conn, buffer = self._process, self._conn, self._buffer
        self._process = self._conn = self._buffer = None
        code = stop(process, conn, CLOSE_TIMEOUT_S)
        if process is not None:
            self._exit_code = code
        if buffer is not None:
            buffer.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self._stop()


if __name__ == "__main__":
    serve_child(_serve)
