"""`humanx eval`: the batched sweep over the built-in test split with the shipped models."""

import json

import numpy as np

from eval.sweep import markdown_table, run_sweep
from humanx_jax.cli import main


def test_sweep_rows_and_report(tmp_path, capsys, monkeypatch):
    res = run_sweep(n_clips=120, frames=80, seeds=2, iv_every=40, max_clips=6, progress=False,
                    physics=False)
    gt, ours = res["rows"]["ground truth"], res["rows"]["ours (kinematic)"]
    assert res["config"]["clips"] == 6 and res["config"]["seeds"] == 2
    assert abs(gt["fid"]["mean"]) < 1e-3 and gt["fid_cd"]["mean"] < 1e-3  # GT against itself
    for key in ("fid", "mm_dist", "penetration_mm", "floating_mm", "skating_mm", "iv_cm3",
                "fid_cd", "div_cd", "window_latency_ms_batch1"):
        assert np.isfinite(ours[key]["mean"]) and ours[key]["ci95"] >= 0, key
    assert ours["fid"]["mean"] > 0
    table = markdown_table(res)
    assert "ground truth" in table and "Physics: Skate. (mm)" in table
    # the prompts are in the text cache now: the planner and the evaluator read them from there,
    # so a machine without the encoder package (the GPU image) runs the sweep
    from humanx_jax.text import TextEncoder

    def no_encoder(*a, **k):
        raise AssertionError("the sweep loaded the text encoder although the cache has "
                             "every prompt")

    monkeypatch.setattr(TextEncoder, "load", no_encoder)
    out = tmp_path / "r.json"
    assert main(["eval", "--n-clips", "120", "--frames", "80", "--seeds", "2", "--iv-every", "40",
                 "--max-clips", "4", "--no-physics", "--json", str(out),
                 "--report", str(tmp_path)]) == 0
    assert json.loads(out.read_text())["config"]["clips"] == 4
    assert (tmp_path / "results.md").read_text().startswith("# Evaluation")


def test_physics_sweep_adds_a_simulated_row(tmp_path, capsys):
    """``humanx eval --physics``: the same split also through the tracker and MJX (a tiny
    planner and a zero-policy tracker, real Orbax checkpoints), one more row with every metric;
    --physics without a tracker fails before any work."""
    from physics_utils import random_tracker, save_planner, tiny_planner

    planner, params, stats = tiny_planner(4, 8)
    pdir = tmp_path / "planner"
    save_planner(pdir, planner, params, stats)
    missing = tmp_path / "no_tracker"
    assert main(["eval", "--checkpoint", str(pdir), "--physics", "--tracker", str(missing)]) != 0
    assert "no such checkpoint" in capsys.readouterr().err
    assert main(["eval", "--checkpoint", str(pdir), "--seeds", "1"]) == 2
    assert "at least 2 seeds" in capsys.readouterr().err
    tdir = random_tracker(tmp_path / "tracker", zero_policy=True)
    partial = []   # what a sweep stopped by a time limit keeps: every finished row, in order
    res = run_sweep(pdir, n_clips=120, frames=24, seeds=2, iv_every=8, max_clips=2,
                    progress=False, physics=True, tracker=tdir, replan_every=8,
                    on_row=lambda r: partial.append(json.loads(json.dumps(r))))
    assert [list(p["rows"]) for p in partial] == [
        ["ground truth"], ["ground truth", "ours (kinematic)"],
        ["ground truth", "ours (kinematic)", "ours (physics)"]]
    assert not any(p["complete"] for p in partial) and res["complete"]
    assert partial[1]["rows"]["ours (kinematic)"] == json.loads(
        json.dumps(res["rows"]["ours (kinematic)"]))
    phys, kin = res["rows"]["ours (physics)"], res["rows"]["ours (kinematic)"]
    assert res["config"]["physics"] and set(res["config"]["row_seconds"]) == {"kinematic",
                                                                               "physics"}
    for key in ("fid", "penetration_mm", "floating_mm", "skating_mm", "iv_cm3", "fid_cd"):
        assert np.isfinite(phys[key]["mean"]), key
    assert phys["resets"]["mean"] >= 0 and "resets" not in kin
    # the simulated bodies are not the kinematic plan: the rows differ
    assert phys["fid"]["mean"] != kin["fid"]["mean"]
