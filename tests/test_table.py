"""`humanx eval table`: table configs, row configs (ablations reach the models), the text cache,
the markdown layout, and the tiny table end to end with --resume and the report."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from eval.table import (arch_key, cached_texts, fmt, load_table, markdown_table, model_key,
                        row_config, slug, split_iterations)

REPO = Path(__file__).resolve().parents[1]
TABLE = REPO / "configs" / "eval" / "table.yaml"
TINY = REPO / "configs" / "eval" / "tiny.yaml"


def test_small_helpers_known_answers():
    assert split_iterations(1000, (4000, 3000, 3000)) == [400, 300, 300]
    assert (split_iterations(7, (1, 1, 1)) == [2, 3, 2]
            and sum(split_iterations(1001, (1, 2, 3))) == 1001)
    assert split_iterations(6, (1, 0, 0)) == [6, 0, 0]
    with pytest.raises(ValueError):
        split_iterations(10, (1, 1))
    assert slug("w/o L_inter") == "w-o-l_inter" and slug("h=10, k=30") == "h-10-k-30"
    assert fmt(0.0) == "0" and fmt(0.36512) == "0.3651" and fmt(3180.4) == "3180" and \
        fmt(12.346) == "12.35" and fmt(2e-7) == "2.00e-07"


def test_table_config_rows_and_shared_models():
    spec = load_table(TABLE)
    cfg = {r.name: row_config(spec, r) for r in spec.rows}
    required = {"CAMDM-style", "InterFormer-style", "ours", "w/o L_inter", "w/o L_foot",
                "w/o L_prefix", "diffusion steps 2", "non-canonical", "unconstrained"}
    assert required <= {r.name for r in spec.rows if not r.optional}
    assert cfg["ours"].planner_train.phase_steps == (400, 300, 300)
    assert cfg["ours"].planner_train.batch == 64 and cfg["ours"].diffusion.steps == 8
    assert cfg["w/o L_inter"].loss.inter == 0.0 and cfg["w/o L_inter"].loss.foot == 0.2
    assert cfg["w/o L_foot"].loss.foot == 0.0 and cfg["w/o L_prefix"].loss.prefix == 0.0
    assert cfg["diffusion steps 2"].diffusion.steps == 2
    assert cfg["non-canonical"].representation.canonical is False
    assert cfg["h=10, k=30"].representation.history == 10
    assert cfg["CAMDM-style"].baseline.kind == "camdm"
    assert cfg["InterFormer-style"].baseline.kind == "interformer"
    # one training for ours / unconstrained / the physics rows; every ablation its own
    keys = {n: model_key(c) for n, c in cfg.items()}
    assert keys["ours"] == keys["unconstrained"] == keys["ours + physics"]
    assert keys["CAMDM-style"] == keys["CAMDM-style unconstrained"]
    distinct = ["ours", "w/o L_inter", "w/o L_foot", "w/o L_prefix", "diffusion steps 2",
                "non-canonical", "CAMDM-style", "InterFormer-style", "h=20, k=20"]
    assert len({keys[n] for n in distinct}) == len(distinct)
    # loss weights do not change the sampler: one compiled window for both
    assert (arch_key(cfg["ours"]) == arch_key(cfg["w/o L_inter"])
            != arch_key(cfg["diffusion steps 2"]))
    # the budget knob scales every row
    big = load_table(TABLE, iterations=1500)
    assert sum(row_config(big, big.rows[2]).planner_train.phase_steps) == 1500
    assert sum(row_config(big, big.rows[0]).planner_train.phase_steps) == 1500


@pytest.mark.parametrize("body, match", [
    ("rows: [{name: a, bogus: 1}]", "unknown key"),
    ("rows: [{name: a, model: camdm, physics: true}]", "physics rows need model: planner"),
    ("rows: [{name: a}, {name: a}]", "unique"),
    ("rows: [{name: a, model: nope}]", "not one of"),
    ("iterations: 5", "non-empty 'rows'"),
])
def test_bad_table_configs_are_one_clear_error(tmp_path, body, match):
    p = tmp_path / "bad.yaml"
    p.write_text(body)
    with pytest.raises(ValueError, match=match):
        load_table(p)
    with pytest.raises(FileNotFoundError):
        load_table(tmp_path / "missing.yaml")


def test_non_canonical_row_reaches_the_planner():
    """The non-canonical ablation's config: world-frame features (identity transform) that
    still recover exactly, and the flag survives the checkpoint's config dict."""
    from humanx_jax import representation as rep
    from humanx_jax.config import from_dict, to_dict
    from humanx_jax.planner.model import Planner
    from planner_utils import pair_batch

    spec = load_table(TABLE)
    rows = {r.name: r for r in spec.rows}
    nc, ours = row_config(spec, rows["non-canonical"]), row_config(spec, rows["ours"])
    r, a = pair_batch(2, 12, seed=5)
    r = r + np.array([2.0, -1.0, 0.0], np.float32)   # away from the origin
    z, tr = Planner(nc).featurise(r, a)
    np.testing.assert_array_equal(np.asarray(tr.origin_xy), 0.0)
    np.testing.assert_array_equal(np.asarray(tr.yaw), 0.0)
    z_can, _ = Planner(ours).featurise(r, a)
    # world frame: the actor's root feature is the actor's pelvis relative to the world origin
    np.testing.assert_allclose(np.asarray(z)[..., rep.LAYOUT.actor_root], a[:, :, 0], atol=1e-5)
    assert np.abs(np.asarray(z) - np.asarray(z_can)).max() > 0.5
    rr, aa, _ = rep.recover(z, tr, cfg=nc.representation)
    np.testing.assert_allclose(np.asarray(rr), r, atol=1e-4)
    np.testing.assert_allclose(np.asarray(aa), a, atol=1e-4)
    assert from_dict(to_dict(nc)).representation.canonical is False


def test_cached_texts_keeps_the_union(tmp_path):
    from humanx_jax.text import TextEncoder

    cache = tmp_path / "text_minilm.npz"
    emb = np.random.default_rng(0).normal(size=(2, 384)).astype(np.float32)
    np.savez(cache, texts=np.array(["a wave", "a bow"]), embeddings=emb,
             encoder=np.array("minilm"), max_length=np.int64(64))
    t = cached_texts(["a wave"], "minilm", 64, cache)      # all cached: no encoder needed
    np.testing.assert_array_equal(t.embed("a wave"), emb[0])
    assert not t.embed("").any() and t.embed("").shape == (384,)
    with pytest.raises(ValueError, match="no cached embedding"):
        t.encode(["something else"])
    new = "two people shake hands"
    t2 = cached_texts(["a wave", new], "minilm", 64, cache)  # encodes the new prompt
    np.testing.assert_allclose(t2.embed(new), TextEncoder.load("minilm").embed(new), atol=1e-5)
    with np.load(cache) as f:
        assert sorted(map(str, f["texts"])) == sorted(["a bow", "a wave", new])


def test_sweep_texts_come_from_the_cache(tmp_path):
    """humanx eval's test prompts through the planner config's text cache: an encoder that does
    not exist here is never loaded when the cache holds every prompt (the GPU image's case)."""
    import dataclasses
    import types

    from eval.sweep import prompt_embeddings
    from humanx_jax.config import Config

    c = Config()
    c = dataclasses.replace(c, data=dataclasses.replace(c.data, cache_dir=str(tmp_path)),
                            text=dataclasses.replace(c.text, encoder="/no/such/encoder"))
    emb = np.random.default_rng(1).normal(size=(2, c.denoiser.text_dim)).astype(np.float32)
    np.savez(tmp_path / "text_encoder.npz", texts=np.array(["a wave", "a bow"]), embeddings=emb,
             encoder=np.array("/no/such/encoder"), max_length=np.int64(c.text.max_length))
    planner = types.SimpleNamespace(cfg=c)          # prompt_embeddings reads only .cfg
    out = prompt_embeddings(planner, ["a bow", "", "a wave"])
    np.testing.assert_array_equal(out, np.stack([emb[1], np.zeros_like(emb[0]), emb[0]]))
    assert prompt_embeddings(planner, ["", ""]).shape == (2, c.denoiser.text_dim)
    with pytest.raises(Exception, match="no/such/encoder"):   # a prompt the cache lacks
        prompt_embeddings(planner, ["a jump"])


def _row(**means):
    return {k: {"mean": v, "ci95": c} for k, (v, c) in means.items()}


def test_markdown_layout_bold_and_comparison():
    from eval.report import compare

    result = {
        "rows": {"ground truth": _row(fid=(0.0, 0.0), diversity=(5.0, 0.0), skating_mm=(0.4, 0.0)),
                 "base": _row(fid=(2.0, 0.1), diversity=(3.0, 0.1), skating_mm=(2.0, 0.5)),
                 "ours": _row(fid=(1.0, 0.1), diversity=(4.5, 0.1), skating_mm=(2.2, 0.5)),
                 "ours + physics": None},
        "info": {"base": {"group": "Baselines"}, "ours": {"group": "Ours"},
                 "ours + physics": {"group": "Ours", "note": "needs a tracker"}},
        "config": {"clips": 3, "frames": 80, "seeds": 2, "device": "cpu"}}
    md = markdown_table(result)
    lines = md.splitlines()
    assert lines[0].startswith("| Class | Setting | Reaction: FID ↓ | Reaction: R-prec. top-3 ↑")
    assert "Physics: Skate. (mm) ↓" in lines[0] and "Latency: ms / window" in lines[0]
    ours = next(x for x in lines if x.startswith("| Ours | ours |"))
    assert "**1.000 ± 0.1000**" in ours and "**4.500 ± 0.1000**" in ours   # best FID, Div -> GT
    base = next(x for x in lines if "| base |" in x)
    assert "**2.000 ± 0.5000**" in base                                     # best skating
    assert "- ours + physics: skipped — needs a tracker" in md
    c = compare(result, "ours", "base")
    assert c == {"better": ["FID", "Div."], "worse": [], "tie": ["Skate. (mm)"]}


def _events(out: Path):
    return [json.loads(x) for x in (out / "log.jsonl").read_text().splitlines()]


EXPECTED = ("fid", "mm_dist", "r_precision_top1", "r_precision_top2", "r_precision_top3",
            "penetration_mm", "floating_mm", "skating_mm", "iv_cm3", "fid_cd", "div_cd",
            "window_latency_ms_batch1", "window_latency_ms_batch32")


@pytest.mark.slow
def test_tiny_table_end_to_end_resume_and_report(tmp_path):
    out, cache = tmp_path / "table", tmp_path / "cache"
    # Quicker XLA compiles on the CPU (the tiny table is compile-bound; tests/conftest.py).
    env = dict(os.environ, XLA_FLAGS=os.environ["HUMANX_TEST_XLA_FLAGS_OPT0"], PYTHONPATH=str(REPO))
    cmd = [sys.executable, "-m", "humanx_jax.cli", "eval", "table", "--config", str(TINY),
           "--out", str(out), "--quiet", "--set", f"data.cache_dir={cache}"]
    # Out of time at once: the ground truth is evaluated, every row is left pending.
    first = subprocess.run(cmd + ["--max-seconds", "0.001"], cwd=REPO, env=env,
                           capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr[-3000:]
    assert "incomplete (--max-seconds): 4 row(s) pending" in first.stdout
    part = json.loads((out / "table.json").read_text())
    assert part["complete"] is False and part["info"]["ours"]["status"] == "pending"
    assert not (out / "models").exists()
    # ... and --resume does the rest.
    run = subprocess.run(cmd + ["--resume"], cwd=REPO, env=env, capture_output=True, text=True,
                         timeout=1200)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "| Baselines | CAMDM-style |" in run.stdout and "rows in" in run.stdout

    res = json.loads((out / "table.json").read_text())
    assert res["complete"] is True
    assert [e["event"] for e in _events(out)].count("evaluated") == 1 + 4  # ground truth once
    names = ["ground truth", "CAMDM-style", "InterFormer-style", "ours", "ours + physics",
             "unconstrained"]
    assert list(res["rows"]) == names
    assert res["rows"]["ours + physics"] is None
    assert res["info"]["ours + physics"]["status"] == "skipped"
    assert "tracker checkpoint" in res["info"]["ours + physics"]["note"]
    for name in ["CAMDM-style", "InterFormer-style", "ours", "unconstrained"]:
        row = res["rows"][name]
        for key in EXPECTED:
            assert np.isfinite(row[key]["mean"]) and row[key]["ci95"] >= 0, (name, key)
        assert len(res["info"][name]["per_seed"]) == 2
        with np.load(out / res["info"][name]["samples"]) as f:
            assert f["reactor"].shape == (1, 80, 22, 3) and np.isfinite(f["reactor"]).all()
    gt = res["rows"]["ground truth"]
    assert abs(gt["fid"]["mean"]) < 1e-3 and gt["fid_cd"]["mean"] < 1e-3
    info = res["info"]
    assert info["ours"]["model_dir"] == info["unconstrained"]["model_dir"]
    assert len({info[n]["model_dir"] for n in names[1:4]}) == 3
    for n in names[1:4]:
        assert json.loads((out / info[n]["model_dir"] / "done.json").read_text())["finished"]
    trained = [e["row"] for e in _events(out) if e["event"] == "train"]
    assert trained == ["CAMDM-style", "InterFormer-style", "ours"]
    for png in ("metrics.png", "training_curves.png"):
        assert (out / "plots" / png).stat().st_size > 10_000
    table_md = (out / "table.md").read_text()

    # Without --resume an existing run is refused with one line.
    again = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 2 and "pass --resume" in again.stderr
    assert "Traceback" not in again.stderr

    # --resume: nothing is trained or evaluated again, the table is the same.
    ckpts = {n: (out / info[n]["model_dir"] / "checkpoints").stat().st_mtime_ns
             for n in names[1:4]}
    n_events = len(_events(out))
    resumed = subprocess.run(cmd + ["--resume"], cwd=REPO, env=env, capture_output=True,
                             text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    new = [e["event"] for e in _events(out)[n_events:]]
    assert new[0] == "start" and new[-1] == "finished"
    assert "train" not in new and "evaluated" not in new and new.count("skip-train") == 4
    assert {n: (out / info[n]["model_dir"] / "checkpoints").stat().st_mtime_ns
            for n in names[1:4]} == ckpts
    assert (out / "table.md").read_text() == table_md
    final = json.loads((out / "table.json").read_text())
    assert final["rows"] == res["rows"]
    # every invocation is recorded (0.001-s first run, the run, the resume): wall time summed
    assert len(final["runs"]) == 3 and all("--resume" in r["command"] for r in final["runs"][1:])
    assert abs(final["seconds"] - sum(r["seconds"] for r in final["runs"])) < 1e-6
    assert final["seconds"] >= res["seconds"]

    # The report: markdown with card, commands, times, the table; plots; one side-by-side video.
    import imageio.v3 as iio

    from eval.report import write_report

    md = write_report(out, tmp_path / "report").read_text()
    for part in ("## Card", "## Commands", "## Time", "## Table", "## ours against the baselines",
                 "- vs CAMDM-style: better on", "skipped — needs a tracker", "example_0.mp4"):
        assert part in md, part
    assert table_md.strip() in md
    frames = iio.imread(tmp_path / "report" / "videos" / "example_0.mp4")
    # 80 frames drawn every 2nd; ground truth, CAMDM-style, InterFormer-style, ours: 4 x 320 px
    assert frames.shape == (40, 320, 4 * 320, 3)
    assert (tmp_path / "report" / "metrics.png").exists()


@pytest.mark.slow
def test_physics_row_through_the_interaction_rollout(tmp_path):
    """A physics row runs the planner through humanx_jax.interaction's batched rollout with a
    real (random, zero-policy) tracker checkpoint and is scored by the same sweep; without a
    tracker it is skipped with the reason."""
    from eval import sweep
    from eval.evaluator import Evaluator
    from eval.table import RowSpec, physics_react_fn, physics_unavailable
    from humanx_jax.checkpoint import ASSETS
    from physics_utils import random_tracker, standing_pair, tiny_planner

    missing = RowSpec(name="p", physics=True, tracker=str(tmp_path / "none"))
    assert "needs a tracker checkpoint" in physics_unavailable(missing)
    row = RowSpec(name="p", physics=True, tracker=str(random_tracker(tmp_path / "tracker",
                                                                      zero_policy=True)),
                  replan_every=8)
    assert physics_unavailable(row) is None
    planner, params, stats = tiny_planner(4, 8)   # plans "keep standing" (see physics_utils)
    r, a, _ = standing_pair(24)
    shift = np.array([0.0, 0.4, 0.0], np.float32)
    test = {"actor": np.stack([a, a + shift]), "reactor": np.stack([r, r + shift]),
            "texts": ["", ""]}
    text, has = np.zeros((2, 384), np.float32), np.zeros(2, np.float32)
    react = physics_react_fn(row, planner, params, stats, test["actor"], text, has)
    reactor, sec, extra = react(0)
    assert reactor.shape == (2, 24, 22, 3) and np.isfinite(reactor).all() and sec > 0
    assert extra["resets"] == 0.0   # a standing zero-policy humanoid does not fall in 24 frames
    # the zero policy's PD controllers hold the standing reference: the pelvis stays up
    assert (reactor[:, :, 0, 2] > 0.8).all()
    res = sweep.sweep_model(planner, params, stats, test, text, has, Evaluator.load(
        ASSETS / "evaluator"), 2, 8, sweep.cross_distance_reference(test["reactor"], test["actor"]),
        react_fn=react, progress=False, keep=1)
    for key in ("fid", "penetration_mm", "skating_mm", "iv_cm3", "fid_cd", "div_cd"):
        assert np.isfinite(res["metrics"][key]["mean"]), key
    assert res["samples"].shape == (1, 24, 22, 3)
