"""Benchmarks (``fieldsense bench NAME``): figures, not tests. Each reports what it measured.

Real data is found by argument only (``--kitti DIR`` and the like, or ``--datasets DIR``, the
folder holding every dataset under its usual name), never by a path relative to the source tree:
an installed appliance has none.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from appliance.errors import DatasetError

# bench name -> module with ``add_arguments(parser)`` and ``run(args) -> dict``
BENCHES: dict[str, str] = {
    "bridge": "appliance.harness.bench.bridge",
    "loop": "appliance.harness.bench.loop",
    "gesture": "appliance.harness.bench.gesture",
    "egomotion": "appliance.harness.bench.egomotion",
    "illumination": "appliance.harness.bench.illumination",
    "eye": "appliance.harness.bench.eye",
    "shadow": "appliance.harness.bench.shadow",
    "faults": "appliance.harness.bench.faults",
    "appliance": "appliance.harness.bench.appliance",
    "budget": "appliance.harness.bench.budget",
    "fleet": "appliance.harness.bench.fleet",
    "web": "appliance.harness.bench.web",
    "visitor": "appliance.harness.bench.visitor",
    "record": "appliance.harness.bench.record",
    "shapes": "appliance.harness.bench.shapes",
    "objects": "appliance.harness.bench.objects",
}


def dataset_folder(args: argparse.Namespace, option: str, name: str, marker: str) -> tuple[Path | None, str]:
    """The folder for ``--<option>``: the one given, else ``<--datasets>/<name>``. Returns
    (folder, "") or, when neither option was given or ``--datasets`` lacks this one, (None, a
    report line saying the real-data part is skipped). A folder given by ``--<option>`` that
    lacks ``marker`` (a file or folder inside it) is a DatasetError."""
    given = getattr(args, option, None)
    datasets = getattr(args, "datasets", None)
    if given is not None:
        folder = Path(given)
        if not (folder / marker).exists():
            raise DatasetError(f"--{option} {folder}: no {marker} there (is it the {name} folder?)")
        return folder, ""
    if datasets is None:
        return None, f"{option}: no dataset given (--{option} DIR, or --datasets DIR), skipped"
    folder = Path(datasets) / name
    if not (folder / marker).exists():
        return None, f"{option}: {folder}/{marker} not found under --datasets, skipped"
    return folder, ""
