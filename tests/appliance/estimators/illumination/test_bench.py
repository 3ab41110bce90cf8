import argparse

from appliance.harness.bench import illumination


def _args(*extra: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    illumination.add_arguments(parser)
    return parser.parse_args(["--frames", "1", "--sequences", "1", "--scale", "0.25", "--samples", "120",
                              "--renderer", "fast", *extra])


def test_bench_reports_every_figure():
    figures = illumination.run(_args())
    for name in ("known", "known_no_bounce", "estimate", "estimate_tracking"):
        f = figures[name]
        assert f["frames"] == 1 and f["estimates_per_s"] > 0
        if f["scored"]:
            assert {"ratio_r_median_pct", "ratio_b_p95_pct", "sun_chroma_p95", "sky_chroma_median",
                    "direction_deg_p95"} <= set(f)
    assert any("x the paper's 10/s" in line for line in figures["report"])
    assert "fast renderer" in figures["report"][0]


def test_rendered_sequences_are_kept_and_reused(tmp_path):
    args = _args("--work", str(tmp_path))
    folder = illumination.render_sequence(0, args, tmp_path)
    frame = folder / "frames" / "000000.png"
    assert frame.is_file() and (folder / "frames_noball" / "000000.png").is_file()
    assert (folder / "scene.toml").is_file() and (folder / "truth.csv").is_file()
    written = frame.stat().st_mtime_ns
    assert illumination.render_sequence(0, args, tmp_path) == folder
    assert frame.stat().st_mtime_ns == written  # the same settings: not rendered again
    other = illumination.render_sequence(0, _args("--work", str(tmp_path), "--frames", "2"), tmp_path)
    assert (other / "frames" / "000001.png").is_file()


def test_speed_bench_runs_each_mode_over_a_sequence(sequence):
    parser = argparse.ArgumentParser()
    illumination.add_arguments(parser)
    figures = illumination.run(parser.parse_args(["--speed", str(sequence), "--samples", "120"]))
    for mode in ("known", "cold", "tracking"):
        assert figures[mode]["per_cpu_s_median"] > 0 and figures[mode]["direction_p95_deg"] < 5
    assert figures["known"]["direction_median_deg"] < 0.01  # the sun from time and site
    assert any(line.startswith("tracking:") for line in figures["report"])
