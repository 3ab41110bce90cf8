"""The offline batch helpers: frames prefetched by a worker thread come in order, a bad frame
is still named and skipped, an error while producing is raised at its item."""

from __future__ import annotations

import threading
from collections.abc import Iterator

import cv2
import numpy as np
import pytest

from appliance.batch import BadInputs, prefetched, same_size_frames


def test_prefetched_items_come_in_order_from_another_thread() -> None:
    producers: set[str] = set()

    def numbers() -> Iterator[int]:
        for n in range(50):
            producers.add(threading.current_thread().name)
            yield n

    assert list(prefetched(numbers(), depth=3)) == list(range(50))
    assert producers == {"prefetch"}


def test_an_error_while_producing_is_raised_after_the_items_before_it() -> None:
    def failing() -> Iterator[int]:
        yield 1
        yield 2
        raise ValueError("frame 3 is broken")

    got = []
    with pytest.raises(ValueError, match="frame 3 is broken"):
        for item in prefetched(failing()):
            got.append(item)
    assert got == [1, 2]


def test_a_consumer_that_stops_early_stops_the_worker() -> None:
    produced = []

    def endless() -> Iterator[int]:
        n = 0
        while True:
            produced.append(n)
            yield n
            n += 1

    for item in prefetched(endless(), depth=2):
        if item == 5:
            break
    assert not any(t.name == "prefetch" and t.is_alive() for t in threading.enumerate())
    assert len(produced) <= 5 + 1 + 2 + 2  # what was taken, plus the queue and the one in hand


def test_prefetched_frames_name_an_unreadable_one_and_keep_the_order(tmp_path, capsys) -> None:
    files = []
    for index in range(6):
        path = tmp_path / f"in{index:06d}.png"
        cv2.imwrite(str(path), np.full((8, 10, 3), index, np.uint8))
        files.append(path)
    files[2].write_bytes(b"not an image")
    bad = BadInputs("frames")
    got = [(number, path.name, int(frame[0, 0, 0]))
           for number, path, frame in prefetched(same_size_frames(files, bad))]
    assert got == [(1, "in000000.png", 0), (2, "in000001.png", 1), (4, "in000003.png", 3),
                   (5, "in000004.png", 4), (6, "in000005.png", 5)]
    assert bad.skipped == [str(files[2])]
    assert "in000002.png" in capsys.readouterr().err
