"""A child interpreter on a socket pair: ``python -m MODULE FD``, talking multiprocessing's
``Connection`` (pickled messages). The estimator workers (``appliance.workers``) and the
simulator's render processes (``simulator.render_process``) start theirs this way: forking a
process with running threads is unsafe, and multiprocessing's spawn would leave its resource
tracker process behind."""

from __future__ import annotations

import contextlib
import signal
import socket
import subprocess
import sys
from collections.abc import Callable
from multiprocessing.connection import Connection


def spawn(module: str) -> tuple[subprocess.Popen, Connection]:
    """Start ``python -m module FD`` with the other end of a new socket pair as FD."""
    ours, theirs = socket.socketpair()
    try:
        process = subprocess.Popen([sys.executable, "-m", module, str(theirs.fileno())],
                                   pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL)
    finally:
        theirs.close()
    return process, Connection(ours.detach())


def stop(process: subprocess.Popen | None, conn: Connection | None, timeout_s: float) -> int | None:
    """Ask the child to finish ("close"), then make sure it has (killed after ``timeout_s``);
    close the connection. The child's exit code (None without a process)."""
    code = None
    if conn is not None:
        with contextlib.suppress(OSError):
            conn.send(("close",))
    if process is not None:
        try:
            process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout_s)
        code = process.returncode
    if conn is not None:
        conn.close()
    return code


def serve_child(serve: Callable[[Connection], None]) -> None:
    """A child's ``__main__``: serve the connection named by argv[1]. The parent owns this
    process's life (it ends on "close" or, quietly, when the socket closes): a SIGTERM to the whole group
    (systemctl stop, timeout) or Ctrl-C on the terminal must not end it first."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    with contextlib.suppress(EOFError, OSError):  # the parent closed its end: end quietly
        serve(Connection(int(sys.argv[1])))
