"""Ahead-of-time kernels (``ckf-pin build-kernels``): the same results as numba, without importing it."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from ckf_pin.urdf import template_path

from ckf_pin import SubjectModel, kernels
from ckf_pin.movements import synthesize
from ckf_pin.simulate import SimulationSettings, simulate_trial
from ckf_pin.trial import write_trial

REPO = Path(__file__).resolve().parents[1]
RUN_AND_REPORT = ("import sys\nfrom ckf_pin.cli import main\nrc = main(sys.argv[1:])\n"
                  "print('NUMBA', 'numba' in sys.modules, file=sys.stderr)\nsys.exit(rc)\n")


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in (kernels.ENV_DIR, kernels.ENV_MODE)}
    env.update(extra)
    return env


@pytest.fixture(scope="module")
def build_dir(tmp_path_factory) -> Path:
    """A build made by the command itself, in a directory of its own."""
    directory = tmp_path_factory.mktemp("aot")
    done = subprocess.run([sys.executable, "-P", "-m", "ckf_pin.cli", "build-kernels", "--dir", str(directory)],
                          capture_output=True, text=True, env=_env(), timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "ahead-of-time kernels ckf_kernels_" in done.stdout
    return directory


@pytest.fixture(scope="module")
def walk_trial(tmp_path_factory) -> Path:
    model = SubjectModel.from_urdf(template_path())
    ref = synthesize("walk", model, duration_s=8.0, seed=5)
    trial = simulate_trial(ref.time_s, 100.0, ref.reference, model,
                           SimulationSettings(sigma_dist_m=0.1, seed=5, dropout_fraction=0.05))
    trial.reference = ref.reference
    return write_trial(tmp_path_factory.mktemp("trial") / "walk", trial, model_file=str(template_path()))


@pytest.fixture
def use_build(build_dir, monkeypatch):
    """This process looks for builds in ``build_dir`` (and forgets it afterwards)."""
    monkeypatch.setenv(kernels.ENV_DIR, str(build_dir))
    monkeypatch.delenv(kernels.ENV_MODE, raising=False)
    kernels.reset()
    yield build_dir
    kernels.reset()


def test_every_module_with_kernels_keys_the_build():
    """A build is keyed on the source of KERNEL_MODULES: every module that defines a kernel is one of them."""
    defining = {p.stem for p in (REPO / "ckf_pin").glob("*.py") if re.search(r"^@kernel\b", p.read_text(), re.M)}
    assert defining == set(kernels.KERNEL_MODULES)


@pytest.mark.parametrize("mode", ["--causal", "smoothed"])
def test_a_run_on_the_build_equals_numba_and_never_imports_it(build_dir, walk_trial, tmp_path, mode):
    outputs = {}
    for name, env in (("aot", _env(**{kernels.ENV_DIR: str(build_dir)})), ("jit", _env(**{kernels.ENV_MODE: "jit"}))):
        out = tmp_path / f"{name}.csv"
        cmd = [sys.executable, "-P", "-c", RUN_AND_REPORT, "run", str(walk_trial), "-o", str(out)]
        done = subprocess.run(cmd + ([mode] if mode.startswith("--") else []), capture_output=True, text=True,
                              env=env, timeout=600)
        assert done.returncode == 0, done.stderr[-3000:]
        assert f"NUMBA {name == 'jit'}" in done.stderr
        outputs[name] = out.read_bytes()
    assert outputs["aot"] == outputs["jit"]


def _filter_args(n: int = 50):
    from ckf_pin.ckf import FilterSettings, new_counters, new_workspace

    rng = np.random.default_rng(0)
    x = np.zeros(18)
    x[3:6] = [0.0, 0.1, -0.85]
    x[6:9] = [0.0, -0.1, -0.85]
    geo = np.zeros((n, 2, 4, 3))
    geo[:, :, 0] = [[0.0, 0.1, 0.0], [0.0, -0.1, 0.0]]
    geo[:, :, 1] = [0.0, 0.0, -0.42]
    geo[:, :, 2] = [0.0, 0.0, -0.43]
    geo[:, :, 3] = [0.0, 1.0, 0.0]
    distances = np.full((n, 2), 0.86)
    return [0, n, x, 0.01 * np.eye(18), rng.normal(0.0, 0.5, (n, 9)), np.zeros((n, 2), np.int8), distances,
            geo, np.array([[0.0, 2.8], [0.0, 2.8]]), FilterSettings().core(), 0.01, -0.9, 0.0, new_workspace(),
            new_counters(), np.zeros((n, 18)), np.zeros((n, 18)), np.empty((0, 18)), np.empty((0, 18, 18)),
            np.empty((0, 18)), np.empty((0, 18, 18)), 0]


def test_arguments_the_build_was_not_made_for_go_to_numba(use_build):
    from ckf_pin import ckf

    key = "ckf_pin.ckf.run_filter"
    args = _filter_args()
    compiled = kernels._aot_function(key, tuple(args))
    assert compiled is not None
    a, b = _filter_args(), _filter_args()
    kernels.use_numba()
    assert compiled(*a) == kernels._REGISTRY[key].dispatcher(*b) == 50
    assert not isinstance(ckf.run_filter, kernels.Kernel)  # numba's dispatcher, in every module's namespace
    for got, want in zip(a, b, strict=True):
        if isinstance(got, np.ndarray):
            np.testing.assert_array_equal(got, want)
    assert np.abs(a[15]).max() > 0.1  # the filter ran
    wide = np.zeros((50, 18))
    wide[:, :9] = args[4]
    for i, other in ((4, wide[:, :9]), (4, args[4].astype(np.float32)), (1, 50.0), (3, np.asfortranarray(args[3]))):
        changed = list(args)
        changed[i] = other
        assert kernels._aot_function(key, tuple(changed)) is None, i


def test_a_build_for_another_source_or_a_broken_one_is_not_used(use_build, tmp_path, monkeypatch):
    assert "ahead-of-time kernels ckf_kernels_" in kernels.aot_status()
    monkeypatch.setattr(kernels, "source_tag", lambda: "0" * 16)
    kernels.reset()
    assert kernels._load() is None
    assert "no ahead-of-time kernels for this source" in kernels.aot_status()
    monkeypatch.undo()
    # the manifest and a library that is no library
    broken = tmp_path / "broken"
    broken.mkdir()
    for manifest in use_build.glob("ckf_kernels_*.json"):
        shutil.copy(manifest, broken / manifest.name)
    for library in use_build.glob("ckf_kernels_*.so"):
        (broken / library.name).write_bytes(b"not a shared library")
    monkeypatch.setenv(kernels.ENV_DIR, str(broken))
    kernels.reset()
    assert kernels._load() is None
    monkeypatch.setenv(kernels.ENV_DIR, str(use_build))
    monkeypatch.setenv(kernels.ENV_MODE, "jit")
    kernels.reset()
    assert kernels._load() is None and "off" in kernels.aot_status()


def test_an_inline_kernel_is_inlined_by_numba_and_still_callable_from_python():
    """``@kernel(inline=True)`` reaches numba as ``inline="always"``; called from Python it runs on its own."""
    code = ("import numpy as np\n"
            "from ckf_pin import ckf, kernels, leg\n"
            "kernels.use_numba()\n"
            "assert kernels._REGISTRY['ckf_pin.leg.dot3'].inline\n"
            "assert leg.dot3.targetoptions.get('inline') == 'always', leg.dot3.targetoptions\n"
            "assert not kernels._REGISTRY['ckf_pin.ckf.run_filter'].inline\n"
            "a, b = np.array([1.0, -2.0, 0.5]), np.array([3.0, 0.25, 4.0])\n"
            "assert leg.dot3(a, b) == 1.0 * 3.0 - 2.0 * 0.25 + 0.5 * 4.0\n")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_DISABLE_JIT"}
    done = subprocess.run([sys.executable, "-P", "-c", code], capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stderr
