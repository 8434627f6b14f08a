"""Per-subject calibration: subject dimensions in, a validated subject URDF out.

Importable as ``ckf_pin.calibration`` once the package is installed.
"""

from .anthropometry import lengths_from_stature
from .knee_alignment import (
    KneeHingeFit,
    fit_knee_hinge_deg,
    fit_knee_hinges,
    format_knee_hinges,
    hinge_text,
    knee_frontal_offsets_deg,
)
from .subject import SubjectDimensions, dimensions_from_inputs, dimensions_from_toml
from .urdf_writer import build_robot, plain_hinge_urdf, urdf_string, write_subject_urdf

__all__ = [
    "KneeHingeFit",
    "SubjectDimensions",
    "build_robot",
    "dimensions_from_inputs",
    "dimensions_from_toml",
    "fit_knee_hinge_deg",
    "fit_knee_hinges",
    "format_knee_hinges",
    "hinge_text",
    "knee_frontal_offsets_deg",
    "lengths_from_stature",
    "plain_hinge_urdf",
    "urdf_string",
    "write_subject_urdf",
]
