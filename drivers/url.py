"""Device URLs: ``scheme://target?option=value&...`` parsed once, options checked against a table."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qsl, unquote, urlsplit

from appliance.errors import DeviceUrlError


@dataclass(frozen=True, slots=True)
class DeviceUrl:
    """A parsed device URL. ``target`` is what names the device: a path, an index, an id."""

    text: str
    scheme: str
    target: str
    query: Mapping[str, str]

    @classmethod
    def parse(cls, text: str) -> DeviceUrl:
        if not isinstance(text, str) or "://" not in text:
            raise DeviceUrlError(f"device URL {text!r}: expected scheme://target[?options]")
        parts = urlsplit(text)
        if not parts.scheme:
            raise DeviceUrlError(f"device URL {text!r}: no scheme")
        target = unquote(parts.netloc + parts.path)
        query: dict[str, str] = {}
        for key, value in parse_qsl(parts.query, keep_blank_values=True, strict_parsing=False):
            if key in query:
                raise DeviceUrlError(f"device URL {text!r}: option {key!r} given twice")
            query[key] = value
        return cls(text=text, scheme=parts.scheme.lower(), target=target, query=query)


@dataclass(frozen=True, slots=True)
class Option:
    """One query option a backend accepts: how to parse it, its default, what it means."""

    parse: Callable[[str], Any]
    default: Any
    help: str


def parse_options(url: DeviceUrl, table: Mapping[str, Option]) -> dict[str, Any]:
    """Parse ``url.query`` against ``table``; unknown names and bad values raise, listing what is allowed."""
    unknown = sorted(set(url.query) - set(table))
    if unknown:
        allowed = ", ".join(sorted(table)) or "none"
        raise DeviceUrlError(
            f"device URL {url.text!r}: unknown option(s) {', '.join(unknown)}; "
            f"{url.scheme}:// accepts: {allowed}"
        )
    values: dict[str, Any] = {}
    for name, option in table.items():
        if name not in url.query:
            values[name] = option.default
            continue
        raw = url.query[name]
        try:
            values[name] = option.parse(raw)
        except (TypeError, ValueError) as exc:
            raise DeviceUrlError(
                f"device URL {url.text!r}: option {name}={raw!r} is invalid ({option.help}): {exc}"
            ) from exc
    return values


def positive_float(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise ValueError("must be > 0")
    return value


def non_negative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise ValueError("must be >= 0")
    return value


def boolean(text: str) -> bool:
    lowered = text.strip().lower()
    if lowered in ("1", "true", "yes", "on"):
        return True
    if lowered in ("0", "false", "no", "off"):
        return False
    raise ValueError("must be true or false")


def choice(*allowed: str) -> Callable[[str], str]:
    def parse(text: str) -> str:
        if text not in allowed:
            raise ValueError(f"must be one of {', '.join(allowed)}")
        return text

    return parse
