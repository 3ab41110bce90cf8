"""The garbage collector policy of the appliance's processes (``appliance/heap.py``)."""

import gc
import weakref

from appliance.heap import freeze_start_up, thaw


class _Node:
    pass


def test_start_up_garbage_is_collected_and_the_rest_frozen_until_thawed():
    kept, cycle = _Node(), _Node()
    cycle.self = cycle  # garbage only the cyclic collector can free
    gone = weakref.ref(cycle)
    del cycle
    try:
        frozen = freeze_start_up()
        assert gone() is None  # collected before the freeze, not frozen with the rest
        assert frozen == gc.get_freeze_count() > 0
        assert not any(o is kept for o in gc.get_objects())  # frozen: no generation holds it
    finally:
        thaw()
    assert gc.get_freeze_count() == 0
    assert any(o is kept for o in gc.get_objects())
