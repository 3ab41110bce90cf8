"""Helpers of the offline batch commands: argument types, and bad inputs reported and skipped.

A batch command (``eye track``, ``shadow segment``, ``illumination estimate``, ``gesture
recognize``) reports each input it cannot use on stderr as it meets it, goes on with the rest,
writes the full output for the good ones, and ends with ``BadInputs.check``: an ``InputError``
(exit 2) with the count when any input was skipped.
"""

from __future__ import annotations

import argparse
import contextlib
import queue
import sys
import threading
from collections.abc import Generator, Iterable, Iterator
from pathlib import Path
from typing import TextIO, TypeVar

import numpy as np

from appliance.errors import FrameSourceError, InputError, OutputError
from drivers.frames import read_image

T = TypeVar("T")


def positive_int(text: str) -> int:
    """argparse type: a whole number of at least 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is not a positive number (at least 1)")
    return value


def open_output(path: Path, option: str = "--out") -> TextIO:
    """``path`` opened to write text (CSV rows: newlines untranslated); an ``OutputError``
    naming ``option`` when it cannot be."""
    try:
        return open(path, "w", newline="")
    except OSError as exc:
        raise OutputError(f"{option} {path}: {exc.strerror}") from exc


class BadInputs:
    """Counts the inputs (frames, files) a batch command skipped; ``what`` names them."""

    def __init__(self, what: str) -> None:
        self.what = what
        self.skipped: list[str] = []

    def skip(self, name: str, reason: object) -> None:
        self.skipped.append(name)
        text = str(reason)
        where = text if text.startswith(f"{name}:") else f"{name}: {text}"  # keeps "path:line:"
        print(f"fieldsense: skipped {where}", file=sys.stderr)

    def check(self, total: int) -> None:
        """Raise ``InputError`` when anything was skipped (call after writing the output)."""
        if self.skipped:
            raise InputError(f"{len(self.skipped)} of {total} {self.what} skipped as bad input "
                             f"(listed above); the output holds the other "
                             f"{total - len(self.skipped)}")


def same_size_frames(files: list[Path], bad: BadInputs) -> Iterator[tuple[int, Path, np.ndarray]]:
    """(number from 1, path, BGR frame) of each file that reads as an image of the first good
    frame's size; the others are handed to ``bad`` and skipped."""
    shape = None
    for number, path in enumerate(files, start=1):
        try:
            frame = read_image(path)
            if shape is not None and frame.shape != shape:
                raise InputError(f"{frame.shape[1]}x{frame.shape[0]}, the first frame is "
                                 f"{shape[1]}x{shape[0]}")
        except (InputError, FrameSourceError) as exc:
            bad.skip(str(path), exc)
            continue
        shape = frame.shape
        yield number, path, frame


_DONE = object()


def prefetched(items: Iterable[T], depth: int = 2) -> Generator[T]:
    """``items`` in their order, produced by a worker thread up to ``depth`` ahead of the
    consumer: reading (decoding, a first stage in OpenCV, which lets go of the GIL) overlaps the
    consumer's work. An exception raised while producing is raised here, at that item; a
    consumer that stops early stops the worker at its next item."""
    handoff: queue.Queue[tuple[object, BaseException | None]] = queue.Queue(maxsize=max(1, depth))
    stop = threading.Event()

    def produce() -> None:
        try:
            for item in items:
                if stop.is_set():
                    return
                handoff.put((item, None))
        except BaseException as exc:  # handed to the consumer, raised there
            handoff.put((_DONE, exc))
            return
        finally:
            close = getattr(items, "close", None)
            if close is not None:  # a generator (perhaps itself prefetched) stopped here
                close()
        handoff.put((_DONE, None))

    worker = threading.Thread(target=produce, name="prefetch", daemon=True)
    worker.start()
    try:
        while True:
            item, error = handoff.get()
            if error is not None:
                raise error
            if item is _DONE:
                return
            yield item  # type: ignore[misc]  # items put are T
    finally:
        stop.set()
        while worker.is_alive():  # unblock a worker waiting on a full queue
            with contextlib.suppress(queue.Empty):
                handoff.get(timeout=0.05)
        worker.join()
