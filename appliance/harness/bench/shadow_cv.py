"""Settings chosen by cross-validation across two sources: the CDnet video and the simulated
cases. Each candidate in ``GRID`` (overrides of ``best``) runs on both; the candidate with the
highest mean of F, eta and xi on one source is reported on the other (held out), and the figure
on the choosing source is labelled a training figure.

The choosing sources are what a user runs: the CDnet video at its own size (``cdnet``) and the
simulated cases pooled without their light (``sim``: `shadow segment` without ``--light``).
Reported beside, never chosen on: the video at 320x240 (``cdnet@320``, the same video: held out
only when the simulated cases choose) and the simulated cases told their true light (``sim+light``,
held out only when the video chooses).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from concurrent.futures import Executor, Future
from pathlib import Path
from typing import Any

from appliance.estimators.shadow.evaluate import Counts

SIZE = (320, 240)  # the simulated cases are written at the bench's SIM_SIZE, the same
CHOOSERS = ("cdnet", "sim")
SAME_SOURCE = {"cdnet@320": "cdnet", "sim+light": "sim"}  # reported source -> the one it is part of
LIGHT = {"light.reject_distance": 0.3, "light.accept_distance": 0.12}
NO_SLOW = {"foreground.slow_rate": 0.0}
# candidate -> overrides of the `best` preset (which has the slow background at 0.01 / 900 DN^2)
# (since 2026-12-17 round 2 `best` reads KNN's background every 2nd frame, so the slow-background
# candidates below other than `slow t900` do too)
GRID: dict[str, dict[str, Any]] = {
    "h1000": NO_SLOW,  # best as it was before the slow background
    "h1000 light": {**NO_SLOW, **LIGHT},
    "h3000 light": {**NO_SLOW, "foreground.history": 3000, **LIGHT},
    "h1000 t250 light": {**NO_SLOW, "foreground.threshold": 250.0, **LIGHT},
    "javed h1000": {**NO_SLOW, "method": "javed"},
    "slow t400": {"foreground.slow_threshold": 400.0},
    "slow t900": {"foreground.background_every": 1},  # best before 2026-12-17 round 2
    "slow t1600": {"foreground.slow_threshold": 1600.0},
    "slow t900 ghosts": {"foreground.slow_ghosts": True},
    "slow t900 hold1e-4": {"foreground.slow_hold": 1e-4},
    "slow t900 javed": {"method": "javed"},
    "slow t900 bg2": {"physics.fast_sizes": False},  # best of round 2: KNN's background every 2nd frame
    # best: CS re-integration crops widened to fast transform sizes (2026-12-17 round 3: speed)
    "slow t900 bg2 fast": {},
    # fewer objects called shadow (xi: busStation's largest loss of F is object pixels labelled shadow)
    "slow t900 bg2 corr0.6": {"corr_threshold": 0.6},
    "slow t900 bg2 cs20": {"cs_threshold": 20.0},
    # one shadow ratio per scene (consistency.py): enclosed regions of another ratio are object
    # (round 4; `cons` = the test at distance 0.2, enclosed 0.6, below)
    "cons d0.3": {"consistency.distance": 0.3},
    "cons e0.5": {"consistency.enclosed": 0.5},
    "cons e0.7": {"consistency.enclosed": 0.7},
    "cons ratio d0.3": {"consistency.enclosed": None, "consistency.distance": 0.3},
}
# `best` has the consistency test on since 2026-12-17 round 4: the candidates drawn up before it
# keep their meaning (they are the former `best` with their overrides, the test off)
for _name in [n for n in GRID if not n.startswith("cons")]:
    GRID[_name] = {"consistency.on": False, **GRID[_name]}
GRID.update({
    "cons": {},  # best since round 4
    "cons hold1e-4": {"foreground.slow_hold": 1e-4},  # the slow background forgets what left
    "cons hold3e-4": {"foreground.slow_hold": 3e-4},
    "cons ghosts": {"foreground.slow_ghosts": True},
    # the ghost test by outlines (ghosts.py; round 5: the bus stop's parked car that leaves)
    "cons ghost0.7": {"foreground.ghost_edges": 0.7},
    "cons ghost0.85": {"foreground.ghost_edges": 0.85},
    "cons ghostS0.7": {"foreground.ghost_edges": 0.7, "foreground.ghost_standing_only": True},
    "cons ghostS0.85": {"foreground.ghost_edges": 0.85, "foreground.ghost_standing_only": True},
    # a lower KNN threshold (round 5: people in the shade, near the shaded ground's colour)
    "cons t250": {"foreground.threshold": 250.0},
    # KNN's threshold from the camera's noise (noise.py; round 5: MOG2's per-pixel variance)
    "cons noise3": {"foreground.noise_threshold": 3.0},
    "cons noise4": {"foreground.noise_threshold": 4.0},
    "cons noise4 ghost0.85": {"foreground.noise_threshold": 4.0, "foreground.ghost_edges": 0.85},
})
DEFAULT_CANDIDATES = ("slow t900 bg2 fast", "cons", "cons d0.3", "cons e0.7", "cons hold1e-4", "cons ghosts")


def score(s: dict[str, float]) -> float:
    return (s["F"] + s["eta"] + s["xi"]) / 3.0


Pending = dict[tuple[str, str], list[tuple[Future[Any], str]]]


def submit(pool: Executor, args: argparse.Namespace, clips: dict[str, tuple[Path, float]],
           cdnet_job: Callable[..., Any], sim_job: Callable[..., Any]) -> Pending:
    """Start every candidate on the CDnet video (its own size and 320x240) and on each
    simulated case (without and with the light, in one job): the bench's jobs."""

    futures: Pending = {}
    names = [n.strip() for n in args.cv_candidates.split(",") if n.strip()]
    unknown = sorted(set(names) - set(GRID))
    if unknown:
        raise SystemExit(f"bench shadow: unknown --cv-candidates {unknown}; known {sorted(GRID)}")
    for name in names:
        overrides = GRID[name]
        if args.cdnet is not None and (args.cdnet / "input").is_dir():
            for source, size in (("cdnet", None), ("cdnet@320", SIZE)):
                futures[(name, source)] = [(pool.submit(cdnet_job, args.cdnet, size, ["best"],
                                                        args.max_frames, overrides), "best")]
        if clips:
            jobs = [pool.submit(sim_job, case, folder, heading, ["best", "best+light"], overrides)
                    for case, (folder, heading) in clips.items()]
            futures[(name, "sim")] = [(job, "best") for job in jobs]
            futures[(name, "sim+light")] = [(job, "best+light") for job in jobs]
    return futures


def collect(futures: Pending) -> tuple[dict[str, Any], list[str]]:
    """Pool each candidate's counts per source, choose on one source, report on the others."""
    cases = max((len(items) for (_, source), items in futures.items() if source == "sim"), default=0)
    table: dict[str, dict[str, dict[str, float]]] = {}
    for (name, source), items in futures.items():
        total, ms = Counts(), []
        for future, method in items:
            result = future.result()[2][method]
            total.merge(result["counts"])
            ms.append(result["ms_per_frame"])
        table.setdefault(name, {})[source] = {**total.scores(), "ms_per_frame": sum(ms) / len(ms)}
    text = [f"cross-validation (score = mean of F, eta, xi; cdnet = the video at its own size, "
            f"cdnet@320 at {SIZE[0]}x{SIZE[1]}; sim = {cases} cases pooled without their light, "
            "sim+light told it)",
            f"  {'candidate':<24} {'source':<10} {'F':>6} {'eta':>6} {'xi':>6} {'score':>6} {'ms/frame':>9}"]
    for name, sources in table.items():
        for source, s in sources.items():
            text.append(f"  {name:<24} {source:<10} {s['F']:6.3f} {s['eta']:6.3f} {s['xi']:6.3f} "
                        f"{score(s):6.3f} {s['ms_per_frame']:9.1f}")
    folds: dict[str, Any] = {}
    present = {src for v in table.values() for src in v}
    for chooser in (c for c in CHOOSERS if c in present):
        best = max(table, key=lambda n: score(table[n][chooser]))
        train = table[best][chooser]
        for held in sorted(present):
            if chooser in (held, SAME_SOURCE.get(held)):
                continue
            s = table[best][held]
            folds[f"chosen on {chooser}, held-out {held}"] = {"candidate": best, **s}
            text.append(f"  chosen on {chooser}: {best!r} -> held-out {held} F {s['F']:.3f} eta "
                        f"{s['eta']:.3f} xi {s['xi']:.3f} (training figure on {chooser}: F "
                        f"{train['F']:.3f} eta {train['eta']:.3f} xi {train['xi']:.3f})")
    return {"table": table, "folds": folds}, text
