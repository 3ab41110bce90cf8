"""``fieldsense bench eye --fit-confidence`` fits the confidence model on simulated eyes (the harness,
not the runtime, imports the simulator) and reports coefficients for every feature."""

import argparse

from appliance.estimators.eye import confidence as confidence_model
from appliance.harness.bench import BENCHES, eye


def test_eye_confidence_bench_fits_one_coefficient_per_feature():
    assert BENCHES["eye"] == "appliance.harness.bench.eye"
    parser = argparse.ArgumentParser()
    eye.add_arguments(parser)
    args = parser.parse_args(["--fit-confidence", "--scenes", "3", "--scene-frames", "3",
                              "--scenarios", "eye", "--scenario-frames", "4", "--methods", "dt"])
    args.datasets = None
    result = eye.run(args)
    assert len(result["coefficients"]) == len(confidence_model.FEATURES) + 1
    assert 0 < result["right"] <= result["fits"] <= 3 * 3 + 4
    assert any(line.startswith("COEFFICIENTS = ") for line in result["report"])
    assert 0.0 <= result["found_threshold"] <= 1.0
