"""Write simulated data sets (frames, ground truth, training sets) for offline tools and benchmarks."""

from __future__ import annotations

import argparse
import importlib

from appliance.progress import Working, files_under

DESCRIPTION = """\
Write simulated data sets with ground truth, for the offline commands and the benchmarks:
camera frames, stereo routes, eye videos, surveillance scenes, gesture recordings, or a live
FASTRAK tracker emulator on a pseudo-terminal. Each writes into --out (a new folder).

examples:
  fieldsense simulate outdoor --out sim-outdoor --frames 24
  fieldsense simulate stereo --route pole --out sim-pole
  fieldsense simulate gestures --persons 3 --reps 5 --out sim-gestures
"""

# what -> (module with ``add_simulate_arguments(parser)`` and ``simulate_main(args) -> int``,
# the one-line help, the description shown by ``fieldsense simulate WHAT --help``)
SIMULATE: dict[str, tuple[str, str, str]] = {
    "testcard": ("simulator.writer", "a scenario's camera frames with a manifest and ground truth", """\
A scenario's camera frames: PNG files, a file,timestamp manifest and the ground truth, in
--out; or one MCAP file (--mcap FILE) laid out as `fieldsense record` writes it, with the
ground truth on /truth/<device>, which `fieldsense replay` plays. The scenarios are the shipped
ones (testcard, testcard-stereo, eye, ...) or a scenario .toml of your own.

examples:
  fieldsense simulate testcard --out sim-testcard --frames 30 --seed 0
  fieldsense simulate testcard --scenario testcard-stereo --mcap stereo.mcap --frames 60
"""),
    "gestures": ("simulator.gestures", "a gesture training set (tracker recordings, one a file)", """\
A gesture training set: --out/<label>/p<person>_r<rep>.csv, each file one gesture of the eight
with a short rest before and after: tracker stations 1-4 (torso, shoulder, elbow, wrist) in
cm and their Euler angles, the format `fieldsense gesture train` reads.

example:
  fieldsense simulate gestures --persons 3 --reps 5 --seed 0 --out sim-gestures
"""),
    "silhouettes": ("simulator.silhouettes", "object silhouettes by class (person, vehicle, ...)", """\
Binary object silhouettes as background subtraction gives them (person, vehicle, cyclist,
other), with shadow strips, holes, cut-off parts and ragged edges: --out/<class>/<n>.png, the
layout `fieldsense shapes train` and `shapes classify --train` read.

example:
  fieldsense simulate silhouettes --per-class 30 --seed 0 --out sim-silhouettes
"""),
    "tracker": ("simulator.tracker", "a live FASTRAK tracker emulator on a pseudo-terminal", """\
A FASTRAK magnetic tracker emulator on a pseudo-terminal, streaming a simulated performer
until interrupted (or --seconds). It prints the port's path; read it with the appliance's
fastrak:// driver (a [devices] url of fastrak://PATH?format=binary) or any serial tool.
Inside the appliance, a device url of sim://tracker does the same.

example:
  fieldsense simulate tracker --pty --link /tmp/fastrak --person 1
"""),
    "stereo": ("simulator.stereo_writer", "a stereo route in KITTI odometry layout", """\
A simulated stereo route in KITTI odometry layout in --out: calib.txt (the P0/P1 projection
matrices), poses.txt (ground truth: the left camera in the first frame's camera frame),
image_l/ and image_r/, the input `fieldsense egomotion run` reads.

example:
  fieldsense simulate stereo --route pole --out sim-pole --frames 200
"""),
    "outdoor": ("simulator.outdoor", "an outdoor site: frames, scene, meshes, manifest, truth", """\
An outdoor site for the illumination estimator, in --out: frames, the scene file and its
meshes, a manifest (file,time) and the true light per frame. The light is rendered by a
renderer that is not the estimator's model: fast (ray casting with sky visibility and three
bounces) or mitsuba (path tracing, the benchmark's ground truth; needs the bench extra).
Camera noise, exposure steps, passing clouds and a moving ball are added on top.

example:
  fieldsense simulate outdoor --out sim-outdoor --frames 24 --start 2026-06-21T06:00:00+02:00
"""),
    "eye": ("simulator.eye", "near-infrared eye videos with the true pupil per frame", """\
Near-infrared eye images in --out with the true pupil ellipse per frame (full axes, degrees,
origin top-left) and how much of it the lids leave visible: skin, eyelids, sclera, a
textured iris, a pupil foreshortened with gaze, corneal glints, lashes, blur and noise; gaze
moves in fixations and saccades, and the eye blinks.

example:
  fieldsense simulate eye --out sim-eye --frames 120 --seed 0
"""),
    "surveillance": ("simulator.surveillance", "a surveillance scene in CDnet layout", """\
A surveillance scene in CDnet layout in --out: people and vehicles moving over textured
ground under sun and sky, with their cast shadows (darker and bluer than lit ground); the
camera's noise, Bayer mosaic and 8-bit output. Writes input/in000001.png...,
groundtruth/gt000001.png... (CDnet codes: 0 background, 50 shadow, 255 object) and
temporalROI.txt, the input `fieldsense shadow segment` and `shadow evaluate` read.

example:
  fieldsense simulate surveillance --out sim-cdnet --frames 200 --seed 0
"""),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="what", metavar="WHAT")
    sub.required = True
    for what, (module_name, help_text, description) in SIMULATE.items():
        module = importlib.import_module(module_name)
        command = sub.add_parser(what, help=help_text, description=description,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
        module.add_simulate_arguments(command)
        command.set_defaults(simulate=module.simulate_main)


def main(args: argparse.Namespace) -> int:
    out = getattr(args, "out", None)
    with Working(f"simulate {args.what}", files_under(out) if out is not None else None):
        return int(args.simulate(args) or 0)
