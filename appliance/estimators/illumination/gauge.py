"""What a time-lapse can tell about albedos, and the reference that fixes the rest.

Per channel ``pixel = albedo x light``: multiplying every albedo by ``s`` and the light by ``1 / s``
changes the image only through the interreflection (of degree n in the albedos for the n-th
bounce), a few to 30 % of the signal and modelled approximately. So the per-channel common scale
of the albedos is nearly a gauge. Self-calibration estimates what the images pin down (the
albedos relative to each other, each frame's direct/ambient ratio, the bounce's strength) and
fixes the common scale by a stated reference:

- ``grey`` (grey world): the mean albedo of the site's calibrated surfaces is ``reference`` in
  every channel (default 0.5);
- ``surface:NAME``: the named surface keeps the albedo the scene file gives it;
- ``known``: the surfaces whose albedos the scene file gives keep their mean (the default when
  the scene gives any);
- ``interreflection``: the scale that best explains the bounce light (weakly determined: a
  bounce model error moves it).

With ``grey``, ``surface`` and ``known`` the bounce's strength is still fitted from the images
(a per-channel gain on the bounce terms, written to the calibration file as ``bounce_gain``), so
the direct/ambient ratio does not follow the reference."""

from __future__ import annotations

from dataclasses import dataclass

from appliance.errors import ConfigError

KINDS = ("grey", "surface", "known", "interreflection")


@dataclass(frozen=True)
class Gauge:
    kind: str = "grey"
    reference: float = 0.5  # grey: the site's mean albedo per channel
    surface: str = ""  # surface: its name

    def describe(self) -> dict[str, object]:
        """The calibration file's ``gauge`` entry."""
        if self.kind == "grey":
            return {"kind": "grey", "reference": self.reference}
        if self.kind == "surface":
            return {"kind": "surface", "surface": self.surface}
        return {"kind": self.kind}

    def label(self) -> str:
        return {"grey": f"grey world (mean albedo {self.reference:g})", "surface": f"surface {self.surface}",
                "known": "the scene file's albedos", "interreflection": "interreflection"}[self.kind]


def parse_gauge(text: str, source: str = "--gauge") -> Gauge:
    """``grey``, ``grey:0.4``, ``surface:NAME``, ``known`` or ``interreflection``."""
    kind, _, value = text.strip().partition(":")
    if kind not in KINDS:
        raise ConfigError(f"{text!r} is not one of grey[:MEAN], surface:NAME, known, interreflection", source)
    if kind == "grey":
        try:
            reference = float(value) if value else 0.5
        except ValueError:
            raise ConfigError(f"{text!r}: the grey world's mean albedo must be a number", source) from None
        if not 0.0 < reference < 1.0:
            raise ConfigError(f"{text!r}: the grey world's mean albedo must lie in (0, 1)", source)
        return Gauge("grey", reference)
    if kind == "surface":
        if not value:
            raise ConfigError(f"{text!r}: name the surface (surface:NAME)", source)
        return Gauge("surface", surface=value)
    if value:
        raise ConfigError(f"{text!r}: {kind} takes no value", source)
    return Gauge(kind)
