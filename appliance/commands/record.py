"""Record what a site's devices give into one MCAP file."""

from __future__ import annotations

import argparse
import sys

from appliance import config as config_module
from appliance.commands.dialect import add_config, config_path
from appliance.errors import ConfigError

DESCRIPTION = """\
Record a site's devices (the built-in simulated site without --config) into one MCAP file,
the container ROS 2 and Foxglove open: camera frames on /<device>/image (a stereo rig on
/<device>/left/image and /<device>/right/image) as foxglove.RawImage (or lossless PNG
foxglove.CompressedImage with --png), calibrations on .../calibration
(foxglove.CameraCalibration), a tracker's line bytes on /<device>/raw and its decoded records
on /<device>/records, and the resolved config (TOML) as the metadata record "fieldsense".
Each device records for --duration seconds from its own first sample. The file stays readable
if the recorder is killed or the disk fills (at most the chunk being written is lost); a full
disk stops it with a message and exit status 1. The topics are listed in the
recording guide of the documentation.

examples:
  fieldsense record --out site.mcap --duration 10
  fieldsense record --config site.toml --out arm.mcap --duration 60 --devices arm
  fieldsense replay site.mcap --speed 0 --jsonl results.jsonl
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config(parser)
    parser.add_argument("--out", required=True, metavar="FILE.mcap", help="the recording to write")
    parser.add_argument("--duration", type=float, required=True, metavar="S",
                        help="seconds to record, from each device's first sample")
    parser.add_argument("--devices", default="", metavar="A,B",
                        help="record only these devices (default: all of the config's)")
    parser.add_argument("--max-bytes", type=int, default=0, metavar="N",
                        help="stop (exit 0, the file complete) before the file passes N bytes")
    parser.add_argument("--png", action="store_true",
                        help="images as lossless PNG (CompressedImage) instead of RawImage; "
                             "smaller, and costs CPU per frame")
    parser.add_argument("--compression", choices=("lz4", "zstd"), default="lz4",
                        help="chunk compression (default lz4: cheap enough for raw images)")


def main(args: argparse.Namespace) -> int:
    from appliance.progress import show
    from appliance.recording.recorder import Recorder

    if args.duration <= 0:
        raise ConfigError(f"--duration: {args.duration:g} is not a positive number of seconds")
    if args.max_bytes < 0:
        raise ConfigError(f"--max-bytes: {args.max_bytes} is negative")
    config = config_module.load(config_path(args))
    only = tuple(name.strip() for name in args.devices.split(",") if name.strip())
    recorder = Recorder(config, args.out, args.duration, only, args.max_bytes, args.png,
                        args.compression)

    def progress(rec: Recorder) -> None:
        spans = [(p.last - p.first) if p.first and p.last else 0.0 for p in rec.progress.values()]
        show(f"record: {min(spans):.1f}/{args.duration:g} s, {rec.writer.messages} messages, "
             f"{rec.writer.bytes_written / 1e6:.1f} MB")

    try:
        why = recorder.run(progress)
    finally:
        show("")
    for name, figures in recorder.summary().items():
        print(f"{name}: {figures['samples']} messages over {figures['seconds']:.2f} s"
              + (f", {figures['skipped']} not seen by the recorder" if figures["skipped"] else ""),
              file=sys.stderr)
    if why == "max_bytes":
        print(f"fieldsense: record: stopped at --max-bytes {args.max_bytes}", file=sys.stderr)
    print(f"{args.out}: {recorder.writer.messages} messages in {recorder.writer.chunks} chunk(s)",
          file=sys.stderr)
    return 0
