import argparse

from appliance.harness.bench import illumination


def test_bench_reports_every_figure():
    parser = argparse.ArgumentParser()
    illumination.add_arguments(parser)
    figures = illumination.run(parser.parse_args(["--frames", "1", "--sequences", "1", "--scale", "0.25",
                                                  "--samples", "120"]))
    for name in ("known", "known_no_bounce", "estimate", "estimate_tracking"):
        f = figures[name]
        assert f["frames"] == 1 and f["estimates_per_s"] > 0
        if f["scored"]:
            assert {"ratio_r_median_pct", "ratio_b_p95_pct", "sun_chroma_p95", "sky_chroma_median",
                    "direction_deg_p95"} <= set(f)
    assert any("x the paper's 10/s" in line for line in figures["report"])
