"""The real treadmill walk with three forms of the knee hinge: what the fitted hinge buys.

``import-c3d`` now fits each knee as a hinge whose axis is fixed in both segments
(``Rz Rx Ry(theta) Rz Rx``, :func:`ckf_pin.calibration.fit_knee_hinges`; the bundled subject URDF
carries it). This script compares it, on the same subject, with the two special cases measured
before: the frontal offset (``Rx(offset) Ry(theta)``, the axis fixed in the shank; the former
form) and a constant rotation after the hinge only (``Ry(theta) Rz Rx``, the axis fixed in the
thigh as Plug-in-Gait's knee flexion is), each written into a copy of the URDF. The estimator runs
on simulated sensors of the walk with each model: ideal sensors at sigma_dist 0, realistic sensors
at 0.02 and 0.1 m (seeds 0-2), on the recorded reference and on the same motion with rigid legs.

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
    from ckf_pin.calibration.knee_alignment import hinge_residual
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    def misfit(p: np.ndarray) -> np.ndarray:
        return hinge_residual(rel, np.eye(3), Rotation.from_euler("zx", p).as_matrix())[0]

    sol = least_squares(misfit, np.zeros(2))
    return sol.x, float(np.degrees(np.sqrt(np.mean(misfit(sol.x) ** 2))))


def write_knee_model(urdf_text: str, knees: dict[str, tuple[np.ndarray, np.ndarray]], path: Path) -> None:
    """The URDF with each knee joint's origin rotation (matrix) and axis replaced."""
    from scipy.spatial.transform import Rotation

    for side, (origin, axis) in knees.items():
        rpy = Rotation.from_matrix(origin).as_euler("xyz")  # URDF rpy: R = Rz(yaw) Ry(pitch) Rx(roll)
        pattern = re.compile(rf'(<joint name="{side}_knee_flexion".*?<origin xyz="[^"]*" rpy=")[^"]*'
                             rf'("/>\s*<axis xyz=")[^"]*(")', re.S)
        urdf_text, count = pattern.subn(lambda m, rpy=rpy, axis=axis: m.group(1) + " ".join(map(repr, rpy.tolist()))
                                        + m.group(2) + " ".join(map(repr, np.asarray(axis).tolist())) + m.group(3),
                                        urdf_text)
        if count != 1:
            raise RuntimeError(f"{side}_knee_flexion not found in the URDF")
    path.write_text(urdf_text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("-o", "--output", type=Path)
    args = ap.parse_args(argv)
    import hard_validation as hv
    from ckf_pin.calibration import fit_knee_hinges, format_knee_hinges, knee_frontal_offsets_deg
    from scipy.spatial.transform import Rotation

    from ckf_pin import SubjectModel
    from ckf_pin.conventions import SEGMENTS, rot_x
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
    offsets = knee_frontal_offsets_deg(base.reference.points_world, rot)
    y = np.array([0.0, 1.0, 0.0])
    forms = {"frontal offset": {s: (rot_x(np.radians(offsets[s])), y) for s in SIDES}}
    out = ["# python benchmarks/knee_form.py",
           "The real treadmill walk (Plug-in-Gait) with three knee hinges of the same subject: the frontal offset",
           "Rx(offset) Ry(theta) (axis fixed in the shank), a rotation after the hinge only Ry(theta) Rz Rx (axis",
           "fixed in the thigh) and the fitted hinge Rz Rx Ry(theta) Rz Rx (the model import-c3d writes).",
           "Smoothed CKF-3IMU+D, defaults; knee and hip flexion bias-removed RMSE and knee plain RMSE, deg, mean of",
           "legs and seeds.", "Fits:"]
    after = {}
    for side in SIDES:
        params, rms = fit_after_hinge(rel[side])
        c = Rotation.from_euler("zx", params).as_matrix()
        after[side] = (c, c.T @ y)
        out.append(f"  rotation after only, {side:5s}: z {np.degrees(params[0]):6.2f} deg, "
                   f"x {np.degrees(params[1]):6.2f} deg; misfit {rms:.2f} deg RMS")
    forms["rotation after only"] = after
    out += ["  " + line for line in format_knee_hinges(fit_knee_hinges(base.reference.points_world, rot)).splitlines()]
    models = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, knees in forms.items():
            urdf = Path(tmp) / f"{name.replace(' ', '_')}.urdf"
            write_knee_model(Path(base.model_path).read_text(), knees, urdf)
            models[name] = SubjectModel.from_urdf(urdf)
    models["fitted hinge (model)"] = SubjectModel.from_urdf(base.model_path)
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
