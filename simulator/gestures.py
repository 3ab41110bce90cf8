"""Write a simulated gesture training set: ``<out>/<label>/p<person>_r<rep>.csv``.

Each file holds one gesture of the paper's eight with a short rest before and after, stations 1-4
(torso, shoulder, elbow, wrist) in cm and the sensors' Euler angles, in the format
``fieldsense gesture train`` reads.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from drivers.arm_trial import write_trial
from simulator.performer import GESTURES, Performer, Person


def add_simulate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--persons", type=int, default=3, help="number of performers (default 3)")
    parser.add_argument("--reps", type=int, default=10, help="repetitions of each gesture (default 10)")
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument("--seed", type=int, default=0, help="random seed")
    parser.add_argument("--rate", type=float, default=30.0, help="samples per second (default 30)")
    parser.add_argument("--gestures", default=",".join(GESTURES), help="comma-separated subset")


def write_set(out: Path, persons: int, reps: int, seed: int = 0, rate_hz: float = 30.0,
              gestures: tuple[str, ...] = GESTURES, first_person: int = 0) -> int:
    """Write the files; returns how many."""
    count = 0
    for index in range(first_person, first_person + persons):
        performer = Performer(Person.random(index, seed))
        for rep in range(reps):
            for gesture in gestures:
                take = performer.take([gesture], rate_hz=rate_hz, rest_s=(0.5, 0.8), lead_s=0.5)
                write_trial(out / gesture / f"p{index + 1}_r{rep + 1}.csv", take.times, take.positions,
                            take.quaternions)
                count += 1
    return count


def simulate_main(args: argparse.Namespace) -> int:
    gestures = tuple(g.strip() for g in args.gestures.split(",") if g.strip())
    unknown = [g for g in gestures if g not in GESTURES]
    if unknown:
        raise SystemExit(f"unknown gesture(s) {', '.join(unknown)}; known: {', '.join(GESTURES)}")
    count = write_set(args.out, args.persons, args.reps, args.seed, args.rate, gestures)
    print(f"wrote {count} gesture files to {args.out}")
    return 0
