"""``fieldsense bench appliance`` on a light site for about two seconds: keys and sane values."""

import argparse
import json

import pytest

from appliance.harness.bench import BENCHES
from appliance.harness.bench import appliance as bench

CONFIG = """
[site]
name = "bench-test"
[loop]
rate_hz = 30.0
[devices.cam]
url = "sim://testcard?seed=1&fps=30"
[devices.arm]
url = "sim://tracker"
[estimators.scene_stats]
camera = "cam"
rate_hz = 10.0
[estimators.slow_stats]
type = "scene_stats"
camera = "cam"
rate_hz = 5.0
worker = "thread"
[estimators.proc_stats]
type = "scene_stats"
camera = "cam"
rate_hz = 5.0
worker = "process"
[estimators.gesture]
tracker = "arm"
[outputs.modbus_tcp]
bind = "127.0.0.1"
port = 5020
"""


def _bench(tmp_path, *extra: str, warmup: str = "3", config: str = CONFIG) -> dict:
    """The bench on ``config`` for 2 s after ``warmup`` s (which covers the process worker's
    start, a fresh interpreter), without the soak and fault suites (their own tests run them)."""
    path = tmp_path / "site.toml"
    path.write_text(config)
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    return bench.run(parser.parse_args(["--config", str(path), "--seconds", "2", "--warmup", warmup,
                                        *extra, "--soak-hours", "0", "--no-faults"]))


def test_the_bench_reports_ticks_estimators_and_cpu(tmp_path):
    figures = _bench(tmp_path, "--wall-offset-h", "1.5")
    assert BENCHES["appliance"] == "appliance.harness.bench.appliance"
    json.dumps(figures)  # --json prints it as one object
    assert figures["soak"]["skipped"] and figures["faults"]["skipped"]  # their own tests run them
    assert 0 < figures["tick_rate_hz"] <= 31.0
    assert 0 < figures["p99_tick_ms"] <= figures["worst_tick_ms"]
    assert figures["ticks"] > 10 and figures["overruns"] >= 0 and figures["skipped_ticks"] >= 0
    assert set(figures["estimators"]) == {"scene_stats", "slow_stats", "proc_stats", "gesture"}
    for name, e in figures["estimators"].items():
        assert e["runs"] > 0 and e["mean_ms"] > 0 and e["p99_ms"] >= 0, name
        assert 0 < e["achieved_rate_hz"] <= e["declared_rate_hz"] * 1.1, name
        assert e["errors"] == 0 and e["busy_skips"] >= 0, name
    kinds = {name: e["worker"] for name, e in figures["estimators"].items()}
    assert kinds == {"scene_stats": "inline", "slow_stats": "thread", "proc_stats": "process",
                     "gesture": "inline"}
    assert figures["estimators"]["proc_stats"]["cpu_ms_per_run"] is None or \
        figures["estimators"]["proc_stats"]["cpu_ms_per_run"] >= 0
    assert figures["wall_offset_h"] == 1.5
    cpu = figures["cpu"]
    assert cpu["process_cores"] > 0 and cpu["machine_cores"] >= 1
    assert cpu["children_cores"] >= 0 and cpu["total_cores"] >= cpu["process_cores"]
    assert "MainThread" in cpu["threads_cores"] or cpu["threads_cores"]
    assert set(figures["devices"]) == {"cam", "arm"}
    assert any("ticks:" in line for line in figures["report"])
    assert list(figures)[:8].count("tick_rate_hz") == list(figures)[:8].count("p99_tick_ms") == 1


def test_the_bench_reports_device_rates_result_ages_and_memory(tmp_path):
    figures = _bench(tmp_path)
    cam, arm = figures["devices"]["cam"], figures["devices"]["arm"]
    assert cam["kind"] == "camera" and cam["size"] == "640x480" and 0 < cam["rate_hz"] <= 33
    assert arm["kind"] == "tracker" and arm["size"] is None and 0 < arm["records_per_s"] <= 130
    for name, e in figures["estimators"].items():
        assert e["result_age_limit_ms"] == 2000.0 / e["declared_rate_hz"], name
        assert e["max_result_age_ms"] >= 1000.0 / e["declared_rate_hz"] * 0.9, name  # >= 1 period
        assert e["result_age_ok"] == (e["max_result_age_ms"] <= e["result_age_limit_ms"] + 1e-3), name
        assert e["max_data_age_ms"] >= 0 and e["rate_rule"] == "" and e["enabled"], name
    stale = sorted(n for n, e in figures["estimators"].items() if not e["result_age_ok"])
    assert figures["stale_results"] == stale and figures["result_ages_ok"] == (not stale)
    memory = figures["memory"]
    assert memory["samples"] >= 2 and memory["rss_start_mb"] > 50 and memory["rss_end_mb"] > 50
    assert memory["workers_rss_end_mb"] > 10  # proc_stats runs in a worker process
    assert isinstance(memory["rss_slope_mb_per_min"], float)
    report = "\n".join(figures["report"])
    assert "result ages" in report and "devices: cam" in report and "memory: this process" in report


def test_the_bench_reports_frame_gaps_render_times_and_collector_pauses(tmp_path):
    figures = _bench(tmp_path, warmup="2")
    cam, arm = figures["devices"]["cam"], figures["devices"]["arm"]
    assert cam["longest_frame_gap_ms"] >= 1000.0 / 30 * 0.5  # frames 1/30 s apart, or more
    assert "longest_frame_gap_ms" not in arm and "render" not in arm
    render = cam["render"]
    assert 30 <= render["renders"] <= 2 * 33  # the measured run's renders only
    assert 0 < render["p99_render_ms"] <= render["longest_render_ms"]
    assert 0 <= render["p99_render_cpu_ms"] <= render["longest_render_cpu_ms"]
    gc_figures = figures["gc"]
    assert gc_figures["frozen_objects"] > 1000  # the start-up's objects, frozen by Appliance.start
    for generation in range(3):
        pauses = gc_figures[f"gen{generation}"]
        assert pauses["collections"] >= 0 and pauses["total_ms"] >= pauses["longest_ms"] >= 0
    assert gc_figures["gen0"]["collections"] > 0  # two seconds of ticks allocate
    report = "\n".join(figures["report"])
    assert "stalls: cam longest gap between frames" in report and "garbage collector: gen0" in report


def test_the_bench_counts_the_cpu_and_memory_of_render_processes(tmp_path):
    figures = _bench(tmp_path, config=CONFIG.replace("fps=30", "fps=30&render=process"))
    cpu = figures["cpu"]
    assert cpu["threads_cores"].get("process render-cam", 0) > 0  # the child renders the frames
    assert "device-cam" not in cpu["threads_cores"] or \
        cpu["threads_cores"]["device-cam"] < cpu["threads_cores"]["process render-cam"]
    assert cpu["children_cores"] >= cpu["threads_cores"]["process render-cam"]
    assert cpu["total_cores"] == cpu["process_cores"] + cpu["children_cores"]
    assert figures["memory"]["workers_rss_end_mb"] > 20  # proc_stats's worker and the render child
    render = figures["devices"]["cam"]["render"]
    assert render["renders"] >= 30 and render["longest_render_cpu_ms"] > 0  # the child's CPU


def test_the_modbus_port_is_replaced_unless_kept(tmp_path):
    path = tmp_path / "site.toml"
    path.write_text(CONFIG)
    assert bench.load_config(path, 0).outputs["modbus_tcp"].port == 0
    assert bench.load_config(path, -1).outputs["modbus_tcp"].port == 5020
    assert bench.load_config(None, 0).outputs["modbus_tcp"].port == 0  # the built-in site


def test_the_wall_time_moves_the_wall_clock_to_a_utc_time_of_day():
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    noon = bench.wall_offset_h(parser.parse_args(["--wall-time", "11:30"]), now=86400.0 * 20000 + 3600.0)
    assert noon == 10.5  # from 01:00 UTC
    late = bench.wall_offset_h(parser.parse_args(["--wall-time", "00:15"]), now=86400.0 * 20000 + 3600.0)
    assert late == -0.75  # the same day, earlier
    assert bench.wall_offset_h(parser.parse_args(["--wall-offset-h", "3"])) == 3.0
    with pytest.raises(SystemExit):
        parser.parse_args(["--wall-time", "25:00"])
