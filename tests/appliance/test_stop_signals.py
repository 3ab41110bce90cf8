"""The stop signals' handler takes no lock: a SIGTERM that lands while the main thread is inside
``Event.wait`` of the very Event the action sets (the loop's sleep) must not hang the daemon."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading

from appliance import stop_signals

STORM = textwrap.dedent("""
    import signal, threading, time
    from appliance import stop_signals

    stop = threading.Event()
    stop_signals.install()
    stop_signals.on_stop(lambda signum: stop.set())
    main = threading.get_ident()

    def storm():
        for _ in range(1000):  # each one while the main thread may be inside the Event's lock
            signal.pthread_kill(main, signal.SIGTERM)
            time.sleep(0.0001)

    sender = threading.Thread(target=storm)
    sender.start()
    while sender.is_alive():
        stop.wait(0)  # the loop's sleep: holds the Event's lock for most of its time
        stop.clear()
    sender.join()
    stop_signals.restore()
    print("survived", stop_signals.requested.is_set())
""")


def test_a_storm_of_sigterms_while_the_main_thread_waits_on_the_event_never_deadlocks():
    child = subprocess.run([sys.executable, "-c", STORM], capture_output=True, text=True,
                           timeout=120)  # a deadlock ends here, as a failure
    assert child.returncode == 0, child.stderr[-2000:]
    assert child.stdout.split() == ["survived", "True"]


def test_a_stop_signal_sets_requested_and_runs_the_action_then_restore_ends_the_thread():
    got: list[int] = []
    done = threading.Event()
    stop_signals.install()
    try:
        stop_signals.on_stop(lambda signum: (got.append(signum), done.set()))
        os.kill(os.getpid(), signal.SIGTERM)
        assert done.wait(30)
        assert got == [signal.SIGTERM] and stop_signals.requested.is_set()
    finally:
        stop_signals.restore()
        stop_signals.requested.clear()
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL
    assert "stop-signals" not in {t.name for t in threading.enumerate()}


def test_sighup_runs_the_reopen_action_and_is_no_stop():
    reopened = threading.Event()
    stop_signals.install()
    try:
        stop_signals.on_hangup(reopened.set)
        os.kill(os.getpid(), signal.SIGHUP)
        assert reopened.wait(30)
        assert not stop_signals.requested.is_set()
    finally:
        stop_signals.restore()
    assert signal.getsignal(signal.SIGHUP) == signal.SIG_DFL
