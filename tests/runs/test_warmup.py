"""The "compiling kernels (first run only)" stage and the honest ETA (issue 18; D-P12)."""

from __future__ import annotations

import io
import time

import pytest

from pneumpc.experiments.registry import get_experiment
from pneumpc.runs import warmup
from pneumpc.runs.warmup import BAR_FORMAT, RunsBar, prepare_kernels


@pytest.fixture
def stubs(monkeypatch):
    """make_parts and the closed loop replaced: the stage's logic without compiling anything."""
    calls = []
    monkeypatch.setattr(warmup, "make_parts", lambda cfg: (cfg.circuit, None, None, None))

    def slow_loop(plant, ctrl, sp, n_steps, supervisor):
        calls.append((plant, n_steps))
        time.sleep(0.3)

    monkeypatch.setattr(warmup, "simulate_closed_loop", slow_loop)
    monkeypatch.setattr(warmup, "ANNOUNCE_AFTER_S", 0.05)
    return calls


def test_cold_kernels_are_announced_and_timed(stubs, monkeypatch):
    states = iter([["pneumpc.plant._kernel.substep", "pneumpc.models.pump.poly9"], ["pneumpc.models.pump.poly9"]])
    monkeypatch.setattr(warmup, "cold_kernels", lambda: next(states))
    said: list[str] = []
    cfgs = [get_experiment("PTest5"), get_experiment("PTest1"), get_experiment("VTest6")]
    r = prepare_kernels(cfgs, echo=said.append)
    assert stubs == [("DPC", 3), ("VC", 3)]        # one closed loop per circuit and controller kind
    assert r["announced"] and r["compiled"] == ["pneumpc.plant._kernel.substep"]
    assert said[0].startswith("compiling kernels (first run only)")
    assert said[1].startswith("kernels compiled in ") and "1 compiled" in said[1]
    assert r["seconds"] >= 0.6


def test_a_warm_cache_says_nothing(stubs, monkeypatch):
    monkeypatch.setattr(warmup, "cold_kernels", lambda: [])
    said: list[str] = []
    r = prepare_kernels([get_experiment("PTest5")], echo=said.append)
    assert said == [] and not r["announced"] and r["compiled"] == [] and len(stubs) == 1


def test_a_failing_closed_loop_is_reported_not_raised(monkeypatch):
    monkeypatch.setattr(warmup, "make_parts", lambda cfg: (_ for _ in ()).throw(ValueError("bad part")))
    monkeypatch.setattr(warmup, "cold_kernels", lambda: [])
    assert prepare_kernels([get_experiment("PTest5")])["failed"] == "ValueError: bad part"


def test_eta_only_from_completed_runs():
    bar = RunsBar(total=1000, file=io.StringIO(), bar_format=BAR_FORMAT, mininterval=1e9)
    bar.n = 400
    bar.start_t = bar._time() - 40.0          # 400 samples in 40 s
    assert bar.format_dict["eta_text"] == "ETA after the first run"
    bar.runs_done = 1
    assert bar.format_dict["eta_text"] == "ETA ~01:00"    # 600 samples left at 10 samples/s
    bar.n = 20                                # fewer than 5 % done: no estimate yet
    assert bar.format_dict["eta_text"] == "ETA after the first run"
    bar.n = 1000
    assert bar.format_dict["eta_text"] == "done"
    bar.close()
