"""How far an optical reference is from a rigid chain (what exact distances can tell a rigid model).

ckf-pin's subject model is a rigid chain: constant thigh and shank lengths. An optical reference
is not: marker-based joint centres (Plug-in-Gait's hip, knee and ankle) move against each other
with soft tissue and marker placement, so the hip-knee and knee-ankle distances vary during a
trial. A pelvis-ankle distance measured exactly on such a reference then implies, through the
model's constant lengths, a knee angle that differs from the reference's own; near extension,
where the distance hardly changes with the angle, a few millimetres make several degrees. This
module measures both, so that a validation against optical capture can say how much of the error
is the reference's and how much the estimator's.

The knee angle here is the included angle between the thigh (hip to knee) and shank (knee to
ankle) vectors of the reference's points, which is what the hip-ankle distance sees through the
law of cosines ``d**2 = Lt**2 + Ls**2 + 2 Lt Ls cos(angle)``.
"""

from __future__ import annotations

import numpy as np

from .conventions import POINTS, SEGMENTS, SIDES

KNEE_BANDS_DEG = ((0.0, 15.0), (15.0, 30.0), (30.0, 180.0))
"""Knee-angle bands (deg, lower bound inclusive) the implied-angle error is also given for."""


def _leg_points(points_world: np.ndarray, side: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    hip, knee, ankle = (np.asarray(points_world)[:, POINTS.index(f"{side}_{p}")] for p in ("hip", "knee", "ankle"))
    ok = np.isfinite(hip).all(axis=1) & np.isfinite(knee).all(axis=1) & np.isfinite(ankle).all(axis=1)
    return hip[ok], knee[ok], ankle[ok]


def reference_rigidity(points_world: np.ndarray) -> dict[str, dict]:
    """Per side, the reference's segment-length variation and the knee error exact distances imply.

    Parameters
    ----------
    points_world : ndarray, shape (N, 7, 3)
        Reference points in :data:`ckf_pin.conventions.POINTS` order, m (frames with a missing
        hip, knee or ankle are skipped).

    Returns
    -------
    dict
        ``{"left": {...}, "right": {...}}``, each with ``frames``; ``thigh_m`` and ``shank_m``
        (``{"mean", "std", "range"}`` of the hip-knee and knee-ankle distances, m);
        ``implied_knee_rmse_deg`` (RMS over frames of the knee angle the exact hip-ankle distance
        implies with the mean lengths, minus the reference's included knee angle, deg; 0 for a rigid
        chain) and ``implied_knee_rmse_by_band_deg`` (the same per :data:`KNEE_BANDS_DEG` band of
        the reference's angle: ``{"0-15": deg or None, ...}``, None where the band has no frame).
    """
    out: dict[str, dict] = {}
    for side in SIDES:
        hip, knee, ankle = _leg_points(points_world, side)
        thigh = np.linalg.norm(knee - hip, axis=1)
        shank = np.linalg.norm(ankle - knee, axis=1)
        entry: dict = {"frames": int(len(thigh))}
        if len(thigh) == 0:
            out[side] = {**entry, "thigh_m": None, "shank_m": None, "implied_knee_rmse_deg": None,
                         "implied_knee_rmse_by_band_deg": {}}
            continue
        cos_true = np.einsum("ij,ij->i", (knee - hip) / thigh[:, None], (ankle - knee) / shank[:, None])
        angle_deg = np.degrees(np.arccos(np.clip(cos_true, -1.0, 1.0)))
        lt, ls = float(thigh.mean()), float(shank.mean())
        d = np.linalg.norm(ankle - hip, axis=1)
        cos_implied = (d ** 2 - lt ** 2 - ls ** 2) / (2.0 * lt * ls)
        error = np.degrees(np.arccos(np.clip(cos_implied, -1.0, 1.0))) - angle_deg
        bands = {}
        for lo, hi in KNEE_BANDS_DEG:
            sel = (angle_deg >= lo) & (angle_deg < hi)
            bands[f"{lo:g}-{hi:g}"] = float(np.sqrt(np.mean(error[sel] ** 2))) if sel.any() else None
        out[side] = {**entry,
                     "thigh_m": {"mean": lt, "std": float(thigh.std()), "range": float(np.ptp(thigh))},
                     "shank_m": {"mean": ls, "std": float(shank.std()), "range": float(np.ptp(shank))},
                     "implied_knee_rmse_deg": float(np.sqrt(np.mean(error ** 2))),
                     "implied_knee_rmse_by_band_deg": bands}
    return out


def format_rigidity(rigidity: dict[str, dict], name: str = "reference") -> list[str]:
    """Text lines of :func:`reference_rigidity` (lengths in mm, angles in deg)."""
    lines = []
    for side, r in rigidity.items():
        if r["thigh_m"] is None:
            lines.append(f"  {name:16s} {side:5s}  no frame with hip, knee and ankle")
            continue
        bands = ", ".join(f"{k} deg {v:.1f}" for k, v in r["implied_knee_rmse_by_band_deg"].items() if v is not None)
        thigh, shank = r["thigh_m"], r["shank_m"]
        lines.append(f"  {name:16s} {side:5s}  thigh {1e3 * thigh['mean']:.0f} mm (std {1e3 * thigh['std']:.1f}, "
                     f"range {1e3 * thigh['range']:.1f}), shank {1e3 * shank['mean']:.0f} mm "
                     f"(std {1e3 * shank['std']:.1f}, range {1e3 * shank['range']:.1f}); knee angle "
                     f"implied by the exact hip-ankle distance: RMSE {r['implied_knee_rmse_deg']:.2f} deg ({bands})")
    return lines


def rigid_chain(points_world: np.ndarray, rotations_world: np.ndarray, thigh_m: dict[str, float],
                shank_m: dict[str, float]) -> np.ndarray:
    """The reference's points with its legs made rigid: orientations kept, lengths constant.

    Each knee is put at ``hip - thigh_m * z_thigh`` and each ankle at ``knee - shank_m * z_shank``
    (the spec's segment z axes point from the distal joint centre to the proximal one). The pelvis
    and hip points are kept (they are rigid with the pelvis in Plug-in-Gait and in the model). This
    is the reference a rigid-chain estimator can match at most, like the inverse kinematics of a
    rigid model that optical-capture validations score against.

    Parameters
    ----------
    points_world : ndarray, shape (N, 7, 3)
        :data:`~ckf_pin.conventions.POINTS`, m.
    rotations_world : ndarray, shape (N, 5, 3, 3)
        :data:`~ckf_pin.conventions.SEGMENTS`, segment to world.
    thigh_m, shank_m : dict
        ``{"left": m, "right": m}``: the constant lengths (for example the subject model's).

    Returns
    -------
    ndarray, shape (N, 7, 3)
    """
    out = np.array(points_world, dtype=float, copy=True)
    rot = np.asarray(rotations_world)
    for side in SIDES:
        z_thigh = rot[:, SEGMENTS.index(f"{side}_thigh"), :, 2]
        z_shank = rot[:, SEGMENTS.index(f"{side}_shank"), :, 2]
        knee = out[:, POINTS.index(f"{side}_hip")] - float(thigh_m[side]) * z_thigh
        out[:, POINTS.index(f"{side}_knee")] = knee
        out[:, POINTS.index(f"{side}_ankle")] = knee - float(shank_m[side]) * z_shank
    return out
