"""User trajectories end to end (SPEC 17.1): the ``trajectory.file`` key (round trip, fingerprint,
relative paths), ``pneumpc run --trajectory`` tracking a CSV and a TOML profile on the twin, the
exit status of a setpoint outside the stroke, studies, ``rig run`` and the Gym environment."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from _cli import run_cli
from pneumpc.errors import PneumpcConfigError
from pneumpc.experiments.config import (
    allowed_keys, apply_overrides, config_to_dict, config_to_toml, load_config_file)
from pneumpc.experiments.fingerprint import config_fingerprint
from pneumpc.experiments.registry import get_experiment

CSV = "t_s,y_m\n0,0\n0.25,0\n0.26,0.04\n1.5,0.04\n2.0,0.08\n3.0,0.08\n"
TOML = """[trajectory]
start_m = 0.0
segments = [
  {kind = "hold", duration_s = 0.25},
  {kind = "scurve", to_m = 0.06, duration_s = 0.5},
  {kind = "hold", duration_s = 1.0},
  {kind = "ramp", to_m = 0.02, duration_s = 0.5},
  {kind = "hold", duration_s = 0.75},
]
"""


_run = run_cli  # pneumpc ARGV in-process -> exit code


def _comparable(cfg):
    d = config_to_dict(cfg)
    d.pop("overrides")
    return d


# ------------------------------------------------------------------ the configuration key

def test_trajectory_key_round_trips_and_follows_the_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "p.csv").write_text(CSV)
    base = get_experiment("PTest5")
    cfg = apply_overrides(base, {"trajectory.file": "p.csv"})     # relative: the working directory
    assert cfg.trajectory.file == str((tmp_path / "p.csv").resolve())
    assert len(cfg.trajectory.sha256) == 64
    assert cfg.duration_s == 3.0 and cfg.n_steps == 301             # the file's, not n_patterns'
    assert "trajectory.file" in allowed_keys() and "trajectory.sha256" in allowed_keys()
    text = config_to_toml(cfg)
    assert "[trajectory]" in text and cfg.trajectory.sha256 in text
    f = tmp_path / "elsewhere" / "c.toml"
    f.parent.mkdir()
    f.write_text(text)
    back = load_config_file(base, f)
    assert _comparable(back) == _comparable(cfg)
    assert config_fingerprint(back) == config_fingerprint(cfg)
    # the standard trajectory's records carry no trajectory entry (unchanged)
    assert "trajectory" not in config_to_dict(base) and "[trajectory]" not in config_to_toml(base)
    assert apply_overrides(cfg, {"trajectory.file": ""}).profile is None


def test_fingerprint_follows_the_content_not_only_the_path(tmp_path):
    f = tmp_path / "p.csv"
    f.write_text(CSV)
    base = get_experiment("PTest5")
    a = apply_overrides(base, {"trajectory.file": str(f)})
    saved = tmp_path / "a.toml"
    saved.write_text(config_to_toml(a))
    f.write_text(CSV.replace("0.08", "0.07"))
    b = apply_overrides(base, {"trajectory.file": str(f)})
    assert a.trajectory.file == b.trajectory.file
    assert config_fingerprint(a) != config_fingerprint(b)
    assert config_fingerprint(base) not in (config_fingerprint(a), config_fingerprint(b))
    # a configuration recorded with the old content refuses the changed file
    with pytest.raises(PneumpcConfigError, match="has changed since"):
        load_config_file(base, saved)
    with pytest.raises(PneumpcConfigError, match="has changed since"):
        a.profile  # noqa: B018 - the property re-reads and checks the file


def test_relative_path_in_a_config_file_is_the_config_folder(tmp_path, monkeypatch):
    (tmp_path / "cfgdir").mkdir()
    (tmp_path / "cfgdir" / "moves.toml").write_text(TOML)
    (tmp_path / "cfgdir" / "run.toml").write_text('[trajectory]\nfile = "moves.toml"\n')
    monkeypatch.chdir(tmp_path)                                      # not the config's folder
    cfg = load_config_file(get_experiment("PTest5"), tmp_path / "cfgdir" / "run.toml")
    assert cfg.trajectory.file == str((tmp_path / "cfgdir" / "moves.toml").resolve())
    assert cfg.duration_s == 3.0


def test_bad_combinations_are_refused(tmp_path):
    f = tmp_path / "p.csv"
    f.write_text(CSV)
    base = get_experiment("PTest5")
    with pytest.raises(PneumpcConfigError, match="idle_s"):
        apply_overrides(base, {"idle_s": 1.0, "trajectory.file": str(f)})
    with pytest.raises(PneumpcConfigError, match="set the file first"):
        apply_overrides(base, {"trajectory.sha256": "00"})
    with pytest.raises(PneumpcConfigError, match="does not exist"):
        apply_overrides(base, {"trajectory.file": str(tmp_path / "nope.csv")})
    # the stroke is checked against the final parameters, whatever the order of the keys
    g = tmp_path / "far.csv"
    g.write_text("t_s,y_m\n0,0\n1,0.115\n2,0.115\n")
    with pytest.raises(PneumpcConfigError, match=r"row 2 \(line 3\)"):
        apply_overrides(base, {"trajectory.file": str(g), "params.geometry.y_max": 0.11})


def test_a_study_file_resolves_a_relative_trajectory_against_its_folder(tmp_path, monkeypatch):
    from pneumpc.studies.spec import load_study

    d = tmp_path / "study"
    d.mkdir()
    (d / "p.csv").write_text(CSV)
    (d / "s.toml").write_text('experiment = "PTest5"\n[set]\n"trajectory.file" = "p.csv"\n'
                              '[grid]\n"controller.w_p" = [0.0, 9e-5]\n')
    monkeypatch.chdir(tmp_path)
    spec = load_study(d / "s.toml")
    assert spec.fixed["trajectory.file"] == str((d / "p.csv").resolve())
    cfg = apply_overrides(get_experiment("PTest5"), spec.fixed)
    assert cfg.duration_s == 3.0


# ------------------------------------------------------------------ runs on the twin

@pytest.mark.parametrize("name,text", [("my.csv", CSV), ("my.toml", TOML)])
def test_run_tracks_a_user_trajectory(tmp_path, monkeypatch, name, text):
    monkeypatch.chdir(tmp_path)
    (tmp_path / name).write_text(text)
    assert _run(["run", "PTest5", "--trajectory", name, "--out", "D", "--quiet"]) == 0
    m = json.loads((tmp_path / "D" / "metrics.json").read_text())
    from pneumpc.experiments.profile import load_profile

    prof = load_profile(tmp_path / name)
    mv = prof.moves()
    assert len(mv) == 2 and m["duration_s"] == pytest.approx(3.0)
    # the SSE windows are the profile's dwells' (SPEC 7: 0.3 s ending 0.1 s before each dwell ends)
    assert m["sse_windows_s"] == [pytest.approx(list(x.sse_window)) for x in mv]
    assert m["trajectory"]["file"] == str((tmp_path / name).resolve())
    # tracking: every dwell reached and settled, steady-state error within 2.5 mm (measured on
    # the default reading: CSV -0.69 / -1.26 mm, TOML 0.09 / -1.98 mm), overshoot within 5 mm
    assert not m["stalled"] and "#" not in m["sse_flags"]
    assert all(abs(v) < 2.5 for v in m["sse_mm"]), m["sse_mm"]
    assert all(o is not None and o < 5.0 for o in m["os_mm"]), m["os_mm"]
    assert len(m["energy_by_cycle_J"]) == 1 and m["energy_by_cycle_J"][0] == pytest.approx(
        m["energy_J"]["system"], rel=1e-9)
    # the run's config records the absolute path and the content hash
    cfg_toml = (tmp_path / "D" / "config.toml").read_text()
    assert str((tmp_path / name).resolve()) in cfg_toml and prof.sha256 in cfg_toml
    # the recorded setpoint is the profile
    import pandas as pd

    df = pd.read_parquet(tmp_path / "D" / "timeseries.parquet")
    assert np.max(np.abs(df["yd_m"].to_numpy() - prof.setpoint(df["t_s"].to_numpy()))) < 1e-12


def test_a_setpoint_outside_the_stroke_exits_2_naming_the_row(tmp_path, capsys):
    f = tmp_path / "bad.csv"
    f.write_text("t_s,y_m\n0,0\n1,0.05\n2,0.15\n3,0.05\n")
    assert _run(["run", "PTest5", "--trajectory", str(f), "--out", str(tmp_path / "D")]) == 2
    err = capsys.readouterr().err
    assert "row 3 (line 4)" in err and "0.15" in err and "stroke" in err and str(f) in err
    assert not (tmp_path / "D").exists()
    g = tmp_path / "bad.toml"
    g.write_text(TOML.replace('"ramp"', '"zigzag"'))
    assert _run(["run", "PTest5", "--trajectory", str(g), "--out", str(tmp_path / "E")]) == 2
    assert "segment 4" in capsys.readouterr().err


def test_print_config_and_examples_by_name(capsys):
    assert _run(["run", "PTest5", "--trajectory", "pick-and-place", "--print-config"]) == 0
    out = capsys.readouterr().out
    assert "[trajectory]" in out and "pick-and-place.toml" in out


def test_rig_run_takes_a_trajectory(tmp_path):
    f = tmp_path / "p.csv"
    f.write_text(CSV)
    code = _run(["rig", "run", "PTest5", "--io", "sim", "--trajectory", str(f), "--duration", "0.5",
                 "--out", str(tmp_path / "R"), "--no-diagnosis"])
    assert code == 0
    m = json.loads((tmp_path / "R" / "metrics.json").read_text())
    assert m["trajectory"]["file"] == str(f.resolve())
    assert m["config"]["trajectory"]["sha256"] == m["trajectory"]["sha256"]


def test_gym_env_follows_a_trajectory_file(tmp_path):
    from pneumpc.gym import PneumaticEnv
    from pneumpc.experiments.profile import load_profile

    f = tmp_path / "p.toml"
    f.write_text(TOML)
    env = PneumaticEnv("DPC", trajectory=str(f))
    obs, _ = env.reset(seed=0)
    prof = load_profile(f)
    assert env.loop.n_steps == 301
    for k in range(1, 40):
        obs, *_ = env.step(0)
        assert obs[6] == pytest.approx(prof.setpoint(k * 0.01), abs=1e-12)


def test_the_standard_trajectory_file_scores_as_the_standard_run(tmp_path):
    """Oracle: the profile path (file -> Profile -> setpoint, moves from dwells) gives the metrics
    of the standard path (standard_setpoint, moves(2)) on the same plant and controller."""
    from pneumpc.runs.runner import run_experiment

    base = get_experiment("PTest5")
    std = run_experiment(base, tmp_path / "std", figures=False).metrics
    viaf = run_experiment(apply_overrides(base, {"trajectory.file": "standard"}), tmp_path / "file",
                          figures=False).metrics
    differ = {"energy_by_cycle_J", "n_patterns", "trajectory", "overrides", "config", "fingerprint",
              "solve_time_ms", "wall_time_s"}
    for key in set(std) | set(viaf):
        if key not in differ:
            assert viaf.get(key) == std.get(key), key
    # one cycle (the file) against two patterns: the last cumulative value is the same
    assert viaf["energy_by_cycle_J"] == std["energy_by_cycle_J"][-1:]
