"""report.tables.truncated_metrics: a run of a trajectory file is scored on that file's dwells and
cycles over its first N cycles, not on the standard trajectory's moves (SPEC 17.1)."""

from __future__ import annotations

import json
import shutil

from _cli import run_cli
from pneumpc.experiments.profile import EXAMPLES_DIR
from pneumpc.report.tables import truncated_metrics


def test_a_trajectory_run_is_truncated_on_its_own_cycles(tmp_path):
    traj = tmp_path / "pnp.toml"
    shutil.copy(EXAMPLES_DIR / "pick-and-place.toml", traj)       # 3 cycles of 2 moves
    out = tmp_path / "run"
    assert run_cli(["run", "PTest5", "--trajectory", str(traj), "--out", str(out), "--quiet"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    run = {"metrics": m, "dir": out}
    moves = m["trajectory"]["moves"]
    assert m["n_patterns"] == 3 and len(moves) == 6
    whole = truncated_metrics(run, 3)
    for k in ("rmse_mm", "mae_mm", "msse_mm", "mos_mm", "energy_J", "sse_mm"):
        assert whole[k] == m[k], k
    one = truncated_metrics(run, 1)
    # the file's moves whose dwell ends in the first cycle: the return to the pick station dwells
    # on into the next repetition's opening hold, so it goes with the second cycle (as
    # tests/experiments/test_profile.py has it for compute_metrics)
    assert moves[1]["dwell_end_s"] > one["trajectory"]["cycle_period_s"]
    assert one["trajectory"]["moves"] == moves[:1]
    assert one["sse_mm"] == m["sse_mm"][:1]
    assert len(one["energy_by_cycle_J"]) == 1
    # the file changed since the run: not scored on what it says now
    traj.write_text(traj.read_text().replace("repeat = 3", "repeat = 2"))
    assert truncated_metrics(run, 1) is None
