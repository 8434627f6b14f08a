"""The ahead-of-time build of the kernels (``ckf-pin build-kernels``).

The build runs the estimator's own code paths on a short synthetic trial with
numba (causal and smoothed, both algorithms, the chunked command-line run and
the streaming estimator), takes the argument types every kernel was called with
from Python (its dispatcher's overloads: kernels called only from compiled code
have none), and compiles each (kernel, types) pair with ``numba.pycc``
into one extension module, with a JSON manifest of what it exports. The module
and manifest are named by :func:`ckf_pin.kernels.source_tag`, so an edited
kernel source (or another numpy, numba or Python) is simply not found and numba
compiles as before. Needs a C compiler (numba.pycc links its output with the
platform's compiler).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from . import kernels


def _spec(t: Any) -> list | None:
    """A numba type as a JSON argument check (None: not exported, numba serves such calls)."""
    from numba import types

    if isinstance(t, types.Array):
        if t.layout not in ("C", "F", "A"):
            return None
        return ["array", np.dtype(str(t.dtype) if str(t.dtype) != "bool" else "bool").str, t.ndim, t.layout,
                bool(t.mutable)]
    if isinstance(t, types.Boolean):
        return ["bool"]
    if isinstance(t, types.Integer) and t == types.int64:
        return ["int"]
    if isinstance(t, types.Float) and t.bitwidth == 64:
        return ["float"]
    if isinstance(t, (types.NamedTuple, types.NamedUniTuple)):
        fields = [_spec(x) for x in t.types]
        if any(f is None for f in fields):
            return None
        return ["tuple", f"{t.instance_class.__module__}.{t.instance_class.__qualname__}", fields]
    return None


def exercise_kernels() -> None:
    """Run the estimator's paths on a short synthetic trial, so numba compiles every kernel they call."""
    from .chunked import run_causal_chunked
    from .conventions import SENSORS
    from .estimator import Estimator, EstimatorSettings, StreamingEstimator, StreamSample
    from .initialisation import ReferenceStart
    from .model import SubjectModel
    from .movements import synthesize
    from .simulate import SimulationSettings, simulate_trial
    from .trial import write_trial
    from .urdf import template_path

    model = SubjectModel.from_urdf(template_path())
    ref = synthesize("walk", model, duration_s=6.0, seed=0, standing_start_s=2.0)
    assert ref.reference is not None
    reference = ref.reference
    trial = simulate_trial(ref.time_s, 100.0, reference, model,
                           SimulationSettings(sigma_dist_m=0.1, seed=0, dropout_fraction=0.05))
    for algorithm in ("ckf-3imu+d", "ckf-3imu"):
        for mode in ("smoothed", "causal"):
            for init in ("reference", "standing"):
                Estimator(EstimatorSettings(algorithm=algorithm, mode=mode, init=init)).estimate(trial, model)
    with tempfile.TemporaryDirectory() as tmp:
        for fmt in ("csv", "parquet"):
            directory = write_trial(Path(tmp) / f"trial-{fmt}", trial, model_file=str(template_path()),
                                    table_format=fmt)
            run_causal_chunked(directory, model, EstimatorSettings(), Path(tmp) / f"estimate.{fmt}",
                               chunk_rows=250)
    stream = StreamingEstimator(EstimatorSettings())
    stream.start(model, trial.sampling_rate_hz, distance_sigma_m=trial.distance_sigma_m,
                 position_m={s: trial.sensors[s].position_m for s in SENSORS},
                 reference_start=ReferenceStart.from_reference(reference))
    for _ in stream.run(StreamSample.from_trial(trial, k) for k in range(trial.n_samples)):
        pass


def build_kernels(directory: Path | None = None, progress: bool = True) -> Path:
    """Record, compile and install the build for this source; returns the manifest's path.

    Raises
    ------
    RuntimeError
        If the compilation fails (no C compiler, for example).
    """
    import inspect
    import json

    import numba
    from numba.pycc import CC

    t0 = time.perf_counter()
    previous = os.environ.get(kernels.ENV_MODE)
    os.environ[kernels.ENV_MODE] = "jit"  # exercise numba, whatever build exists
    kernels.reset()
    try:
        kernels.use_numba()
        exercise_kernels()
    finally:
        if previous is None:
            os.environ.pop(kernels.ENV_MODE, None)
        else:
            os.environ[kernels.ENV_MODE] = previous
        kernels.reset()
    directory = Path(directory) if directory is not None else kernels.kernel_dir()
    tag = kernels.source_tag()
    name = kernels.build_name(tag)
    cc = CC(name)
    cc.verbose = False
    exports: dict[str, list[dict]] = {}
    n = 0
    for key in sorted(kernels._REGISTRY):
        k = kernels._REGISTRY[key]
        n_params = len(inspect.signature(k.py_func).parameters)
        for argtypes, overload in sorted(k.dispatcher.overloads.items(), key=lambda item: str(item[0])):
            specs = [_spec(t) for t in argtypes]
            if len(argtypes) != n_params or any(s is None for s in specs):
                continue  # defaults left out, or a type the check cannot describe: numba serves it
            export = f"k{n}"
            n += 1
            cc.export(export, overload.signature.return_type(*argtypes))(k.py_func)
            exports.setdefault(key, []).append({"name": export, "args": specs})
    if progress:
        print(f"compiling {n} kernels ahead of time (numba {numba.__version__}) ...", file=sys.stderr, flush=True)
    directory.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=directory) as tmp:
        cc.output_dir = tmp
        try:
            cc.compile()
        except Exception as exc:  # distutils / the compiler: report, numba keeps serving
            raise RuntimeError(f"the ahead-of-time compilation failed ({type(exc).__name__}: {exc}); "
                               "it needs a C compiler; without a build numba compiles on first use") from exc
        built = [p for p in Path(tmp).iterdir() if p.name.startswith(name) and p.suffix in (".so", ".pyd")]
        if len(built) != 1:
            raise RuntimeError(f"the ahead-of-time compilation left {[p.name for p in Path(tmp).iterdir()]}")
        library = directory / built[0].name
        os.replace(built[0], library)  # the same file system: the temporary folder is inside ``directory``
        manifest = directory / f"{name}.json"
        partial = Path(tmp) / "manifest.json"
        partial.write_text(json.dumps({"tag": tag, "exports": {"__file__": library.name, **exports}}, indent=1))
        os.replace(partial, manifest)
    kernels.reset()
    if progress:
        print(f"built {library} in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return manifest
