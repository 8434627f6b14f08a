"""The model cache (ckf_pin.model_cache): the same numbers as Pinocchio's, never stale, and no Pinocchio import."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from ckf_pin.urdf import template_path

from ckf_pin import model_cache
from ckf_pin.errors import ModelError
from ckf_pin.model import SubjectModel


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("CKF_PIN_KERNEL_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv(model_cache.ENV_SWITCH, raising=False)
    return tmp_path / "cache" / "models"


def _urdf(tmp_path, name="subject.urdf", scale_shank=1.0):
    text = template_path().read_text()
    if scale_shank != 1.0:  # move the left ankle joint's origin down: a longer left shank
        import re

        joint = re.search(r'<joint name="left_ankle_fixed".*?</joint>', text, re.S)
        assert joint is not None
        z = re.search(r'xyz="0\.0 0\.0 (-[0-9.]+)"', joint.group(0))
        assert z is not None
        edited = joint.group(0).replace(z.group(1), repr(float(z.group(1)) * scale_shank))
        text = text.replace(joint.group(0), edited)
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_cached_load_has_pinocchios_numbers_and_builds_the_model_on_first_use(tmp_path, cache_dir):
    path = _urdf(tmp_path)
    first = SubjectModel.from_urdf(path)
    entries = list(cache_dir.glob("*.json"))
    assert len(entries) == 1
    cached = SubjectModel.from_urdf(path)
    assert cached._model is None  # Pinocchio's model not built yet
    assert json.dumps(cached._constants(), sort_keys=True) == json.dumps(first._constants(), sort_keys=True)
    for side in ("left", "right"):
        assert cached.thigh_length_m(side) == first.thigh_length_m(side)
        np.testing.assert_array_equal(cached.knee_axis_thigh(side), first.knee_axis_thigh(side))
    q = np.zeros(first.nq)
    q[6] = 1.0
    q[first.nq - 1] = 0.7
    np.testing.assert_array_equal(cached.forward_kinematics(q).points_world, first.forward_kinematics(q).points_world)
    assert cached._model is not None


def test_an_edited_urdf_is_read_again_not_served_from_the_cache(tmp_path, cache_dir):
    path = _urdf(tmp_path)
    before = SubjectModel.from_urdf(path).shank_length_m("left")
    longer = _urdf(tmp_path, scale_shank=1.05)  # the same file name, other bytes
    assert longer == path
    after = SubjectModel.from_urdf(path).shank_length_m("left")
    assert after == pytest.approx(before * 1.05, rel=1e-5)
    assert len(list(cache_dir.glob("*.json"))) == 2


def test_a_damaged_entry_is_ignored_and_rewritten(tmp_path, cache_dir):
    path = _urdf(tmp_path)
    want = SubjectModel.from_urdf(path)._constants()
    (entry,) = cache_dir.glob("*.json")
    implausible = json.loads(json.dumps(want))
    implausible["thigh"]["left"] = 5.0  # a 5 m thigh: check_model_geometry refuses it
    listed = json.loads(json.dumps(want))
    listed["frame_ids"] = [1, 2]
    for damage in ("{not json", json.dumps({"key": entry.stem, "constants": {"nq": 15}}),
                   json.dumps({"key": "another", "constants": want}),
                   json.dumps({"key": entry.stem, "constants": implausible}),
                   json.dumps({"key": entry.stem, "constants": listed})):
        entry.write_text(damage)
        got = SubjectModel.from_urdf(path)
        assert json.dumps(got._constants(), sort_keys=True) == json.dumps(want, sort_keys=True)
        assert json.loads(entry.read_text())["constants"] == json.loads(json.dumps(want))


def test_a_cached_entry_cannot_pass_a_bad_urdf(tmp_path, cache_dir):
    """The key is the file's bytes: a broken edit is read by Pinocchio and refused, as without a cache."""
    path = _urdf(tmp_path)
    SubjectModel.from_urdf(path)
    path.write_text(path.read_text().replace('name="left_knee_flexion"', 'name="left_knee_typo"'))
    with pytest.raises(ModelError, match="left_knee_flexion"):
        SubjectModel.from_urdf(path)


def test_the_switch_turns_the_cache_off(tmp_path, cache_dir, monkeypatch):
    monkeypatch.setenv(model_cache.ENV_SWITCH, "0")
    SubjectModel.from_urdf(_urdf(tmp_path))
    SubjectModel.from_urdf(_urdf(tmp_path))
    assert not cache_dir.exists() or not list(cache_dir.glob("*.json"))


def test_a_run_with_a_cached_model_never_imports_pinocchio(tmp_path):
    """The causal run path needs only what Pinocchio read at load; the second load takes it from the cache."""
    from ckf_pin.movements import synthesize
    from ckf_pin.simulate import SimulationSettings, simulate_trial
    from ckf_pin.trial import write_trial

    urdf = tmp_path / "subject.urdf"  # bytes of its own (a comment), so the first run finds no entry
    urdf.write_text(template_path().read_text().replace("<robot", f"<!-- {tmp_path} -->\n<robot", 1))
    model = SubjectModel.from_urdf(template_path())
    ref = synthesize("walk", model, duration_s=4.0, seed=0)
    trial = simulate_trial(ref.time_s, 100.0, ref.reference, model, SimulationSettings(sigma_dist_m=0.1))
    trial_dir = write_trial(tmp_path / "t", trial, model_file=str(urdf))
    code = ("import sys\n"
            "from ckf_pin.cli import main\n"
            "try:\n"
            f"    rc = main(['run', {str(trial_dir)!r}, '--causal', '-o', {str(tmp_path / 'e.csv')!r}, "
            "'--no-progress', '--force'])\n"
            "except SystemExit as exc:\n"
            "    rc = exc.code\n"
            "assert rc in (0, None), rc\n"
            "print('pinocchio' in sys.modules)\n")
    env = {k: v for k, v in os.environ.items() if k not in ("CKF_PIN_KERNEL_DIR", model_cache.ENV_SWITCH)}
    runs = [subprocess.run([sys.executable, "-P", "-c", code], capture_output=True, text=True, env=env)
            for _ in range(2)]
    for done in runs:
        assert done.returncode == 0, done.stderr
    assert runs[0].stdout.split()[-1] == "True"  # the first load reads the URDF with Pinocchio
    assert runs[1].stdout.split()[-1] == "False"


def test_a_cached_model_builds_pinocchio_from_the_bytes_it_loaded(tmp_path, cache_dir, monkeypatch):
    """Deleting or editing the file after the load, or another working directory, does not matter."""
    import pickle

    path = _urdf(tmp_path)
    first = SubjectModel.from_urdf(path)
    monkeypatch.chdir(tmp_path)
    cached = SubjectModel.from_urdf("subject.urdf")  # a relative path
    frozen = pickle.dumps(SubjectModel.from_urdf("subject.urdf"))
    path.unlink()
    monkeypatch.chdir(cache_dir.parent.parent)
    q = np.r_[np.zeros(6), 1.0, np.zeros(first.nq - 7)]
    q[-1] = 0.5
    want = first.forward_kinematics(q).points_world
    np.testing.assert_array_equal(cached.forward_kinematics(q).points_world, want)
    np.testing.assert_array_equal(pickle.loads(frozen).forward_kinematics(q).points_world, want)


def test_a_plausible_but_altered_entry_fails_its_checksum(tmp_path, cache_dir):
    path = _urdf(tmp_path)
    first = SubjectModel.from_urdf(path)
    (entry,) = cache_dir.glob("*.json")
    data = json.loads(entry.read_text())
    left, right = data["constants"]["q_index"]["left_knee_flexion"], data["constants"]["q_index"]["right_knee_flexion"]
    data["constants"]["q_index"]["left_knee_flexion"], data["constants"]["q_index"]["right_knee_flexion"] = right, left
    entry.write_text(json.dumps(data))  # well-typed, plausible, and wrong: the checksum no longer matches
    again = SubjectModel.from_urdf(path)
    assert again._q_index == first._q_index
    assert again._model is not None  # read with Pinocchio, not served from the entry


def test_an_entry_that_pinocchio_no_longer_agrees_with_is_removed_and_refused(tmp_path, cache_dir):
    """As after a library upgrade the key missed: the first Pinocchio query says so, and the entry goes."""
    path = _urdf(tmp_path)
    SubjectModel.from_urdf(path)
    (entry,) = cache_dir.glob("*.json")
    data = json.loads(entry.read_text())
    true_thigh = data["constants"]["thigh"]["left"]
    data["constants"]["thigh"]["left"] += 1e-9
    data["checksum"] = model_cache._checksum(data["constants"])
    entry.write_text(json.dumps(data))
    cached = SubjectModel.from_urdf(path)
    assert cached._model is None
    with pytest.raises(ModelError, match="differs from what Pinocchio reads"):
        cached.forward_kinematics(np.r_[np.zeros(6), 1.0, np.zeros(cached.nq - 7)])
    assert not entry.exists()
    assert SubjectModel.from_urdf(path).thigh_length_m("left") == true_thigh


def test_the_cache_keeps_a_bounded_number_of_entries(tmp_path, cache_dir, monkeypatch):
    monkeypatch.setattr(model_cache, "MAX_ENTRIES", 3)
    for k in range(5):
        SubjectModel.from_urdf(_urdf(tmp_path, name=f"s{k}.urdf", scale_shank=1.0 + 0.01 * k))
    assert len(list(cache_dir.glob("*.json"))) == 3
