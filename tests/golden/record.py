"""Record the golden estimates that the filter core must reproduce (issue 9, item 7).

Run once, from the commit *before* the filter-core rewrite (30653e5; that commit's
``Estimator`` took ``engine="compiled"``, the only engine today), as

    python tests/golden/record.py

It writes three synthetic trials (``trials/<case>/``, with their own copy of the
subject model, so later simulator or template changes do not move them) and, for
each trial and a set of estimator settings, the constrained states, covariance
diagonals and counters (``<case>__<config>.npz``). ``tests/test_golden.py``
reads the trials back and checks that the current core reproduces every state to
1e-9 m. An intended change of the numbers re-records the files in the commit
that explains it.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
TRIALS = HERE / "trials"

# settings per config name; every key is an EstimatorSettings field of the recording commit
CONFIGS = {
    "d-default": {},
    "imu-default": {"algorithm": "ckf-3imu"},
    "d-paper": {"paper": True},
    "d-projection": {"solver": "projection"},
    "d-sigma-noise": {"distance_noise": "sigma"},
}
EXAMPLE_MODEL = HERE / "treadmill_walk_hinge.urdf"
"""The bundled example's subject model as recorded (before its knee frontal offsets were calibrated)."""
# case -> (movement or "example", duration s, seed, simulation settings)
CASES = {
    "example": None,
    "walk-dropouts-outliers": ("walk", 12.0, 1, {"sigma_dist_m": 0.0, "dropout_fraction": 0.2,
                                                 "outlier_fraction": 0.03, "outlier_factor": 0.7,
                                                 "seed": 1}),
    "jog-noisy": ("jog", 12.0, 2, {"sigma_dist_m": 0.2, "imu_noise": "bmi160", "outlier_fraction": 0.01,
                                   "seed": 2}),
    "high-knee-jog": ("high-knee-jog", 10.0, 3, {"sigma_dist_m": 0.05, "dropout_fraction": 0.05, "seed": 3}),
}


def make_trials() -> None:
    from ckf_pin.urdf import template_path

    from ckf_pin import SubjectModel
    from ckf_pin.movements import synthesize
    from ckf_pin.simulate import SimulationSettings, simulate_trial
    from ckf_pin.trial import read_trial, write_trial

    if TRIALS.exists():
        shutil.rmtree(TRIALS)
    TRIALS.mkdir(parents=True)
    shutil.copy(template_path(), TRIALS / "subject.urdf")
    model = SubjectModel.from_urdf(TRIALS / "subject.urdf")
    for case, spec in CASES.items():
        if spec is None:
            continue
        movement, duration, seed, sim = spec
        ref = synthesize(movement, model, duration_s=duration, seed=seed)
        trial = simulate_trial(ref.time_s, 100.0, ref.reference, model, SimulationSettings(**sim), name=case,
                               movement=movement)
        write_trial(TRIALS / case, trial, model_file="../subject.urdf")
        read_trial(TRIALS / case)  # the written trial is valid


def record() -> None:
    from ckf_pin.examples import example_path

    from ckf_pin import SubjectModel
    from ckf_pin.estimator import Estimator, EstimatorSettings
    from ckf_pin.trial import read_trial

    for case in CASES:
        trial = read_trial(example_path("treadmill_walk") if case == "example" else TRIALS / case)
        model = SubjectModel.from_urdf(EXAMPLE_MODEL if case == "example" else trial.model_path)
        for config, kwargs in CONFIGS.items():
            result = Estimator(EstimatorSettings(**kwargs)).estimate(trial, model)
            names = sorted(result.counters)
            np.savez_compressed(HERE / f"{case}__{config}.npz", state=result.state,
                                covariance_diagonal=result.covariance_diagonal,
                                counter_names=np.array(names), counters=np.array([result.counters[n] for n in names]))
            print(case, config, result.counters)


if __name__ == "__main__":
    if "--record-only" not in sys.argv:
        make_trials()
    record()
