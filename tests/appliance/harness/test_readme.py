"""README.md's bench list and config keys agree with the bench and config tables."""

from __future__ import annotations

import dataclasses

from appliance import config
from appliance.harness import readme
from appliance.harness.bench import BENCHES


def test_the_readme_is_what_the_tables_give():
    assert readme.main(["--check"]) == 0, "README.md is out of date: run `make readme`"


def test_every_bench_and_every_config_section_is_listed():
    text = readme.README.read_text("utf-8")
    for name in BENCHES:
        assert f"| `{name}` |" in text, name
    from appliance.outputs import OUTPUTS, SETTINGS

    for name in [*OUTPUTS, *SETTINGS]:
        assert f"  - `{name}`: " in text, name
    for cls in (config.SiteConfig, config.LoopConfig, config.DeviceTable):
        for field in dataclasses.fields(cls):
            assert f"`{field.name}`" in text, (cls.__name__, field.name)
    for key in ("`cores`", "`worker`", "`rate_hz_at_cores`"):
        assert key in text


def test_a_table_change_shows_as_a_difference(monkeypatch):
    text = readme.README.read_text("utf-8")
    monkeypatch.setitem(BENCHES, "new-bench", "appliance.harness.bench.loop")
    assert "| `new-bench` |" in readme.render(text) and readme.render(text) != text
