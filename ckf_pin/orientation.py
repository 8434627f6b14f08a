"""IMU orientation from acc/gyr(/mag) with VQF (Laidig & Seel 2023), when a trial has no quaternions.

VQF's quaternions are ``w, x, y, z``, sensor-to-earth, earth z up (9D: x east
when a magnetometer is used; 6D: heading arbitrary). That matches the spec's
world (z up, arbitrary but shared heading) once a common heading is fixed:
with magnetometers all sensors share north; without, the initialisation
(:mod:`ckf_pin.initialisation`) aligns the headings.

Two modes: "offline" (VQF's forward-backward offline filter, for recorded
trials) and "online" (VQF's causal filter, sample by sample:
:class:`OnlineOrientation`; the batch form gives the same numbers).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

import numpy as np

from .conventions import matrix_to_quat_wxyz, quat_wxyz_to_matrix, rot_z

OrientationMode = Literal["offline", "online"]


def orientation_from_imu(acc: np.ndarray, gyr: np.ndarray, mag: np.ndarray | None, rate_hz: float,
                         initial_rotation: np.ndarray | None = None,
                         mode: OrientationMode = "offline") -> np.ndarray:
    """Sensor-to-world quaternions (w, x, y, z), shape (N, 4), from VQF.

    Parameters
    ----------
    acc : ndarray, shape (N, 3)
        m/s², sensor frame.
    gyr : ndarray, shape (N, 3)
        rad/s, sensor frame.
    mag : ndarray or None, shape (N, 3)
        Any unit; used for a 9D (north-referenced) heading when given.
    rate_hz : float
    initial_rotation : ndarray, shape (3, 3), optional
        If given, the heading is rotated so that the first sample's heading
        matches it (used by the simulator to play an IMU vendor in our world).
    mode : {"offline", "online"}
        VQF's offline (non-causal) filter or its causal one.
    """
    gyr_c = np.ascontiguousarray(gyr, dtype=float)
    acc_c = np.ascontiguousarray(acc, dtype=float)
    mag_c = None if mag is None else np.ascontiguousarray(mag, dtype=float)
    if mode == "offline":
        from vqf import offlineVQF

        out = offlineVQF(gyr_c, acc_c, mag_c, 1.0 / rate_hz)
    else:
        from vqf import VQF

        out = VQF(1.0 / rate_hz).updateBatch(gyr_c, acc_c, mag_c)
    quat = out["quat9D"] if mag is not None else out["quat6D"]
    if initial_rotation is not None:
        r0 = quat_wxyz_to_matrix(quat[0])
        yaw = heading_of(initial_rotation) - heading_of(r0)
        rz = rot_z(yaw)
        quat = matrix_to_quat_wxyz(rz[None] @ quat_wxyz_to_matrix(quat))
    return quat


class OnlineOrientation:
    """VQF's causal filter for one sensor, one sample at a time (the numbers of ``mode="online"``).

    Parameters
    ----------
    rate_hz : float
    """

    def __init__(self, rate_hz: float) -> None:
        from vqf import VQF

        self._vqf = VQF(1.0 / rate_hz)

    def update(self, acc: np.ndarray, gyr: np.ndarray, mag: np.ndarray | None = None) -> np.ndarray:
        """One sample (m/s², rad/s, any mag unit; sensor frame); returns the quaternion (w, x, y, z)."""
        gyr_c = np.ascontiguousarray(gyr, dtype=float)
        acc_c = np.ascontiguousarray(acc, dtype=float)
        if mag is None:
            self._vqf.update(gyr_c, acc_c)
            return np.array(self._vqf.getQuat6D())
        self._vqf.update(gyr_c, acc_c, np.ascontiguousarray(mag, dtype=float))
        return np.array(self._vqf.getQuat9D())


def headings_shared(sensors: Mapping[str, Any]) -> bool:
    """Whether the sensors' orientations share one heading: each has quaternions, or else a magnetometer.

    ``sensors``: recordings with ``quat_wxyz`` and ``mag`` attributes (None when absent). Without
    both, VQF's 6D orientations each have a heading of their own.
    """
    return all(rec.quat_wxyz is not None or rec.mag is not None for rec in sensors.values())


def heading_of(rotation: np.ndarray) -> np.ndarray:
    """Heading (rad) of a frame: the yaw of its x axis projected on the floor (x-y plane).

    Undefined (arbitrary) when the x axis is vertical; segment frames never are in gait.
    """
    r = np.asarray(rotation, dtype=float)
    x = r[..., :, 0]
    return np.arctan2(x[..., 1], x[..., 0])
