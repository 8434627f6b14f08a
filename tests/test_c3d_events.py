"""C3D import keeps the file's clock and its foot-strike/foot-off events; evaluate aligns them with the
detected stationary phases."""

from __future__ import annotations

import json

import numpy as np
import pytest
from ckf_pin.examples import example_path

from ckf_pin.c3d import read_c3d
from ckf_pin.cli import main
from ckf_pin.errors import InputError
from ckf_pin.evaluation import event_alignment, stationary_phases
from ckf_pin.trial import Events, read_events, read_reference, read_trial


def _ezc3d_events(path):
    """(time s, side, event) of the file's Foot Strike / Foot Off events, straight from ezc3d's parameters."""
    import ezc3d

    c3d = ezc3d.c3d(str(path))
    ev = c3d["parameters"]["EVENT"]
    n = int(ev["USED"]["value"][0])
    times = np.asarray(ev["TIMES"]["value"])
    names = {"Foot Strike": "foot_strike", "Foot Off": "foot_off"}
    out = [(60 * float(times[0, i]) + float(times[1, i]), ev["CONTEXTS"]["value"][i].strip().lower(),
            names[ev["LABELS"]["value"][i].strip()]) for i in range(n)]
    return sorted(out), c3d


def test_events_and_time_offset_match_the_file(gaitalytics_c3d):
    expected, c3d = _ezc3d_events(gaitalytics_c3d)
    rec = read_c3d(gaitalytics_c3d)
    rate = float(c3d["parameters"]["POINT"]["RATE"]["value"][0])
    first = c3d["header"]["points"]["first_frame"]  # ezc3d: 0-based; TRIAL:ACTUAL_START_FIELD is 1-based
    assert first == c3d["parameters"]["TRIAL"]["ACTUAL_START_FIELD"]["value"][0] - 1 == 44
    assert rec.first_frame_time_s == pytest.approx(first / rate, abs=1e-12)
    assert rec.time_s[0] == pytest.approx(0.44, abs=1e-12)
    assert np.allclose(np.diff(rec.time_s), 1 / rate)
    assert rec.events is not None and len(rec.events) == len(expected) == 43
    got = list(zip(rec.events.time_s, rec.events.side, rec.events.event, strict=True))
    for (t, side, kind), (te, se, ke) in zip(got, expected, strict=True):
        assert (side, kind) == (se, ke) and t == pytest.approx(te, abs=1e-9)
    assert rec.events.times("left", "foot_strike")[0] == pytest.approx(1.07, abs=1e-6)
    # events lie on the recording's clock: every one falls inside the frames
    assert rec.time_s[0] <= rec.events.time_s.min() and rec.events.time_s.max() <= rec.time_s[-1]
    # the clock shift leaves the data alone: positions are the bundled example's (imported with time from 0)
    example = read_trial(example_path("treadmill_walk"))
    assert np.max(np.abs(example.reference.points_world - rec.reference.points_world)) < 1e-7


def test_import_writes_events_read_back_and_evaluate_aligns(gaitalytics_c3d, tmp_path, capsys):
    trial_dir = tmp_path / "walk"
    assert main(["import-c3d", str(gaitalytics_c3d), "-o", str(trial_dir)]) == 0
    assert "43 foot strikes and foot offs" in capsys.readouterr().out
    trial = read_trial(trial_dir, require_sensors=False)
    expected, _ = _ezc3d_events(gaitalytics_c3d)
    assert trial.events is not None
    assert np.allclose(trial.events.time_s, [e[0] for e in expected], atol=1e-8)
    assert list(trial.events.side) == [e[1] for e in expected]
    assert trial.time_s[0] == pytest.approx(0.44)
    assert main(["simulate", str(trial_dir), "--sigma-dist", "0.1"]) == 0
    trial = read_trial(trial_dir)
    assert trial.events is not None and len(trial.events) == 43  # simulate keeps the events
    est = tmp_path / "est.csv"
    assert main(["run", str(trial_dir), "-o", str(est), "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(est), str(trial_dir)]) == 0
    out = capsys.readouterr().out
    assert "stationary phases vs recorded events" in out
    assert "foot strike -> phase start:" in out and "phase end -> foot off:" in out
    metrics = json.loads((tmp_path / "est.metrics.json").read_text())
    a = metrics["event_alignment"]
    assert a["foot_strike"]["events"] == 22 and a["foot_off"]["events"] == 21 and a["events_outside_trial"] == 0
    # the printed numbers are the JSON's, recomputed here from the estimate's flags
    _, pose = read_reference(est)
    again = event_alignment(trial.time_s, pose.foot_stationary, trial.events)
    assert again == a
    s = a["foot_strike"]
    assert f"{s['mean_s']:.3f} / {s['median_s']:.3f} / {s['max_s']:.3f}" in out
    assert f"{s['within_window']}/22 within 0.3 s" in out
    # the detector (precision 1.00, recall 0.42 on this walk) finds most stances, late after the heel strike
    assert s["matched"] >= 18 and 0.0 < s["median_s"] < 0.4


def test_bundled_example_events_are_the_files_on_its_clock(gaitalytics_c3d):
    rec = read_c3d(gaitalytics_c3d)
    example = read_trial(example_path("treadmill_walk"))
    assert example.time_s[0] == 0.0  # imported before the clock was kept: shifted by the first frame's time
    assert example.events is not None
    assert np.allclose(example.events.time_s, rec.events.time_s - rec.time_s[0], atol=1e-8)
    assert example.events.side == rec.events.side and example.events.event == rec.events.event


def test_event_alignment_known_lags():
    rate = 100.0
    t = np.arange(1000) / rate
    flags = np.zeros((1000, 2), dtype=bool)
    strikes = [1.0, 3.0, 5.0, 7.0]
    offs = [2.0, 4.0, 6.0, 8.0]
    # left: each stance detected from 0.1 s after the strike to 0.2 s before the foot off, except the third
    for s, o in zip(strikes, offs, strict=True):
        if s != 5.0:
            flags[int(round((s + 0.1) * rate)):int(round((o - 0.2) * rate)) + 1, 0] = True
    # right: flagged 0.05 s before its strike (negative lag), ending after its foot off by 0.4 s
    flags[int(round(0.95 * rate)):int(round(2.4 * rate)) + 1, 1] = True
    events = Events(np.array(strikes + offs + [1.0, 2.0, 9.995 + 1]),
                    ("left",) * 8 + ("right",) * 3, ("foot_strike",) * 4 + ("foot_off",) * 4
                    + ("foot_strike", "foot_off", "foot_off"))
    assert stationary_phases(t, flags[:, 1]) == [(pytest.approx(0.95), pytest.approx(2.4))]
    a = event_alignment(t, flags, events)
    fs, fo = a["foot_strike"], a["foot_off"]
    assert fs["events"] == 5 and fs["matched"] == 4  # the left stance at 5 s was missed
    assert fs["mean_s"] == pytest.approx((3 * 0.1 - 0.05) / 4) and fs["max_s"] == pytest.approx(0.1)
    assert fs["min_s"] == pytest.approx(-0.05) and fs["within_window"] == 4 and fs["share_within_window"] == 0.8
    assert fo["events"] == 5 and fo["matched"] == 4
    assert fo["median_s"] == pytest.approx(0.2) and fo["min_s"] == pytest.approx(-0.4)
    assert fo["within_window"] == 3
    assert a["events_outside_trial"] == 1


def test_events_csv_refusals(tmp_path):
    path = tmp_path / "events.csv"
    path.write_text("time_s,side,event\n0.5,left,foot_strike\n0.7,middle,foot_off\n")
    with pytest.raises(InputError, match=r"side \(row 3\).*left, right"):
        read_events(path)
    path.write_text("time_s,side,event\n0.5,left,heel_strike\n")
    with pytest.raises(InputError, match=r"event \(row 2\).*foot_strike, foot_off"):
        read_events(path)
    path.write_text("time_s,side\n0.5,left\n")
    with pytest.raises(InputError, match="event"):
        read_events(path)
    path.write_text("time_s,side,event\nsoon,left,foot_off\n")
    with pytest.raises(InputError, match=r"time_s \(row 2\)"):
        read_events(path)
    path.write_text("time_s,side,event\n0.9,right,foot_off\n0.5,left,foot_strike\n")
    ev = read_events(path)
    assert list(ev.time_s) == [0.5, 0.9] and ev.side == ("left", "right")  # sorted by time


def test_a_gap_inside_the_recording_is_filled_when_short_and_refused_when_long(gaitalytics_c3d, tmp_path):
    """A needed point missing inside the recording: 5 frames (0.05 s) are interpolated and every frame is kept;
    30 frames (0.3 s) are refused naming the point and the frames (the longest complete run is never kept
    silently)."""
    import ezc3d

    full = read_c3d(gaitalytics_c3d)
    for frames, refused in ((5, False), (30, True)):
        c3d = ezc3d.c3d(str(gaitalytics_c3d))
        labels = [s.strip() for s in c3d["parameters"]["POINT"]["LABELS"]["value"]]
        points = c3d["data"]["points"]
        points[:3, labels.index("LFEO"), 500:500 + frames] = np.nan
        c3d["data"]["points"] = points
        path = tmp_path / f"gap{frames}.c3d"
        c3d.write(str(path))
        if refused:
            with pytest.raises(InputError, match=r"LFEO.*frames 501-530"):
                read_c3d(path)
        else:
            got = read_c3d(path)
            assert len(got.time_s) == len(full.time_s)
            np.testing.assert_allclose(got.time_s, full.time_s)
