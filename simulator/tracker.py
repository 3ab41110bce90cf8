"""Stream a simulated performer from a FASTRAK emulator on a pseudo-terminal.

``fieldsense simulate tracker --pty`` prints the port path (open it with
``fastrak://<path>?format=binary``) and streams until interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import tempfile
import threading
from pathlib import Path

from simulator.fastrak import FastrakEmulator
from simulator.performer import GESTURES, Performer, Person, StationSource


def add_simulate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--pty", action="store_true", required=True,
                        help="serve the emulator on a pseudo-terminal (the only transport)")
    parser.add_argument("--person", type=int, default=0, help="which simulated performer")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rate", type=float, default=120.0, help="records per second, all stations")
    parser.add_argument("--baud", type=int, default=115200, help="wire rate the emulator paces to")
    parser.add_argument("--link", default=None,
                        help="symlink that follows the pty across simulated unplugging")
    parser.add_argument("--seconds", type=float, default=0.0, help="stop after this long (0: never)")


def performer_source(person: int = 0, seed: int = 0, cycles: int = 4) -> StationSource:
    """The eight gestures in turn, ``cycles`` times, looping."""
    performer = Performer(Person.random(person, seed))
    take = performer.take(list(GESTURES) * cycles, rate_hz=120.0)
    return StationSource(take)


def simulate_main(args: argparse.Namespace) -> int:
    link = args.link or str(Path(tempfile.gettempdir()) / f"fieldsense-fastrak-{args.person}")
    emulator = FastrakEmulator(performer_source(args.person, args.seed), link=link, baud=args.baud,
                               rate_hz=args.rate, seed=args.seed)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    with emulator:
        print(f"FASTRAK emulator on {emulator.port.path} (follow-me link {emulator.path})", flush=True)
        print(f"open it with: fastrak://{emulator.path}?format=binary&units=cm", flush=True)
        with contextlib.suppress(KeyboardInterrupt):
            done.wait(args.seconds if args.seconds > 0 else None)
    return 0
