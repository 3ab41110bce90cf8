"""Python's cyclic garbage collector in the appliance's processes (the daemon and its workers).

A full collection (generation 2) walks every tracked object of the process: on the built-in site
the modules, tables and objects built at start-up make that 100-600 ms with the GIL held, which
stalls every thread at once (ticks, camera readers, the threads that hand estimator workers their
frames). They live as long as the process, so once start-up is done they are moved out of the
collector's way (``gc.freeze``); collections then walk only what was made since.
"""

from __future__ import annotations

import gc


def freeze_start_up() -> int:
    """After start-up: collect what start-up left as garbage, then freeze every object left
    (they are never scanned again; reference counting still frees them). Returns the number of
    objects frozen so far."""
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def thaw() -> None:
    """Give the frozen objects back to the collector (an appliance closed in a process that goes
    on, such as a test run, lets its cycles be collected again)."""
    gc.unfreeze()
