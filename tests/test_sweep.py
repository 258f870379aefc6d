"""`humanx eval`: the batched sweep over the built-in test split with the shipped models."""

import json

import numpy as np

from eval.sweep import markdown_table, run_sweep
from humanx_jax.cli import main


def test_sweep_rows_and_report(tmp_path, capsys):
    res = run_sweep(n_clips=120, frames=80, seeds=2, iv_every=40, max_clips=6, progress=False)
    gt, ours = res["rows"]["ground truth"], res["rows"]["ours (kinematic)"]
    assert res["config"]["clips"] == 6 and res["config"]["seeds"] == 2
    assert abs(gt["fid"]["mean"]) < 1e-3 and gt["fid_cd"]["mean"] < 1e-3  # GT against itself
    for key in ("fid", "mm_dist", "penetration_mm", "floating_mm", "skating_mm", "iv_cm3",
                "fid_cd", "div_cd", "window_latency_ms_batch1"):
        assert np.isfinite(ours[key]["mean"]) and ours[key]["ci95"] >= 0, key
    assert ours["fid"]["mean"] > 0
    table = markdown_table(res)
    assert "ground truth" in table and "Physics: skating_mm" in table
    out = tmp_path / "r.json"
    assert main(["eval", "--n-clips", "120", "--frames", "80", "--seeds", "2", "--iv-every", "40",
                 "--max-clips", "4", "--json", str(out), "--report", str(tmp_path)]) == 0
    assert json.loads(out.read_text())["config"]["clips"] == 4
    assert (tmp_path / "results.md").read_text().startswith("# Evaluation")
