"""Probe (not a default): the real treadmill walk with the knee as a hinge of another form.

The subject model's knee is a hinge whose axis is fixed in the shank, after a calibrated frontal
roll (``R_thigh^T R_shank = Rx(roll) Ry(theta)``). Plug-in-Gait's knee frames fit better a hinge
whose axis is fixed in the thigh, with a constant rotation of the shank after it
(``Ry(theta) Rz(gamma) Rx(alpha)``; see the hinge table of ``benchmarks/hard_validation.py``).
This script fits ``gamma, alpha`` per side on the walk's reference, writes that form into a copy
of the bundled subject URDF (knee origin ``rpy`` = the constant rotation, knee ``axis`` = its
transpose applied to y, which is the same hinge), and runs the estimator on simulated sensors of
the walk with both models: ideal sensors at sigma_dist 0, realistic sensors at 0.02 and 0.1 m
(seeds 0-2), on the recorded reference and on the same motion with rigid legs.

The right knee's fitted axis is 24 deg from the shank's y axis, beyond the 20 deg that
``SubjectModel`` accepts; the probe raises that check to 30 deg for its own run. One recording
decides nothing about a default: this measures what the form would give, for a later change.

    python benchmarks/knee_form.py -o docs/results/knee_form.txt
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))
SIDES = ("left", "right")
CASES = (("ideal", 0.0, (0,)), ("realistic", 0.02, (0, 1, 2)), ("realistic", 0.1, (0, 1, 2)))


def fit_after_hinge(rel: np.ndarray) -> tuple[np.ndarray, float]:
    """``Rz(gamma) Rx(alpha)`` minimising the misfit of ``rel = Ry(theta) C`` (theta best per frame); rad, rms deg."""
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    def misfit(p: np.ndarray) -> np.ndarray:
        m = rel @ Rotation.from_euler("zx", p).as_matrix().T
        theta = np.arctan2(m[:, 0, 2], m[:, 0, 0])
        return (Rotation.from_euler("y", theta[:, None]).inv() * Rotation.from_matrix(m)).magnitude()

    sol = least_squares(misfit, np.zeros(2))
    return sol.x, float(np.degrees(np.sqrt(np.mean(misfit(sol.x) ** 2))))


def write_after_hinge_model(urdf_text: str, rel: dict[str, np.ndarray], path: Path) -> list[str]:
    """The URDF with each knee as ``Ry(theta) C`` (fitted); returns lines describing the fit."""
    from scipy.spatial.transform import Rotation

    lines = []
    for side in SIDES:
        params, rms = fit_after_hinge(rel[side])
        c = Rotation.from_euler("zx", params).as_matrix()
        axis = c.T @ np.array([0.0, 1.0, 0.0])
        rpy = Rotation.from_matrix(c).as_euler("xyz")  # URDF rpy: R = Rz(yaw) Ry(pitch) Rx(roll)
        pattern = re.compile(rf'(<joint name="{side}_knee_flexion".*?<origin xyz="[^"]*" rpy=")[^"]*'
                             rf'("/>\s*<axis xyz=")[^"]*(")', re.S)
        urdf_text, count = pattern.subn(lambda m, rpy=rpy, axis=axis: m.group(1) + " ".join(map(repr, rpy.tolist()))
                                        + m.group(2) + " ".join(map(repr, axis.tolist())) + m.group(3), urdf_text)
        if count != 1:
            raise RuntimeError(f"{side}_knee_flexion not found in the URDF")
        lines.append(f"  {side:5s} gamma {np.degrees(params[0]):6.2f} deg, alpha {np.degrees(params[1]):6.2f} deg; "
                     f"misfit {rms:.2f} deg RMS; axis {np.degrees(np.arccos(np.clip(axis[1], -1, 1))):.1f} deg from "
                     "the shank's y")
    path.write_text(urdf_text)
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("-o", "--output", type=Path)
    args = ap.parse_args(argv)
    import hard_validation as hv

    import ckf_pin.model as model_module
    from ckf_pin import SubjectModel
    from ckf_pin.conventions import SEGMENTS
    from ckf_pin.estimator import Estimator, EstimatorSettings
    from ckf_pin.rigidity import rigid_chain
    from ckf_pin.simulate import SimulationSettings, simulate_trial
    from ckf_pin.trial import read_trial

    base = read_trial(hv._real_sources()["treadmill"], require_sensors=False)
    rot = base.reference.rotations_world
    rel = {}
    for side in SIDES:
        r_t, r_s = rot[:, SEGMENTS.index(f"{side}_thigh")], rot[:, SEGMENTS.index(f"{side}_shank")]
        ok = np.isfinite(r_t).all(axis=(1, 2)) & np.isfinite(r_s).all(axis=(1, 2))
        rel[side] = np.swapaxes(r_t[ok], -1, -2) @ r_s[ok]
    model_module.MAX_KNEE_AXIS_TILT_RAD = np.deg2rad(30.0)  # this probe only (see the docstring)
    out = ["# python benchmarks/knee_form.py",
           "Probe, not a default: the real treadmill walk (Plug-in-Gait) with the knee as Ry(theta) C, the axis",
           "fixed in the thigh (C = Rz(gamma) Rx(alpha) fitted on the walk), against the model's Rx(roll) Ry(theta).",
           "Smoothed CKF-3IMU+D, defaults; knee and hip flexion bias-removed RMSE and knee plain RMSE, deg, mean of",
           "legs and seeds. One recording decides nothing about a default.", "Fit:"]
    with tempfile.TemporaryDirectory() as tmp:
        urdf = Path(tmp) / "subject_after_hinge.urdf"
        out += write_after_hinge_model(Path(base.model_path).read_text(), rel, urdf)
        models = {"roll before (model)": SubjectModel.from_urdf(base.model_path),
                  "rotation after": SubjectModel.from_urdf(urdf)}
    out.append(f"{'reference':10s} {'sensors':10s} {'sigma':>5s}  {'knee form':20s} {'knee br':>7s} {'hip br':>7s} "
               f"{'knee':>7s}")
    for rigid in (False, True):
        for condition, sigma, seeds in CASES:
            for name, model in models.items():
                ref = base.reference
                if rigid:
                    ref = dataclasses.replace(ref, points_world=rigid_chain(
                        ref.points_world, ref.rotations_world, {s: model.thigh_length_m(s) for s in SIDES},
                        {s: model.shank_length_m(s) for s in SIDES}))
                scores = []
                for seed in seeds:
                    sim = (SimulationSettings(sigma_dist_m=sigma, imu_noise="none", seed=seed) if condition == "ideal"
                           else SimulationSettings(sigma_dist_m=sigma, seed=seed, **hv.realistic_sensors()))
                    trial = simulate_trial(base.time_s, base.sampling_rate_hz, ref, model, sim, name="treadmill",
                                           movement="walk")
                    sc = hv.score(Estimator(EstimatorSettings()).estimate(trial, model), trial)
                    scores.append((sc["knee_flexion_br"], sc["hip_flexion_br"], sc["knee_flexion_rmse"]))
                knee, hip, plain = np.mean(scores, axis=0)
                out.append(f"{'rigid legs' if rigid else 'recorded':10s} {condition:10s} {sigma:5.2f}  {name:20s} "
                           f"{knee:7.2f} {hip:7.2f} {plain:7.2f}")
    text = "\n".join(out) + "\n"
    print(text, end="")
    if args.output:
        args.output.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
