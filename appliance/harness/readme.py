"""The README's generated parts: the bench list (from the bench table) and the config sections
(from the config dataclasses and the estimator and output tables), between marker lines.

    python -m appliance.harness.readme           # rewrite README.md's generated parts
    python -m appliance.harness.readme --check   # exit 1 when README.md differs from the tables

``make readme`` runs the first; tests/appliance/harness/test_readme.py the second."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import importlib
import re
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[2] / "README.md"
BEGIN, END = "<!-- generated: {name} (make readme) -->", "<!-- end generated: {name} -->"
LONGEST = 200  # characters of a bench's summary
COMMON_ESTIMATOR_KEYS = ("type", "enabled", "rate_hz", "rate_hz_at_cores", "worker")


def _summary(module_name: str) -> str:
    """The first sentence of a module's docstring, read without importing it, made plain text:
    no RST quotes, no references to papers, issues or source files."""
    spec = importlib.util.find_spec(module_name)
    source = Path(spec.origin).read_text("utf-8") if spec and spec.origin else ""
    doc = ast.get_docstring(ast.parse(source)) or ""
    text = " ".join(doc.split("\n\n", 1)[0].split())
    text = re.sub(r"\s*\([^()]*(issue|paper|\.py|fieldsense bench)[^()]*\)", "", text)
    text = re.sub(r"\bpaper \d+'s\s+", "the paper's ", text)
    text = text.replace("``", "`")
    first = re.split(r"(?<=[a-z)0-9])\. ", text, maxsplit=1)[0].rstrip(".")
    if len(first) > LONGEST:  # cut at the last clause that fits, outside parentheses
        depth, cut = 0, LONGEST
        for at, char in enumerate(first[:LONGEST]):
            depth += (char == "(") - (char == ")")
            if depth == 0 and first[at:at + 2] in (", ", "; ", ": "):
                cut = at
        first = first[:cut]
    return first.replace("|", "\\|")


def bench_list() -> list[str]:
    from appliance.harness.bench import BENCHES

    lines = ["| bench | what it measures |", "|---|---|"]
    lines += [f"| `{name}` | {_summary(module)} |" for name, module in BENCHES.items()]
    return lines


def _keys(cls: type, skip: tuple[str, ...] = ()) -> str:
    return ", ".join(f"`{f.name}`" for f in dataclasses.fields(cls) if f.init and f.name not in skip)


def config_sections() -> list[str]:
    from appliance import config
    from appliance.estimator import ESTIMATORS, estimator_class

    lines = [f"- `[site]`: {_keys(config.SiteConfig)}.",
             f"- `[loop]`: {_keys(config.LoopConfig)}.",
             f"- `[devices.<name>]`: {_keys(config.DeviceTable)}, `fps_at_cores`.",
             f"- `[estimators.<name>]`: {', '.join(f'`{k}`' for k in COMMON_ESTIMATOR_KEYS)}, one key "
             "per input naming a device (or an estimator whose results it reads), then the type's "
             "parameters:"]
    for type_name in ESTIMATORS:
        cls = estimator_class(type_name)
        inputs = [*cls.inputs, *cls.result_inputs]
        params = _keys(cls.Params) or "none"
        lines.append(f"  - `{type_name}`: inputs {', '.join(f'`{i}`' for i in inputs)}; "
                     f"parameters {params}.")
    from appliance.outputs import OUTPUTS, SETTINGS, config_class

    lines.append("- `[outputs.<kind>]`, one table per output (`modbus`: the settings every Modbus "
                 "server shares):")
    for name in [*OUTPUTS, *SETTINGS]:
        lines.append(f"  - `{name}`: {_keys(config_class(name)) or 'no keys'}.")
    lines.append(f"- `[record]` (recordings the running daemon makes): {_keys(config.RecordConfig)}.")
    return lines


PARTS = {"benches": bench_list, "config sections": config_sections}


def render(text: str) -> str:
    """``text`` with every generated part replaced by what the tables give now."""
    for name, make in PARTS.items():
        begin, end = BEGIN.format(name=name), END.format(name=name)
        if begin not in text or end not in text:
            raise ValueError(f"README.md has no '{begin}' ... '{end}' lines")
        head, rest = text.split(begin, 1)
        _, tail = rest.split(end, 1)
        text = head + begin + "\n" + "\n".join(make()) + "\n" + end + tail
    return text


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m appliance.harness.readme",
                                     description="rewrite (or --check) README.md's generated parts")
    parser.add_argument("--check", action="store_true", help="only compare; exit 1 when it differs")
    args = parser.parse_args(argv)
    text = README.read_text("utf-8")
    wanted = render(text)
    if args.check:
        if wanted != text:
            print("README.md's generated parts differ from the tables: run `make readme`",
                  file=sys.stderr)
            return 1
        return 0
    README.write_text(wanted, "utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
