"""The ``ckf-pin`` command line.

Exit codes: 0 success, 2 bad input (message names file, field and expectation) or a
failure of the machine's (permissions, a full disk: OSError), 1 unexpected failure, 130
interrupted (Ctrl-C), 143 terminated (SIGTERM; temporary files are removed as for Ctrl-C).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence

from . import __version__
from .errors import CkfPinError

_COMMANDS: dict[str, Callable[[argparse.ArgumentParser], None]] = {}


def command(name: str):
    """Register a sub-command: ``fn(subparser)`` adds its arguments and sets ``func``."""
    def deco(fn):
        _COMMANDS[name] = fn
        return fn
    return deco


def _xyz(text: str) -> list[float]:
    parts = text.replace(",", " ").split()
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected three numbers 'x,y,z' in metres, got {text!r}")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected three numbers 'x,y,z' in metres, got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected three finite numbers 'x,y,z' in metres, got {text!r}")
    return values


def _finite_float(text: str, not_a_number: str, not_finite: str) -> float:
    """``float(text)``, finite; else argparse's error "expected ..., got 'text'" with the words given."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {not_a_number}, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected {not_finite}, got {text!r}")
    return value


def _finite(text: str) -> float:
    """argparse type: a finite number (not nan or inf)."""
    return _finite_float(text, "a number", "a finite number")


def _at_most(limit: float, base: Callable[[str], float]) -> Callable[[str], float]:
    """argparse type: ``base`` and at most ``limit`` (a huge value is a typo or a unit error)."""
    def check(text: str) -> float:
        value = base(text)
        if value > limit:
            raise argparse.ArgumentTypeError(f"expected at most {limit:g}, got {text!r}")
        return value
    check.__name__ = base.__name__
    return check


def _non_negative(text: str) -> float:
    """argparse type: a finite number >= 0 (argparse names the option in its error)."""
    value = _finite_float(text, "a number >= 0", "a number >= 0")
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return value


def _positive(text: str) -> float:
    """argparse type: a finite number > 0."""
    value = _non_negative(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return value


def _seed(text: str) -> int:
    """argparse type: a random seed, an integer >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}")
    return value


def _fraction(text: str) -> float:
    """argparse type: a number within [0, 1]."""
    value = _non_negative(text)
    if value > 1:
        raise argparse.ArgumentTypeError(f"expected a fraction within [0, 1], got {text!r}")
    return value


@command("calibrate")
def _calibrate_parser(p: argparse.ArgumentParser) -> None:
    p.description = (
        "Write a subject-scaled URDF: from stature and sex (Dumas 2007 ratios), from measured "
        "lengths, from a subject TOML file, or from an optical recording (--from-c3d). "
        "Measured lengths override predicted ones. Nothing is written if a value is implausible.")
    src = p.add_argument_group("sources")
    src.add_argument("--height", type=_finite, metavar="M", help="stature, m")
    src.add_argument("--sex", choices=["male", "female"])
    src.add_argument("--subject", metavar="TOML", help="subject file with the same keys (height_m, thigh_m, ...)")
    src.add_argument("--from-c3d", metavar="C3D", help="calibrate from an optical recording")
    lengths = p.add_argument_group("measured lengths (m)")
    lengths.add_argument("--pelvis-width", type=_finite, metavar="M", help="hip joint centre distance")
    for seg in ("thigh", "shank"):
        lengths.add_argument(f"--{seg}", type=_finite, metavar="M", help=f"{seg} length, both sides")
        for side in ("left", "right"):
            lengths.add_argument(f"--{side}-{seg}", type=_finite, metavar="M")
    sensors = p.add_argument_group(
        "sensor positions in their segment frame (m; write --pelvis-imu=-0.1,0,0.05 for negative x)")
    for sensor in ("pelvis", "left-shank", "right-shank"):
        sensors.add_argument(f"--{sensor}-imu", type=_xyz, metavar="X,Y,Z")
    p.add_argument("--knee-alignment-from", metavar="TRIAL_DIR",
                   help="fit each knee's hinge (its axis in the thigh and shank frames) to this trial's optical "
                        "reference (--from-c3d fits it to the recording itself)")
    p.add_argument("--name", default=None, help="robot name in the URDF (default: subject; with --subject, the "
                                                 "file's name)")
    p.add_argument("--output", "-o", required=True, metavar="URDF", help="file to write")
    p.set_defaults(func=_run_calibrate)


def _run_calibrate(args: argparse.Namespace) -> int:
    from .calibration import dimensions_from_inputs, dimensions_from_toml, write_subject_urdf

    sensors = {k: v for k, v in (("pelvis", args.pelvis_imu), ("left_shank", args.left_shank_imu),
                                 ("right_shank", args.right_shank_imu)) if v is not None}
    from .trial import trial_files

    read_from_trial = [] if not args.knee_alignment_from else [  # not its model: calibrate may replace that
        f for f in trial_files(args.knee_alignment_from) if f.suffix.lower() != ".urdf"]
    _output_file(args.output, [p for p in (args.subject, args.from_c3d) if p] + read_from_trial, args.force)
    given = [f"--{k.replace('_', '-')}" for k in ("height", "sex", "pelvis_width", "thigh", "shank", "left_thigh",
                                                   "right_thigh", "left_shank", "right_shank", "pelvis_imu",
                                                   "left_shank_imu", "right_shank_imu")
             if getattr(args, k) is not None]
    if args.subject and args.name is not None:
        given.append("--name")
    source = "--from-c3d" if args.from_c3d else "--subject" if args.subject else None
    if source is not None and (given or (args.from_c3d and args.subject)):
        from .errors import InputError

        raise InputError("command line", (given or ["--subject"])[0],
                         f"not used with {source} (the {'recording' if args.from_c3d else 'subject file'} gives "
                         "the subject; put the value in the subject file, or give the measurements without it)")
    if args.from_c3d:
        from .c3d import calibrate_from_c3d

        dims = calibrate_from_c3d(args.from_c3d, name=args.name or "subject")
    elif args.subject:
        dims = dimensions_from_toml(args.subject)
    else:
        dims = dimensions_from_inputs(
            height_m=args.height, sex=args.sex, pelvis_width_m=args.pelvis_width,
            thigh_m=args.thigh, shank_m=args.shank, left_thigh_m=args.left_thigh,
            right_thigh_m=args.right_thigh, left_shank_m=args.left_shank,
            right_shank_m=args.right_shank, sensor_position_m=sensors, name=args.name or "subject")
    if args.knee_alignment_from:
        from dataclasses import replace

        from .calibration import fit_knee_hinge_deg
        from .errors import InputError
        from .trial import read_trial

        ref_trial = read_trial(args.knee_alignment_from, require_sensors=False)
        if ref_trial.reference is None:
            raise InputError(args.knee_alignment_from, "reference", "no reference.csv; --knee-alignment-from needs "
                             "a trial with an optical reference (import-c3d, import-mocap)")
        hinges = fit_knee_hinge_deg(ref_trial.reference.points_world, ref_trial.reference.rotations_world,
                                    str(args.knee_alignment_from))
        dims = replace(dims, knee_frontal_offset_deg={}, knee_hinge_deg=hinges).validate(str(args.knee_alignment_from))
    out = write_subject_urdf(dims, args.output)
    print(f"wrote {out}: pelvis width {dims.pelvis_width_m:.3f} m, thigh L/R "
          f"{dims.thigh_m['left']:.3f}/{dims.thigh_m['right']:.3f} m, shank L/R "
          f"{dims.shank_m['left']:.3f}/{dims.shank_m['right']:.3f} m, {_knee_hinge_text(dims)}")
    return 0


def _knee_hinge_text(dims) -> str:
    """The subject's knee hinges in words (a frontal offset alone is the thigh x)."""
    from .calibration import hinge_text

    return "knee hinge L " + ", R ".join(hinge_text(dims.knee_hinge_of(side)) for side in ("left", "right"))


@command("import-c3d")
def _import_parser(p: argparse.ArgumentParser) -> None:
    p.description = ("Import an optical recording (C3D: Plug-in-Gait outputs, or the lower-body markers) as a "
                     "trial's reference.csv, with a subject URDF calibrated from the same recording. Treadmill "
                     "belt motion is removed.")
    p.add_argument("recording", metavar="RECORDING.c3d")
    p.add_argument("--output", "-o", required=True, metavar="TRIAL_DIR")
    p.add_argument("--cutoff-hz", type=_at_most(1e4, _non_negative), default=10.0,
                   help="low-pass of the optical data (0 = none)")
    p.add_argument("--source", default="auto", choices=["auto", "plug-in-gait", "markers"],
                   help="Plug-in-Gait segment outputs (auto: when present) or the lower-body markers")
    p.add_argument("--movement", default="walk")
    p.set_defaults(func=_run_import)


def _run_import(args: argparse.Namespace) -> int:
    from pathlib import Path

    import numpy as np

    from .c3d import dimensions_from_recording, read_c3d
    from .calibration import write_subject_urdf
    from .checks import check_min_samples
    from .safeio import atomic_directory
    from .trial import Trial, write_trial

    out = Path(args.output)
    _output_trial(out, ["reference.csv", "subject.urdf", "trial.toml"], [args.recording], args.force)
    rec = read_c3d(args.recording, cutoff_hz=args.cutoff_hz, source=args.source)
    check_min_samples(args.recording, len(rec.time_s), rec.sampling_rate_hz, "the recording")
    dims = dimensions_from_recording(rec, name=out.name, source=args.recording)
    trial = Trial(time_s=rec.time_s, sampling_rate_hz=rec.sampling_rate_hz, reference=rec.reference,
                  name=out.name, movement=args.movement, events=rec.events)
    with atomic_directory(out, force=True) as staging:
        write_subject_urdf(dims, staging / "subject.urdf")
        write_trial(staging, trial, model_file="subject.urdf")
    print(f"wrote {out}/reference.csv ({len(rec.time_s)} samples at {rec.sampling_rate_hz:g} Hz from "
          f"{rec.time_s[0]:.3f} s), {out}/subject.urdf, {out}/trial.toml; belt velocity removed: "
          f"{np.round(rec.belt_velocity_m_s, 3).tolist()} m/s")
    if rec.events is not None:
        print(f"wrote {out}/events.csv: {len(rec.events)} foot strikes and foot offs")
    print(f"fitted from the segment orientations: {_knee_hinge_text(dims)}")
    from .rigidity import reference_rigidity

    rig = reference_rigidity(rec.reference.points_world)
    if all(r["thigh_m"] is not None for r in rig.values()):
        print("note: the reference's legs are not rigid (ckf_pin.rigidity): hip-knee length range "
              + " / ".join(f"{1e3 * r['thigh_m']['range']:.0f}" for r in rig.values()) + " mm, knee-ankle "
              + " / ".join(f"{1e3 * r['shank_m']['range']:.0f}" for r in rig.values()) + " mm (left / right); "
              "exact pelvis-ankle distances imply a knee angle off by "
              + " / ".join(f"{r['implied_knee_rmse_deg']:.1f}" for r in rig.values())
              + " deg RMS through a rigid model, a floor for any validation against this reference")
    return 0


@command("synth")
def _synth_parser(p: argparse.ArgumentParser) -> None:
    from .movements import MOVEMENTS

    p.description = ("Write a synthetic reference motion (C² smooth; hop-in-place's landings are smoothed impacts) "
                     "of a movement of the paper's Table I, of everyday life or of exercise through the subject "
                     "model (reference.csv with ground-truth stationary-foot flags, trial.toml, a copy of the "
                     "model). Movements: " + ", ".join(MOVEMENTS) + ".")
    p.add_argument("movement", metavar="MOVEMENT", choices=list(MOVEMENTS))
    p.add_argument("--model", required=True, metavar="URDF")
    p.add_argument("--duration", type=_positive, metavar="S",
                   help="seconds (default 30; 300 for 5-minute-walk, 120 for walk-and-stand, 60 for "
                        "figure-of-eight and zig-zag)")
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--rate", type=_positive, default=100.0, metavar="HZ")
    p.add_argument("--standing-start", type=_non_negative, default=0.0, metavar="S",
                   help="seconds of quiet standing before the movement (for run --init standing)")
    p.add_argument("--knee-non-hinge-deg", type=_non_negative, default=0.0, metavar="DEG",
                   help="knee internal rotation coupled to flexion (screw-home, up to DEG at 30 deg flexion) "
                        "and adduction (up to DEG/2 at 90 deg); 0 (default): hinge knees")
    p.add_argument("--output", "-o", required=True, metavar="TRIAL_DIR")
    p.set_defaults(func=_run_synth)


def _run_synth(args: argparse.Namespace) -> int:
    import shutil
    from pathlib import Path

    from .model import SubjectModel
    from .movements import synthesize
    from .safeio import atomic_directory, atomic_file
    from .trial import write_trial

    out = Path(args.output)
    _output_trial(out, ["reference.csv", "subject.urdf", "trial.toml"], [args.model], args.force)
    _check_synth_length(args)
    model = SubjectModel.from_urdf(args.model)
    trial = synthesize(args.movement, model, duration_s=args.duration, seed=args.seed, rate_hz=args.rate,
                       standing_start_s=args.standing_start, knee_non_hinge_deg=args.knee_non_hinge_deg)
    with atomic_directory(out, force=True) as staging:
        with atomic_file(staging / "subject.urdf") as tmp:
            if model.knees_are_plain_hinges:
                shutil.copyfile(args.model, tmp)
            else:  # the reference was made with plain hinges: the trial's model must be the same
                from .calibration import plain_hinge_urdf

                tmp.write_text(plain_hinge_urdf(args.model))
        write_trial(staging, trial, model_file="subject.urdf")
    if not model.knees_are_plain_hinges:
        print(f"note: the movement library's knees are plain hinges; {out}/subject.urdf is {args.model} with its "
              "knees made plain hinges (same lengths and sensor frames), the model this reference is made with")
    if args.duration is not None and trial.n_samples > round(args.duration * args.rate) + 1:
        print(f"note: {args.movement} needs {trial.n_samples / args.rate:.1f} s to complete; written that long, not "
              f"the {args.duration:g} s of --duration")
    print(f"wrote {out}: {args.movement}, {trial.n_samples} samples at {args.rate:g} Hz (seed {args.seed})")
    return 0


@command("simulate")
def _simulate_parser(p: argparse.ArgumentParser) -> None:
    p.description = ("Simulate the three IMUs and pelvis-ankle distances from a trial's reference.csv "
                     "(writes pelvis.csv, left_shank.csv, right_shank.csv, distances.csv).")
    p.add_argument("trial", metavar="TRIAL_DIR")
    p.add_argument("--model", metavar="URDF", help="subject model (default: the trial's [subject] model)")
    p.add_argument("--sigma-dist", type=_non_negative, default=0.1, metavar="M", help="distance noise std, m")
    p.add_argument("--imu-noise", default="bmi160", choices=["bmi160", "none"])
    p.add_argument("--orientation", default="true", choices=["true", "vqf", "none"],
                   help="quaternion columns: true orientation, VQF on the noisy signals, or none")
    p.add_argument("--orientation-error-deg", type=_non_negative, default=0.0, metavar="DEG",
                   help="slowly varying error of the stated orientation, RMS angle (mostly heading); needs "
                        "--orientation true; 0 (default): none")
    p.add_argument("--orientation-error-tau", type=_positive, default=20.0, metavar="S",
                   help="time constant of that error, s (default 20)")
    p.add_argument("--gyro-bias-dps", type=_non_negative, default=None, metavar="DPS",
                   help="std of the constant gyroscope bias per axis, deg/s (default: the noise model's, "
                        "0.1 for bmi160)")
    p.add_argument("--sensor-offsets", action="store_true",
                   help="random sensor positions on the segment surfaces (sacrum; shank 5-10 cm off the axis, "
                        "40-70%% down) and random mountings, stated in trial.toml")
    p.add_argument("--misalignment-deg", type=_non_negative, default=0.0,
                   help="random mounting error per sensor, not stated in the trial (it must be calibrated)")
    p.add_argument("--shank-wobble", type=_non_negative, default=0.0, metavar="M_S2",
                   help="std per axis of a 2-20 Hz random acceleration the shank sensors read (soft-tissue "
                        "wobble; the upper edge at most 0.4 x the rate), m/s^2; 0.45 gives about the real iSen "
                        "shanks' stance level; 0 (default): none")
    p.add_argument("--distance-between", default="joints", choices=["joints", "sensors"])
    p.add_argument("--dropouts", type=_fraction, default=0.0, metavar="FRACTION")
    p.add_argument("--outliers", type=_fraction, default=0.0, metavar="FRACTION")
    p.add_argument("--cutoff-hz", type=_non_negative, default=0.0, metavar="HZ",
                   help="low-pass of the reference before differentiating (0, default: none; e.g. 12 for "
                        "raw optical data)")
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--output", "-o", metavar="TRIAL_DIR", help="write here instead of into TRIAL_DIR")
    p.set_defaults(func=_run_simulate)


def _load_model(model_arg, trial):
    from pathlib import Path

    from .errors import InputError
    from .model import SubjectModel

    path = model_arg or trial.model_path
    if path is None:
        raise InputError(str(trial.path), "[subject] model", "no model given; pass --model subject.urdf")
    if model_arg is None and not Path(path).is_file():
        raise InputError(str(Path(trial.path) / "trial.toml"), "subject.model",
                         f"{path} not found; expected the subject URDF (path relative to the trial directory), "
                         "or pass --model subject.urdf")
    return SubjectModel.from_urdf(path)


def _run_simulate(args: argparse.Namespace) -> int:
    import shutil
    from pathlib import Path

    from .errors import InputError
    from .simulate import SimulationSettings, simulate_trial
    from .trial import read_trial, write_trial

    trial = read_trial(args.trial, require_sensors=False)
    if trial.reference is None:
        raise InputError(str(Path(args.trial) / "trial.toml"), "reference", "simulate needs a reference.csv")
    plan = _plan_simulate_output(args, trial)
    model = _load_model(args.model, trial)
    if args.orientation_error_deg > 0 and args.orientation != "true":
        raise InputError("simulate", "--orientation-error-deg",
                         f"applies to the stated orientation; expected --orientation true, got {args.orientation}")
    nyquist = 0.5 * trial.sampling_rate_hz
    if args.cutoff_hz >= nyquist:
        raise InputError("command line", "--cutoff-hz", f"{args.cutoff_hz:g} Hz; expected below the trial's Nyquist "
                         f"frequency, {nyquist:g} Hz (0: no low-pass)")
    for option, value, most, unit in (("--gyro-bias-dps", args.gyro_bias_dps, 50.0, "deg/s"),
                                      ("--orientation-error-deg", args.orientation_error_deg, 30.0, "deg"),
                                      ("--misalignment-deg", args.misalignment_deg, 90.0, "deg"),
                                      ("--shank-wobble", args.shank_wobble, 20.0, "m/s^2")):
        if value is not None and value > most:
            raise InputError("command line", option, f"{value:g} {unit}; expected at most {most:g} {unit}")
    if args.shank_wobble > 0:
        from .simulate import wobble_band_hz

        try:
            wobble_band_hz(len(trial.time_s), trial.sampling_rate_hz)
        except ValueError as exc:
            raise InputError("command line", "--shank-wobble", str(exc).removeprefix("shank_wobble_m_s2 ")) from None
    settings = SimulationSettings(sigma_dist_m=args.sigma_dist, imu_noise=args.imu_noise,
                                  orientation=args.orientation, misalignment_deg=args.misalignment_deg,
                                  distance_between=args.distance_between, dropout_fraction=args.dropouts,
                                  outlier_fraction=args.outliers, cutoff_hz=args.cutoff_hz,
                                  orientation_error_deg=args.orientation_error_deg,
                                  orientation_error_tau_s=args.orientation_error_tau,
                                  gyro_bias_dps=args.gyro_bias_dps, sensor_offsets=args.sensor_offsets,
                                  shank_wobble_m_s2=args.shank_wobble, seed=args.seed)
    sim = simulate_trial(trial.time_s, trial.sampling_rate_hz, trial.reference, model, settings,
                         name=trial.name, movement=trial.movement)
    sim.events = trial.events  # the gait events stay with the trial
    from .safeio import atomic_directory, atomic_file

    out = plan["out"]
    with atomic_directory(out, force=True) as staging:
        if plan["copy_model"]:
            with atomic_file(staging / plan["model_file"]) as tmp:
                shutil.copyfile(plan["copy_model"], tmp)
        write_trial(staging, sim, model_file=plan["model_file"], reference_file=plan["reference_file"])
    print(f"wrote IMUs and distances of {len(sim.time_s)} samples to {out}")
    if plan["model_note"]:
        print(plan["model_note"])
    return 0


def _plan_simulate_output(args: argparse.Namespace, trial) -> dict:
    """Where simulate writes and how the written trial.toml keeps its references valid.

    In place: the reference file is kept as it is (not rewritten) and ``[subject] model`` keeps
    its path; the sensor and distance files may only be replaced with ``--force``. Elsewhere:
    the model is copied beside the new trial (the trial then names the copy).
    """
    import os
    from pathlib import Path

    from .errors import InputError
    from .tomlfile import read_toml
    from .trial import trial_files

    src_dir = Path(args.trial)
    out = Path(args.output or args.trial)
    inputs = trial_files(src_dir) + ([Path(args.model)] if args.model else [])
    meta = read_toml(src_dir / "trial.toml", "not found")
    in_place = out.exists() and out.resolve() == src_dir.resolve()
    written = ["pelvis.csv", "left_shank.csv", "right_shank.csv", "distances.csv"]
    plan: dict = {"out": out, "copy_model": None, "model_file": None, "reference_file": None, "model_note": ""}
    if in_place:
        ref_file = str(meta.get("reference", {}).get("file", "reference.csv"))
        protected = [src_dir / ref_file] + ([trial.model_path] if trial.model_path else []) + (
            [Path(args.model)] if args.model else [])
        for name in written:
            from .safeio import check_output
            target = out / name
            check_output(target, protected, force=True)
            if target.exists() and not args.force:
                raise InputError(str(target), "--output", "the trial already has simulated sensors or distances; "
                                 "pass --force to replace them (or -o NEW_TRIAL_DIR)")
        plan["reference_file"] = ref_file
        if trial.model_path is not None:
            plan["model_file"] = str(meta["subject"]["model"])
            plan["model_note"] = f"kept [subject] model = {plan['model_file']!r} ({trial.model_path})"
        return plan
    names = [*written, "reference.csv", "trial.toml"]
    if trial.model_path is not None:
        names.append(trial.model_path.name)
        plan["copy_model"] = trial.model_path
        plan["model_file"] = trial.model_path.name
        plan["model_note"] = (f"copied the model {trial.model_path} to {out / trial.model_path.name} "
                              f"([subject] model = {trial.model_path.name!r})")
        if (out / trial.model_path.name).exists() and os.path.samefile(out / trial.model_path.name,
                                                                          trial.model_path):
            plan["copy_model"] = None  # already there (the trial's model lives in the output directory)
            plan["model_note"] = f"[subject] model = {trial.model_path.name!r} ({trial.model_path})"
            inputs = [p for p in inputs if Path(p).resolve() != trial.model_path]
    _output_trial(out, names, inputs, args.force)
    return plan


def _estimator_options(p: argparse.ArgumentParser) -> None:
    """The estimator options ``run`` and ``batch`` share."""
    p.add_argument("--algorithm", default="ckf-3imu+d", choices=["ckf-3imu", "ckf-3imu+d"],
                   help="ckf-3imu+d (default) needs the trial's distances; ckf-3imu uses the IMUs alone")
    p.add_argument("--init", default="auto", choices=["auto", "reference", "standing"],
                   help="initial pose: from the trial's reference, or from quiet standing at its start (IMUs only); "
                        "auto (default): reference when the trial has one, else standing")
    p.add_argument("--paper-settings", action="store_true", help="the paper's behaviour for every 'ours' choice")
    p.add_argument("--sigma-dist", type=float, metavar="M", help="distance noise for the measurement model (m)")
    p.add_argument("--settings", metavar="SETTINGS.toml",
                   help="further estimator settings: a [settings] table with the keys of an experiment file's "
                        "(docs/file-formats.md), e.g. sigma2_acc = 1e4")


def _settings_file(args: argparse.Namespace) -> dict:
    """The validated fields of ``--settings FILE`` (none without it)."""
    if not args.settings:
        return {}
    from .settings_file import read_settings_file

    return read_settings_file(args.settings)


@command("run")
def _run_parser(p: argparse.ArgumentParser) -> None:
    p.description = "Estimate lower-limb kinematics of a trial with CKF-3IMU or CKF-3IMU+D."
    p.add_argument("trial", metavar="TRIAL_DIR")
    p.add_argument("--model", metavar="URDF", help="subject model (default: the trial's [subject] model)")
    _estimator_options(p)
    p.add_argument("--causal", action="store_true",
                   help="the forward (causal) filter only, as a live stream would give it; default: smoothed")
    p.add_argument("--output", "-o", required=True, metavar="ESTIMATE.csv",
                   help="the estimate (CSV, or Parquet with a .parquet suffix)")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--mounts", metavar="MOUNTS.toml",
                   help="sensor mountings from `ckf-pin calibrate-sensors`; they override the trial's "
                        "segment_from_sensor")
    p.set_defaults(func=_run_run)


def _run_run(args: argparse.Namespace) -> int:
    from .checks import check_distances
    from .errors import InputError
    from .estimator import Estimator, EstimatorSettings, resolve_init, write_estimate
    from .trial import MAX_SIGMA_M, read_trial, trial_files

    if args.sigma_dist is not None and not (math.isfinite(args.sigma_dist) and args.sigma_dist <= MAX_SIGMA_M):
        raise InputError("command line", "--sigma-dist", f"expected a finite distance noise of at most "
                         f"{MAX_SIGMA_M:g} m, got {args.sigma_dist!r}")
    inputs = trial_files(args.trial) + [p for p in (args.model, args.mounts, args.settings) if p]
    _output_file(args.output, inputs, args.force)
    further = _settings_file(args)
    mounts = None
    if args.mounts:
        from .sensor_calibration import read_mounts

        mounts = read_mounts(args.mounts)
        print(f"note: mountings of {', '.join(mounts.segment_from_sensor)} from {args.mounts} override the trial's "
              "segment_from_sensor")
    from .chunked import read_trial_files

    files = read_trial_files(args.trial)
    init = resolve_init(args.init, files.reference_file is not None)
    settings = EstimatorSettings(algorithm=args.algorithm, init=init, paper=args.paper_settings,  # type: ignore[arg-type]
                                 sigma_dist_m=args.sigma_dist, mode="causal" if args.causal else "smoothed",
                                 **further)
    if args.causal:  # chunk by chunk: memory does not grow with the trial's length
        from .chunked import run_causal_chunked

        _output_file(args.output, inputs + [files.model_path], args.force)
        run = run_causal_chunked(args.trial, _load_model(args.model, files), settings,
                                 args.output, progress=not args.no_progress,
                                 mounts=None if mounts is None else mounts.segment_from_sensor)
        for note in run.notes:
            print(f"note: {note}")
        print(f"wrote {args.output}: {run.n_samples} samples, {run.mode}; counters {run.counters}")
        return 0
    # the reference initialisation needs only the reference's first frames
    trial = read_trial(args.trial, reference="start" if init == "reference" else "none",
                       progress=not args.no_progress)
    _output_file(args.output, inputs + [trial.model_path], args.force)
    model = _load_model(args.model, trial)
    check_distances(trial, model)
    if mounts is not None:
        from .sensor_calibration import apply_mounts

        trial = apply_mounts(trial, mounts)
    result = Estimator(settings, progress=not args.no_progress).estimate(trial, model)
    write_estimate(args.output, result, progress=not args.no_progress)  # atomic
    for note in result.notes:
        print(f"note: {note}")
    print(f"wrote {args.output}: {len(result.time_s)} samples, {result.mode}; counters {result.counters}")
    return 0


@command("evaluate")
def _evaluate_parser(p: argparse.ArgumentParser) -> None:
    p.description = ("Score an estimate against a trial's reference (spec 8): RMSE, bias-removed RMSE, CC, "
                     "pelvis-relative joint position error, TTD deviation; writes CSV and JSON.")
    p.add_argument("estimate", metavar="ESTIMATE.csv")
    p.add_argument("trial", metavar="TRIAL_DIR")
    p.add_argument("--output", "-o", metavar="STEM",
                   help="write STEM.json and STEM.csv (a .json or .csv suffix given is dropped; default: beside the "
                        "estimate, ESTIMATE.metrics.*)")
    p.set_defaults(func=_run_evaluate)


def _run_evaluate(args: argparse.Namespace) -> int:
    from pathlib import Path

    import numpy as np

    from .checks import check_distances
    from .errors import InputError
    from .evaluation import evaluate, format_table, metrics_paths, write_metrics
    from .trial import read_reference, read_trial, trial_files

    trial = read_trial(args.trial, require_sensors=False)
    stem = Path(args.output) if args.output else Path(args.estimate).with_suffix(".metrics")
    if stem.suffix.lower() in (".json", ".csv"):  # -o m.json means the stem m, not m.json.json
        stem = stem.with_suffix("")
    for out in metrics_paths(stem):
        _output_file(out, [args.estimate, *trial_files(args.trial)], args.force)
    if trial.distances_m is not None and trial.model_path is not None and trial.model_path.is_file():
        from .model import SubjectModel
        check_distances(trial, SubjectModel.from_urdf(trial.model_path))
    if trial.reference is None:
        raise InputError(str(Path(args.trial) / "trial.toml"), "reference",
                         "the trial has no reference to score against")
    est_time, estimate = read_reference(Path(args.estimate))
    if len(estimate.points_world) != trial.n_samples:
        raise InputError(args.estimate, "rows", f"{len(estimate.points_world)} samples, but the trial has "
                         f"{trial.n_samples}")
    off = np.abs(est_time - trial.time_s)
    if np.any(off > 0.5 / trial.sampling_rate_hz):
        k = int(np.argmax(off > 0.5 / trial.sampling_rate_hz))
        raise InputError(args.estimate, f"time_s (row {k + 2})", f"{est_time[k]:.6g} s, but the trial's sample {k} is "
                         f"at {trial.time_s[k]:.6g} s; expected the estimate of this trial (same clock, seconds)")
    from .estimator import estimate_mode

    metrics = evaluate(estimate, trial.reference)
    metrics["mode"] = estimate_mode(args.estimate)
    if trial.events is not None and estimate.foot_stationary is not None:
        from .evaluation import event_alignment

        metrics["event_alignment"] = event_alignment(trial.time_s, estimate.foot_stationary, trial.events)
    json_path, csv_path = write_metrics(metrics, stem)
    print(format_table(metrics, title=f"{args.estimate} ({metrics['mode']}) vs {args.trial}"))
    if "event_alignment" in metrics:
        from .evaluation import format_event_alignment

        print(format_event_alignment(metrics["event_alignment"]))
    print(f"wrote {json_path} and {csv_path}")
    return 0


@command("view")
def _view_parser(p: argparse.ArgumentParser) -> None:
    p.description = ("Play an estimate as a skeleton in Meshcat: a live server (prints its URL; Ctrl-C stops it) "
                     "or, with --html, one self-contained page that opens from disk.")
    p.add_argument("estimate", metavar="ESTIMATE.csv")
    p.add_argument("--model", metavar="URDF", help="subject model (default: the reference trial's model)")
    p.add_argument("--reference", metavar="TRIAL_DIR", help="show the trial's reference as a ghost, and its distances")
    p.add_argument("--speed", type=_at_most(100.0, _positive), default=1.0,
                   help="playback speed (1 = real time; at most 100)")
    p.add_argument("--html", metavar="PAGE.html", help="write a standalone page instead of serving")
    p.add_argument("--style", choices=("human", "sticks"), default="human",
                   help="human: example-robot-data's human meshes scaled to the subject's segments (default); "
                        "sticks: the URDF's own primitive skeleton")
    p.add_argument("--host", default="127.0.0.1",
                   help="address the live viewer listens on (default 127.0.0.1, this machine only; "
                        "0.0.0.0 for every interface)")
    p.set_defaults(func=_run_view)


def _viz_inputs(args):
    from pathlib import Path

    from .errors import InputError
    from .model import SubjectModel
    from .trial import read_trial
    from .viz import SkeletonScene, load_estimate, playback_for

    trial = read_trial(args.reference, require_sensors=False) if args.reference else None
    model_path = args.model or (trial.model_path if trial else None)
    if model_path is None:
        raise InputError(args.estimate, "--model", "no model given; pass --model subject.urdf or --reference")
    model = SubjectModel.from_urdf(model_path)
    time_s, estimate = load_estimate(Path(args.estimate))
    scene = SkeletonScene(model, str(model_path), style=getattr(args, "style", "human"))
    return scene, playback_for(model, estimate, time_s, trial)


def _run_view(args: argparse.Namespace) -> int:
    from .viz import serve_forever, write_html

    if args.html:
        from .trial import trial_files
        _output_file(args.html, [args.estimate, *(trial_files(args.reference) if args.reference else []),
                                 *([args.model] if args.model else [])], args.force, option="--html")
    scene, playback = _viz_inputs(args)
    if args.html:
        from .safeio import atomic_file
        with atomic_file(args.html, keep_suffix=True) as tmp:
            write_html(scene, playback, tmp, speed=args.speed)
        out = args.html
        print(f"wrote {out} (open it in a browser; add #t=SECONDS to the URL to jump to a time)")
        return 0

    def ready(url: str) -> None:
        print(f"meshcat viewer: {url}  (Ctrl-C to stop)", flush=True)
    serve_forever(scene, playback, speed=args.speed, on_ready=ready, host=args.host)
    print("viewer stopped", flush=True)
    return 0


@command("plot")
def _plot_parser(p: argparse.ArgumentParser) -> None:
    p.description = "Plot hip and knee angles of one or more estimates over time against a trial's reference (PNG)."
    p.add_argument("estimates", nargs="+", metavar="ESTIMATE.csv")
    p.add_argument("--reference", metavar="TRIAL_DIR")
    p.add_argument("--output", "-o", required=True, metavar="PNG")
    p.set_defaults(func=_run_plot)


def _run_plot(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .errors import InputError
    from .safeio import atomic_file
    from .trial import read_trial, trial_files
    from .viz import load_estimate, plot_angles

    _output_file(args.output, [*args.estimates, *(trial_files(args.reference) if args.reference else [])],
                 args.force)
    image_suffixes = (".png", ".pdf", ".svg", ".jpg", ".jpeg")
    if Path(args.output).suffix.lower() not in image_suffixes:
        raise InputError(args.output, "--output", f"expected an image file name ending in one of {image_suffixes} "
                         "(the format follows the suffix)")
    estimates = {}
    time_s = None
    for path in args.estimates:
        t, est = load_estimate(Path(path))
        if time_s is None:
            time_s = t
        elif len(t) != len(time_s):
            raise InputError(path, "rows", f"{len(t)} samples, but {args.estimates[0]} has {len(time_s)}")
        estimates[Path(path).stem] = est
    if time_s is None:  # argparse's nargs="+" gives at least one
        raise InputError("command line", "ESTIMATE.csv", "expected one or more estimates")
    reference = None
    if args.reference:
        trial = read_trial(args.reference, require_sensors=False)
        if trial.n_samples != len(time_s):
            raise InputError(args.reference, "rows", f"{trial.n_samples} samples, but the estimate has {len(time_s)}")
        reference = trial.reference
    with atomic_file(args.output, keep_suffix=True) as tmp:
        plot_angles(time_s, estimates, reference, tmp)  # the suffix is checked before any work
    print(f"wrote {args.output}")
    return 0


@command("sweep")
def _sweep_parser(p: argparse.ArgumentParser) -> None:
    p.description = ("Run an experiment grid (trials x algorithms x sigma_dist x seeds) in parallel on all local "
                     "cores, or on a Dask cluster; resumable: finished cells are skipped on rerun.")
    p.add_argument("experiment", metavar="EXPERIMENT.toml")
    p.add_argument("--output", "-o", required=True, metavar="DIR")
    p.add_argument("--jobs", "-j", type=int, default=-1, help="local worker processes (-1: all cores)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="a dask.distributed scheduler address")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_run_sweep)


def _run_sweep(args: argparse.Namespace) -> int:
    from .sweep import check_jobs, read_experiment, run_sweep

    if args.scheduler is None:
        check_jobs(args.jobs, "command line", "--jobs")
    exp = read_experiment(args.experiment)
    from pathlib import Path

    from .safeio import check_output
    check_output(Path(args.output) / "results.csv", [args.experiment], force=True)
    check_output(args.output, [args.experiment], force=True)
    stats = run_sweep(exp, args.output, n_jobs=args.jobs, scheduler=args.scheduler,
                      progress=not args.no_progress)
    print(f"{stats['total']} cells: {stats['skipped']} already done, {stats['ran']} run "
          f"({stats['failed']} failed) in {stats['wall_seconds']:.1f} s; table {stats['table']}")
    return 1 if stats["failed"] else 0


@command("report")
def _report_parser(p: argparse.ArgumentParser) -> None:
    p.description = ("Write the paper's figures, the TTD table and a summary of the paper's claims for a sweep's "
                     "results.")
    p.add_argument("results", metavar="RESULTS_DIR")
    p.add_argument("--output", "-o", required=True, metavar="DIR")
    p.add_argument("--mode", choices=["smoothed", "causal"],
                   help="which estimates of a sweep with both modes (default: smoothed when present)")
    p.set_defaults(func=_run_report)


def _run_report(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .report import REPORT_FILES, make_report

    results = Path(args.results)
    inputs = [results / n for n in ("results.csv", "sweep.json", "experiment.json", "cells")]
    _output_trial(Path(args.output), REPORT_FILES, inputs, args.force, what="report directory")
    summary = make_report(args.results, args.output, mode=args.mode)
    print(f"wrote {summary} and the figures beside it")
    return 0


@command("demo")
def _demo_parser(p: argparse.ArgumentParser) -> None:
    p.description = ("Run both algorithms on the bundled real-motion example with its calibrated subject model "
                     "(calibrated from the recording by import-c3d) and evaluate them "
                     "(treadmill walking imported from a Vicon recording, IMUs and distances simulated).")
    p.add_argument("--output", "-o", default="ckf-pin-demo", metavar="DIR")
    p.set_defaults(func=_run_demo)


def _run_demo(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .estimator import Estimator, EstimatorSettings, write_estimate
    from .evaluation import evaluate, format_table, write_metrics
    from .examples import example_path
    from .model import SubjectModel
    from .safeio import atomic_file
    from .trial import read_trial

    out = Path(args.output)
    names = [f"{a}{ext}" for a in ("ckf-3imu", "ckf-3imu+d") for ext in (".csv", ".metrics.json", ".metrics.csv")]
    _output_trial(out, [*names, "angles.png", "skeleton.html"], [], args.force, what="demo directory")
    out.mkdir(parents=True, exist_ok=True)
    trial_dir = example_path("treadmill_walk")
    trial = read_trial(trial_dir)
    if trial.model_path is None or trial.reference is None:
        raise CkfPinError(f"the bundled example {trial_dir} lacks its subject model or reference; reinstall ckf-pin")
    model = SubjectModel.from_urdf(trial.model_path)
    print(f"example trial {trial_dir} ({trial.n_samples} samples), model {trial.model_path}: pelvis width "
          f"{model.pelvis_width_m:.3f} m, thighs {model.thigh_length_m('left'):.3f}/"
          f"{model.thigh_length_m('right'):.3f} m, shanks {model.shank_length_m('left'):.3f}/"
          f"{model.shank_length_m('right'):.3f} m")
    results = {}
    for algorithm in ("ckf-3imu", "ckf-3imu+d"):
        result = Estimator(EstimatorSettings(algorithm=algorithm), progress=True).estimate(trial, model)
        est_path = out / f"{algorithm}.csv"
        write_estimate(est_path, result)  # atomic itself
        metrics = evaluate(result.pose, trial.reference)
        write_metrics(metrics, out / f"{algorithm}.metrics")
        print()
        print(format_table(metrics, title=f"{algorithm.upper()} (estimate: {est_path})"))
        print(f"stationary-foot detection: precision {result.flag_scores.get('precision', float('nan')):.2f}, "
              f"recall {result.flag_scores.get('recall', float('nan')):.2f}")
        results[algorithm] = result
    from .viz import SkeletonScene, playback_for, plot_angles, write_html

    plot, page = out / "angles.png", out / "skeleton.html"
    with atomic_file(plot, keep_suffix=True) as tmp:
        plot_angles(trial.time_s, {a.upper(): r.pose for a, r in results.items()}, trial.reference, tmp,
                    title="treadmill walk")
    with atomic_file(page, keep_suffix=True) as tmp:
        write_html(SkeletonScene(model, str(trial.model_path)),
                   playback_for(model, results["ckf-3imu+d"].pose, trial.time_s, trial), tmp)
    print(f"\nangle plot: {plot}\nskeleton page (CKF-3IMU+D, reference as ghost): {page}")
    print(f"results in {out}/")
    return 0


@command("export")
def _export_parser(p: argparse.ArgumentParser) -> None:
    p.description = ("Export an estimate for OpenSim or C3D tools: Rajagopal 2016 coordinates in degrees (mot), "
                     "OpenSense segment orientations (sto, OpenSim's y-up frame) or joint centres in mm and "
                     "joint angles (c3d). The output is written to a temporary file and renamed; an existing "
                     "output is replaced only with --force. Conventions: ckf_pin/export.py.")
    p.add_argument("estimate", metavar="ESTIMATE.csv")
    p.add_argument("--format", choices=["mot", "sto", "c3d"], help="default: the output's suffix")
    p.add_argument("--output", "-o", required=True, metavar="FILE")
    p.add_argument("--pelvis-origin", default="rajagopal2016", choices=["rajagopal2016", "mid-pelvis"],
                   help="mot: pelvis_tx/ty/tz of the generic model's pelvis origin (its hip-centre midpoint on "
                        "our mid-pelvis) or of our mid-pelvis itself")
    p.set_defaults(func=_run_export)


def _run_export(args: argparse.Namespace) -> int:
    from .export import export_estimate

    _output_file(args.output, [args.estimate], args.force)
    out = export_estimate(args.estimate, args.output, fmt=args.format, force=args.force,
                          pelvis_origin=args.pelvis_origin)
    print(f"wrote {out}")
    return 0


@command("import-imu")
def _import_imu_parser(p: argparse.ArgumentParser) -> None:
    from .imu_import import DEFAULT_MAX_GAP_S, LAYOUTS

    p.description = ("Import IMU recordings (Xsens MT Manager .txt, Movella DOT .csv, APDM .h5, or any CSV/TSV "
                     "described by a column-map TOML) into a trial: SI units, the three sensors resampled onto one "
                     "common time grid over their overlap, dropped packets and gaps reported in import_report.toml.")
    p.add_argument("inputs", nargs="+", metavar="FILE_OR_DIR")
    p.add_argument("--map", required=True, dest="sensor_map", metavar="MAP",
                   help="pelvis=ID,left_shank=ID,right_shank=ID, or a TOML file with those keys")
    p.add_argument("--output", "-o", required=True, metavar="TRIAL_DIR")
    p.add_argument("--layout", default="auto", choices=LAYOUTS, help="input layout (auto: detected per file)")
    p.add_argument("--columns", metavar="MAP.toml",
                   help="column map for generic CSV/TSV files (implies --layout columns)")
    p.add_argument("--rate", type=_at_most(1e5, _positive), default=None, metavar="HZ",
                   help="rate of the common grid (default: the lowest sensor rate)")
    p.add_argument("--max-gap-s", type=_at_most(1e6, _non_negative), default=DEFAULT_MAX_GAP_S,
                   help="gaps up to this long are interpolated, longer ones left NaN (s)")
    p.add_argument("--movement", default="")
    p.set_defaults(func=_run_import_imu)


def _run_import_imu(args: argparse.Namespace) -> int:
    from .imu_import import import_imu

    layout = "columns" if args.columns else args.layout
    report = import_imu(args.inputs, args.sensor_map, args.output, layout=layout, column_map=args.columns,
                        rate_hz=args.rate, max_gap_s=args.max_gap_s, movement=args.movement, force=args.force)
    for line in report.lines():
        print(line)
    nan = sum(s.gaps.nan_samples for s in report.sensors)
    if nan:
        print(f"warning: {nan} samples are NaN (gaps longer than {args.max_gap_s:g} s, or missing values); "
              "`ckf-pin run` refuses NaN bursts longer than 5 samples (trim or split the trial, or raise "
              "--max-gap-s)")
    print(f"wrote {args.output}/trial.toml, pelvis.csv, left_shank.csv, right_shank.csv, import_report.toml")
    return 0


@command("import-mocap")
def _import_mocap_parser(p: argparse.ArgumentParser) -> None:
    from .mocap import DEFAULT_AMC_RATE_HZ

    p.description = ("Import a skeleton recording (BVH from Xsens MVN, Rokoko, Mixamo, markerless tools; or CMU/Vicon "
                     "ASF/AMC) as a trial's reference.csv, with a subject URDF calibrated from the skeleton's own "
                     "segment lengths. Segment frames are built from the joint positions in the spec's convention; "
                     "units and the up axis are detected (or given). Simulate the IMUs afterwards with "
                     "`ckf-pin simulate`.")
    p.add_argument("motion", metavar="FILE.bvh|FILE.amc")
    p.add_argument("--asf", metavar="SKELETON.asf", help="the ASF skeleton of an AMC motion file")
    p.add_argument("--output", "-o", required=True, metavar="TRIAL_DIR")
    p.add_argument("--joints", metavar="MAP.toml",
                   help="joint names for pelvis, left_hip, left_knee, left_ankle, right_... (overrides the defaults)")
    p.add_argument("--unit", default="auto", metavar="UNIT",
                   help="length unit of the file: auto (from the leg length), m, cm, mm or inch (ASF: after "
                        ":units length)")
    p.add_argument("--up", default="auto", metavar="AXIS", help="the file's up axis: auto, y or z")
    p.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help=f"AMC frame rate (default {DEFAULT_AMC_RATE_HZ:g} Hz, the CMU database's); BVH states its own")
    p.add_argument("--movement", default="")
    p.set_defaults(func=_run_import_mocap)


def _run_import_mocap(args: argparse.Namespace) -> int:
    from .mocap import import_mocap

    imp = import_mocap(args.motion, args.output, asf=args.asf, joints=args.joints, unit=args.unit, up=args.up,
                       rate_hz=args.rate, movement=args.movement, force=args.force)
    joints = ", ".join(f"{k}={v}" for k, v in imp.joints.items())
    print(f"read {imp.source} ({imp.format}, {imp.source_frames} frames at {imp.rate_hz:g} Hz, unit {imp.unit}, "
          f"{imp.up} up); joints {joints}" + ("; missing frames interpolated" if imp.resampled else ""))
    print(f"wrote {args.output}/reference.csv ({len(imp.time_s)} samples), subject.urdf, trial.toml, "
          "import_report.toml")
    return 0


@command("calibrate-sensors")
def _calibrate_sensors_parser(p: argparse.ArgumentParser) -> None:
    p.description = ("Calibrate the sensor-to-segment mountings (segment_from_sensor) of the three IMUs: the tilt from "
                     "the quiet standing at the start of STATIC_TRIAL (gravity), the shanks' heading from the swing "
                     "axis of a walking trial (--functional), the pelvis's by the common-heading rule. Writes "
                     "mounts.toml for `ckf-pin run --mounts`.")
    p.add_argument("static", metavar="STATIC_TRIAL", help="trial directory starting with >= 1 s of quiet standing")
    p.add_argument("--functional", metavar="WALK_TRIAL",
                   help="walking trial with the same mountings (may be STATIC_TRIAL itself); without it the shanks "
                        "keep the prior's heading")
    p.add_argument("--model", metavar="URDF", help="subject model for the prior mountings (default: the static "
                   "trial's [subject] model)")
    p.add_argument("--pose", default="upright", choices=["upright", "reference"],
                   help="standing pose: segments upright (default), or the static trial's reference.csv")
    p.add_argument("--pelvis-tilt-deg", type=_at_most(45.0, _finite), default=0.0, metavar="DEG",
                   help="anterior tilt of the pelvis frame while standing, deg (upright pose; default 0)")
    p.add_argument("--static-seconds", type=_positive, default=None, metavar="S",
                   help="use at most this much of the quiet start, s (default: all of it)")
    p.add_argument("--output", "-o", required=True, metavar="MOUNTS.toml")
    p.set_defaults(func=_run_calibrate_sensors)


def _run_calibrate_sensors(args: argparse.Namespace) -> int:
    from .errors import InputError
    from .safeio import check_output
    from .sensor_calibration import calibrate_mounts, write_mounts
    from .trial import read_trial

    inputs = [args.static] + ([args.functional] if args.functional else [])
    check_output(args.output, inputs, force=args.force)
    if args.pose == "reference" and args.pelvis_tilt_deg:
        raise InputError("command line", "--pelvis-tilt-deg", "applies to --pose upright only")
    if args.pelvis_tilt_deg < -45.0:
        raise InputError("command line", "--pelvis-tilt-deg", f"expected -45 to 45 deg, got {args.pelvis_tilt_deg:g}")
    from .sensor_calibration import STATIC_SECONDS_MIN

    if args.static_seconds is not None and args.static_seconds < STATIC_SECONDS_MIN:
        raise InputError("command line", "--static-seconds", f"{args.static_seconds:g} s; expected at least "
                         f"{STATIC_SECONDS_MIN:g} s of quiet standing")
    static = read_trial(args.static)
    functional = read_trial(args.functional) if args.functional else None
    model = _load_model(args.model, static)
    mounts = calibrate_mounts(static, model, functional, pose=args.pose, pelvis_tilt_deg=args.pelvis_tilt_deg,
                              static_seconds=args.static_seconds)
    out = write_mounts(args.output, mounts)
    window = mounts.calibration["static_window_s"]
    print(f"static window {window[0]:.2f}-{window[1]:.2f} s of {args.static}")  # type: ignore[index]
    for sensor in mounts.segment_from_sensor:
        q = mounts.quality[sensor]
        swing = (f", swing eigenvalue ratio {q['swing_eigenvalue_ratio']:.1f}, skewness {q['swing_skewness']:.2f}"
                 if "swing_eigenvalue_ratio" in q else "")
        print(f"{sensor}: tilt {mounts.methods[sensor]['tilt_method']}, yaw {mounts.methods[sensor]['yaw_method']}; "
              f"standing gyro peak {q['static_gyro_peak_rad_s']:.3f} rad/s, |acc| std "
              f"{q['static_acc_norm_std_m_s2']:.3f} m/s²{swing}")
    print(f"wrote {out}")
    return 0


SUMMARIES: dict[str, str] = {
    "calibrate": "Write a subject-scaled URDF (stature and sex, measured lengths, a subject TOML or a C3D)",
    "import-c3d": "Import an optical recording (C3D) as a trial's reference, with a calibrated subject URDF",
    "synth": "Write a synthetic reference motion of a movement through the subject model",
    "simulate": "Simulate the three IMUs and pelvis-ankle distances from a trial's reference",
    "run": "Estimate lower-limb kinematics of a trial with CKF-3IMU or CKF-3IMU+D",
    "evaluate": "Score an estimate against a trial's reference (RMSE, CC, joint position error, TTD)",
    "view": "Play an estimate as a skeleton in Meshcat (a live server, or a standalone page with --html)",
    "plot": "Plot hip and knee angles of one or more estimates against a trial's reference (PNG)",
    "sweep": "Run an experiment grid in parallel on all local cores or on a Dask cluster (resumable)",
    "report": "Write the paper's figures, the TTD table and a summary of the paper's claims for a sweep",
    "demo": "Run both algorithms on the bundled real-motion example (its subject model) and evaluate them",
    "export": "Export an estimate for OpenSim or C3D tools (mot, sto, c3d)",
    "import-imu": "Import IMU recordings (Xsens, Movella DOT, APDM, any CSV/TSV by a column map) into a trial",
    "import-mocap": "Import skeleton motion capture (BVH, ASF/AMC) as a trial's reference, with a subject URDF",
    "calibrate-sensors": "Calibrate the IMUs' sensor-to-segment mountings from a standing and a functional trial",
    "batch": "Estimate every recorded trial below a folder, in parallel, resumable, with a summary CSV",
    "build-kernels": "Compile the filter ahead of time for this installation (runs then skip numba's start-up)",
}
"""One line per sub-command for ``ckf-pin --help`` (without building, and importing for, every sub-command)."""


class _LazyParser(argparse.ArgumentParser):
    """A sub-command's parser whose arguments are added when it is used (parsing, or its own --help).

    Some sub-commands import heavy modules to declare their arguments (``synth``
    its movements); ``ckf-pin --help`` and the other commands need not.
    """

    def __init__(self, *args, builder: Callable[[argparse.ArgumentParser], None] | None = None,
                 **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._builder = builder

    def build(self) -> _LazyParser:
        """Add the sub-command's arguments (once)."""
        builder, self._builder = self._builder, None
        if builder is not None:
            builder(self)
        return self

    def parse_known_args(self, args=None, namespace=None):
        self.build()
        return super().parse_known_args(args, namespace)

    def format_help(self) -> str:
        self.build()
        return super().format_help()

    def format_usage(self) -> str:
        self.build()
        return super().format_usage()


FORCE_HELP = {
    "calibrate": "replace an existing URDF",
    "import-c3d": "write into an existing, non-empty trial directory (its files of the same names are replaced)",
    "synth": "write into an existing, non-empty trial directory (its files of the same names are replaced)",
    "simulate": "replace the trial's existing simulated sensors and distances (or a non-empty -o directory)",
    "run": "replace an existing estimate",
    "evaluate": "replace existing metrics files",
    "view": "replace an existing --html page",
    "plot": "replace an existing plot",
    "report": "write into an existing, non-empty report directory",
    "demo": "write into an existing, non-empty demo directory",
    "export": "replace an existing output",
    "import-imu": "write into an existing, non-empty trial directory",
    "import-mocap": "overwrite an existing trial directory",
    "calibrate-sensors": "overwrite an existing output",
}
"""Commands that write, and what ``--force`` allows them (no command ever writes over its inputs)."""


def _output_file(path, inputs, force: bool, option: str = "--output"):
    """Check an output file before any work: not an input, not existing without ``--force``, in a directory.

    Raises
    ------
    InputError
        Naming the output and, when it is one, the input it would overwrite.
    """
    from pathlib import Path

    from .errors import InputError
    from .safeio import check_output

    out = check_output(path, [p for p in inputs if p], force=force, option=option)
    if out.is_dir():
        raise InputError(str(out), option, "is a directory; expected a file name")
    if not out.parent.is_dir():
        raise InputError(str(out), option, f"directory {out.parent} does not exist" if not out.parent.exists()
                         else f"{out.parent} is not a directory")
    return Path(out)


def _output_trial(directory, names, inputs, force: bool, what: str = "trial directory") -> None:
    """Check an output directory before any work: no file to be written is an input; non-empty needs --force.

    Raises
    ------
    InputError
        Naming the directory, or the file that would overwrite an input.
    """
    from pathlib import Path

    from .errors import InputError
    from .safeio import check_output

    if str(directory).strip() == "":  # Path("") is the current directory
        raise InputError("command line", "--output", f"empty; expected a {what}")
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise InputError(str(directory), "--output", f"exists and is not a directory; expected a {what}")
    for name in names:
        check_output(directory / name, [p for p in inputs if p], force=True)
    for item in inputs:
        if item and directory.exists() and Path(item).exists() and Path(item).resolve() == directory.resolve():
            raise InputError(str(directory), "--output", f"is the input {item}; choose another output")
    if directory.is_dir() and any(directory.iterdir()) and not force:
        raise InputError(str(directory), "--output", f"already exists and is not empty; pass --force to write "
                         f"into it (its files {', '.join(names[:3])}{' ...' if len(names) > 3 else ''} are replaced)")
    parent = directory.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise InputError(str(directory), "--output", f"{parent} is not a directory")


MAX_KNEE_NON_HINGE_DEG = 20.0
"""Largest flexion-coupled knee rotation and adduction ``synth`` adds, deg."""


def _check_synth_length(args: argparse.Namespace) -> None:
    """Refuse a synthetic trial too short (or absurdly long) before synthesizing it."""
    from .checks import check_synth_duration
    from .errors import InputError

    if args.duration is not None:
        check_synth_duration("command line", "--duration", args.duration, args.rate)
    if not 10.0 <= args.rate <= 1e4:
        raise InputError("command line", "--rate", f"{args.rate:g} Hz; expected 10 to 10000 Hz")
    if args.knee_non_hinge_deg > MAX_KNEE_NON_HINGE_DEG:
        raise InputError("command line", "--knee-non-hinge-deg", f"{args.knee_non_hinge_deg:g} deg; expected at most "
                         f"{MAX_KNEE_NON_HINGE_DEG:g} deg (a few degrees of screw-home and adduction)")
    if args.standing_start > 3600:
        raise InputError("command line", "--standing-start", f"{args.standing_start:g} s; expected at most 3600 s")


def _with_force(name: str, add: Callable[[argparse.ArgumentParser], None]
                ) -> Callable[[argparse.ArgumentParser], None]:
    """A sub-command's parser builder that also adds ``--force`` where the command writes (FORCE_HELP)."""

    def build(p: argparse.ArgumentParser) -> None:
        add(p)
        if name in FORCE_HELP:
            p.add_argument("--force", action="store_true", help=FORCE_HELP[name])

    return build


@command("batch")
def _batch_parser(p: argparse.ArgumentParser) -> None:
    p.description = ("Estimate every recorded trial below a folder (each directory with a trial.toml; nothing is "
                     "simulated), in parallel on local cores or on Dask; resumable: a trial finished with the same "
                     "input files, settings and code is skipped on rerun. Writes per trial the estimate and, where "
                     "a reference exists, its metrics, and summary.csv; exit 1 when any trial failed.")
    p.add_argument("study", metavar="STUDY_DIR")
    p.add_argument("--output", "-o", required=True, metavar="RESULTS_DIR")
    p.add_argument("--model", metavar="URDF", help="subject model for trials without a [subject] model")
    _estimator_options(p)
    p.add_argument("--causal", action="store_true",
                   help="the forward (causal) filter only; default: smoothed")
    p.add_argument("--jobs", "-j", type=int, default=-1, help="local worker processes (-1: all cores)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="a dask.distributed scheduler address")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_run_batch)


@command("build-kernels")
def _build_kernels_parser(p: argparse.ArgumentParser) -> None:
    p.description = ("Compile the filter's numba kernels ahead of time for this installation, so that runs "
                     "need not import numba (about 0.6 s less per run; results are identical). Without a build "
                     "numba compiles on first use, as before; a build for an older source is never used. Needs a "
                     "C compiler.")
    p.add_argument("--status", action="store_true", help="only say which build this installation would use")
    p.add_argument("--dir", default=None, metavar="DIR",
                   help="where to keep builds (default: $CKF_PIN_KERNEL_DIR, else the package's __pycache__/aot "
                        "if writable, else the user's cache)")
    p.set_defaults(func=_run_build_kernels)


def _run_build_kernels(args: argparse.Namespace) -> int:
    import os

    from . import kernels

    if args.dir is not None:
        os.environ[kernels.ENV_DIR] = args.dir
    if args.status:
        print(kernels.aot_status())
        return 0
    from .kernel_build import build_kernels

    try:
        manifest = build_kernels()
    except RuntimeError as exc:
        print(f"ckf-pin build-kernels: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {manifest}")
    print(kernels.aot_status())
    return 0


def _run_batch(args: argparse.Namespace) -> int:
    from .batch import BatchSettings, run_batch

    if args.settings:
        from .batch import refuse_written_input

        refuse_written_input(args.output, args.settings, "--settings")
    further = _settings_file(args)
    settings = BatchSettings(algorithm=args.algorithm, mode="causal" if args.causal else "smoothed",
                             init=args.init, paper=args.paper_settings, sigma_dist_m=args.sigma_dist,
                             model=args.model, further=tuple(sorted(further.items())))
    stats = run_batch(args.study, args.output, settings, n_jobs=args.jobs, scheduler=args.scheduler,
                      progress=not args.no_progress)
    print(f"{stats['total']} trials: {stats['skipped']} already done, {stats['ran']} run ({stats['failed']} "
          f"failed) in {stats['wall_seconds']:.1f} s; summary {stats['summary']}")
    for trial, message in stats["failures"].items():
        print(f"failed: {trial}: {message}")
    return 1 if stats["failed"] else 0


def build_parser(lazy: bool = False) -> argparse.ArgumentParser:
    """The argument parser with every registered sub-command.

    ``lazy``: each sub-command's arguments are added only when it is parsed
    (what :func:`main` uses; ``ckf-pin --help`` then imports neither numba nor
    Pinocchio); else all at once.
    """
    parser = argparse.ArgumentParser(
        prog="ckf-pin",
        description="Lower-limb kinematics from three IMUs (+ pelvis-ankle distances) "
                    "with a constrained Kalman filter on a Pinocchio subject model.")
    parser.add_argument("--version", action="version", version=f"ckf-pin {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_LazyParser)
    for name, add in _COMMANDS.items():
        sp = sub.add_parser(name, help=SUMMARIES.get(name), builder=_with_force(name, add))
        if not lazy:
            sp.build()
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ckf-pin``; returns the exit code."""
    parser = build_parser(lazy=True)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    import signal

    class Terminated(KeyboardInterrupt):
        """SIGTERM, unwound like Ctrl-C so that temporary files are removed."""

    def terminated(signum, frame):
        raise Terminated

    try:
        previous = signal.signal(signal.SIGTERM, terminated)
    except ValueError:  # not the main thread (main() called from a worker): leave signals alone
        previous = None
    try:
        return int(args.func(args) or 0)
    except CkfPinError as exc:
        print(f"ckf-pin {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # the machine's, not ours: permissions, a full disk, an unreachable scheduler
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"ckf-pin {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        print("terminated" if isinstance(exc, Terminated) else "interrupted", file=sys.stderr)
        return 143 if isinstance(exc, Terminated) else 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
