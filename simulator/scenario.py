"""Scenario files: versioned TOML describing a simulated device and its scene.

    spec = "1.0"              # major version must be 1
    kind = "camera"           # camera | stereo | tracker
    scene = "testcard"        # a renderer from SCENES
    description = "..."
    [device]                  # fps, width, height, ...
    [scene_params]            # handed to the renderer

Shipped scenarios live in ``simulator/scenarios``; a path to a file works too.
"""

from __future__ import annotations

import importlib
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from appliance.errors import SimulatorError
from drivers.samples import DeviceKind

SPEC_MAJOR = 1

# scene name -> (module, class). Estimator issues add their scenes here.
SCENES: dict[str, tuple[str, str]] = {
    "testcard": ("simulator.testcard", "TestCard"),
    "testcard_stereo": ("simulator.testcard", "TestCardStereo"),
    "performer": ("simulator.tracker", "PerformerScene"),
    "stereo_world": ("simulator.stereo_world", "StereoRouteScene"),
    "outdoor": ("simulator.outdoor", "OutdoorScene"),
    "eye": ("simulator.eye", "EyeScene"),
    "face_eye": ("simulator.face_eye", "FaceEyeScene"),
    "surveillance": ("simulator.surveillance", "SurveillanceScene"),
    "road": ("simulator.road_shadows", "RoadScene"),
    "kiosk": ("simulator.kiosk", "KioskScene"),
}


@dataclass(frozen=True, slots=True)
class Scenario:
    name: str
    kind: DeviceKind
    scene: str
    description: str = ""
    device: Mapping[str, Any] = field(default_factory=dict)
    scene_params: Mapping[str, Any] = field(default_factory=dict)


def shipped() -> list[str]:
    """Names of the scenarios shipped in the package."""
    folder = resources.files("simulator.scenarios")
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def load_scenario(name_or_path: str) -> Scenario:
    """Load a shipped scenario by name, or a scenario file by path."""
    if name_or_path.endswith(".toml"):
        path = Path(name_or_path)
        try:
            text = path.read_text("utf-8")
        except OSError as exc:
            raise SimulatorError(f"scenario {path}: {exc.strerror}") from exc
        return parse_scenario(text, path.stem, str(path))
    resource = resources.files("simulator.scenarios").joinpath(f"{name_or_path}.toml")
    if not resource.is_file():
        raise SimulatorError(
            f"unknown scenario {name_or_path!r}; shipped: {', '.join(shipped())}"
        )
    return parse_scenario(resource.read_text("utf-8"), name_or_path, f"{name_or_path}.toml")


def parse_scenario(text: str, name: str, source: str) -> Scenario:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SimulatorError(f"scenario {source}: not valid TOML: {exc}") from exc
    spec = raw.get("spec")
    if not isinstance(spec, str) or not spec.split(".")[0].isdigit():
        raise SimulatorError(f"scenario {source}: spec: expected a version string like \"1.0\"")
    if int(spec.split(".")[0]) != SPEC_MAJOR:
        raise SimulatorError(f"scenario {source}: spec {spec} is not supported (major {SPEC_MAJOR})")
    allowed = {"spec", "kind", "scene", "description", "device", "scene_params"}
    unknown = sorted(set(raw) - allowed)
    if unknown:
        raise SimulatorError(f"scenario {source}: unknown key(s) {', '.join(unknown)}")
    try:
        kind = DeviceKind(raw.get("kind"))
    except ValueError:
        kinds = ", ".join(k.value for k in DeviceKind)
        raise SimulatorError(f"scenario {source}: kind: {raw.get('kind')!r} is not one of {kinds}") \
            from None
    scene = raw.get("scene")
    if scene not in SCENES:
        raise SimulatorError(f"scenario {source}: scene: {scene!r} is not one of "
                             f"{', '.join(sorted(SCENES))}")
    return Scenario(name, kind, scene, str(raw.get("description", "")),
                    dict(raw.get("device", {})), dict(raw.get("scene_params", {})))


def scene_class(name: str) -> type:
    module, attribute = SCENES[name]
    return getattr(importlib.import_module(module), attribute)
