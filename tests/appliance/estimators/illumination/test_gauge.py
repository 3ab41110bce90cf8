import pytest

from appliance.errors import ConfigError
from appliance.estimators.illumination.gauge import Gauge, parse_gauge


def test_gauges_parse_and_describe_themselves():
    assert parse_gauge("grey") == Gauge("grey", 0.5)
    assert parse_gauge("grey:0.3").describe() == {"kind": "grey", "reference": 0.3}
    assert parse_gauge("surface:ground").describe() == {"kind": "surface", "surface": "ground"}
    assert parse_gauge("known").describe() == {"kind": "known"}
    assert parse_gauge("interreflection").label() == "interreflection"


@pytest.mark.parametrize("text, words", [("gray", "one of"), ("grey:x", "number"), ("grey:1.5", "(0, 1)"),
                                         ("surface", "name the surface"), ("known:2", "takes no value")])
def test_bad_gauges_say_what_is_wrong(text, words):
    with pytest.raises(ConfigError, match=words.replace("(", r"\(").replace(")", r"\)")) as caught:
        parse_gauge(text, "--gauge")
    assert "--gauge" in str(caught.value)
