"""The distilled one-step planner sampler (issue 27): window shape and determinism, the config
presets, one network call per window in the online planner, distillation on a tiny real run
(loss falls, resume, a loadable planner checkpoint) and the bench on the tiny preset."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from humanx_jax import checkpoint as ckpt
from humanx_jax import representation as rep
from humanx_jax.config import from_dict, load_config, to_dict
from humanx_jax.motion import Interaction, Motion, save_npz
from humanx_jax.planner import distill
from humanx_jax.planner.model import Planner
from planner_utils import fk_motion, pair_batch

ONESTEP = ["diffusion.sampler=distilled", "diffusion.student_steps=1"]
TEXTS = ("two people shake hands", "one person waves and the other waves back")


def _params(planner, seed=0):
    """Initial parameters with every (zero-initialised) kernel perturbed, so outputs vary."""
    p = planner.init(jax.random.PRNGKey(seed))
    return jax.tree_util.tree_map(
        lambda x: x + 0.05 * jax.random.normal(jax.random.PRNGKey(seed + 1), x.shape), p)


def _stats():
    """Identity statistics (the features of these motions are of order one anyway)."""
    return {"mean": jnp.zeros(rep.FEATURE_DIM), "std": jnp.ones(rep.FEATURE_DIM)}


def test_distilled_window_shape_and_determinism():
    planner = Planner(load_config("tiny", ONESTEP))
    params, stats = _params(planner), _stats()
    r, a = pair_batch(2, planner.h, seed=1)
    text, has = jnp.ones((2, 384)), jnp.array([1.0, 0.0])
    out = jax.eval_shape(planner.sample_window, params, stats, r, a, text, has,
                         jax.random.PRNGKey(0))
    assert out["reactor"].shape == (2, planner.k, 22, 3)
    assert out["actor"].shape == (2, planner.k, 22, 3)
    assert out["reactor_rot"].shape == (2, planner.k, 22, 4)
    assert out["z"].shape == (2, planner.h + planner.k, rep.FEATURE_DIM)
    # The sampled (normalised) window: one key, one window; another key, another window.
    hist = jax.random.normal(jax.random.PRNGKey(5), (2, planner.h, rep.FEATURE_DIM))
    fn = jax.jit(planner.sample_normalised)
    z = fn(params, hist, text, has, jax.random.PRNGKey(0))
    assert z.shape == (2, planner.k, rep.FEATURE_DIM) and bool(jnp.all(jnp.isfinite(z)))
    np.testing.assert_array_equal(np.asarray(z),
                                  np.asarray(fn(params, hist, text, has, jax.random.PRNGKey(0))))
    assert float(jnp.abs(z - fn(params, hist, text, has, jax.random.PRNGKey(1))).max()) > 1e-4
    # The guidance is folded in: repeating the distilled w is fine, another w is refused.

    def shape_with(w):  # traced only: the check happens while tracing
        return jax.eval_shape(lambda p: planner.sample_normalised(
            p, hist, text, has, jax.random.PRNGKey(0), w), params)

    assert shape_with(5.0).shape == (2, planner.k, rep.FEATURE_DIM)
    with pytest.raises(ValueError, match="folded"):
        shape_with(2.0)


def test_ddim_pieces_on_an_oracle():
    """With a denoiser that always answers x0, every DDIM chain ends at x0 exactly, and the
    two-step target of such a teacher is x0 too (one student step then lands where two did)."""
    from humanx_jax.planner.diffusion import make_schedule

    sched = make_schedule(8)
    x0 = jax.random.normal(jax.random.PRNGKey(3), (2, 5, 7))

    def oracle(params, z_t, hist, t, text, mask):
        return x0

    for n in (1, 2, 4, 8):
        out = distill.sample_ddim(oracle, None, sched, jnp.zeros((2, 4, 7)), jnp.zeros((2, 3)),
                                  jnp.ones(2), jax.random.PRNGKey(0), 5, n)
        np.testing.assert_allclose(out, x0, atol=1e-4)
    z_t = jax.random.normal(jax.random.PRNGKey(4), x0.shape)
    for t, stride in ((7, 2), (3, 4), (7, 8)):
        tgt = distill.two_step_target(oracle, None, sched, z_t, None, jnp.full((2,), t), stride,
                                      None, jnp.ones(2), None)
        np.testing.assert_allclose(tgt, x0, atol=1e-3)
    assert distill.distill_stages(8, 1) == (4, 2, 1) and distill.distill_stages(8, 2) == (4, 2)
    for bad in (8, 3, 0):
        with pytest.raises(ValueError):
            distill.distill_stages(8, bad)


def test_presets_and_config_dict():
    one, paper = load_config("default-onestep"), load_config("paper-onestep")
    assert (one.diffusion.sampler, one.diffusion.student_steps) == ("distilled", 1)
    assert one.denoiser == load_config("default").denoiser
    assert paper.denoiser == load_config("paper").denoiser
    assert paper.diffusion.sampler == "distilled"
    assert Planner(one).network_calls == 1 and Planner(one).sampler_name == "distilled-1"
    assert Planner(load_config("default")).network_calls == 8
    # The new fields stay out of the dict of configs that leave them at their defaults, so
    # checkpoint metadata and eval/table.py's model keys of such configs are as before.
    d = to_dict(load_config("default"))
    assert "sampler" not in d["diffusion"] and "student_steps" not in d["diffusion"]
    assert "distill" not in d
    assert to_dict(one)["diffusion"]["sampler"] == "distilled"
    assert from_dict(to_dict(one)) == one and from_dict(d) == load_config("default")
    with pytest.raises(ValueError, match="sampler"):
        load_config("tiny", ["diffusion.sampler=ddim"])
    with pytest.raises(ValueError, match="divide"):
        load_config("tiny", ["diffusion.student_steps=3"])


def _count_calls(monkeypatch):
    """Patch Planner.apply to record the batch of every network evaluation that runs."""
    calls = []
    orig = Planner.apply

    def counted(self, params, z_t, history, t, text, text_mask):
        b = z_t.shape[0]
        jax.debug.callback(lambda: calls.append(b))
        return orig(self, params, z_t, history, t, text, text_mask)

    monkeypatch.setattr(Planner, "apply", counted)
    return calls


@pytest.mark.parametrize("overrides,expected", [(ONESTEP, [1]), (
    ["diffusion.sampler=distilled", "diffusion.student_steps=2"], [1, 1]), ([], [2] * 8)])
def test_online_planner_network_calls_per_window(monkeypatch, overrides, expected):
    """The online planner of a one-step config makes one call of batch 1 per window (two for
    two steps); the default config's guided chain makes 8 calls of batch 2 (both branches)."""
    from humanx_jax.planner.online import OnlinePlanner

    calls = _count_calls(monkeypatch)
    planner = Planner(load_config("tiny", overrides))
    online = OnlinePlanner(planner, _params(planner), _stats(), lambda p: np.ones(384, np.float32))
    actor = fk_motion(planner.h + 2 * planner.k, 7, offset=(1.9, 0.0))
    out = online.react(actor, prompts="two people shake hands")
    jax.effects_barrier()
    assert len(out["plan_starts"]) == 2 and out["reactor"].shape == actor.shape
    assert np.isfinite(out["reactor"]).all()
    assert calls == expected * 2


# ----------------------------------------------------------------------------- a tiny real run


@pytest.fixture(scope="module")
def teacher(tmp_path_factory):
    """A tiny planner checkpoint (perturbed initial weights: the student must match whatever
    the teacher computes), a `humanx data synth` style data folder and a text cache."""
    from train.planner import _meta

    root = tmp_path_factory.mktemp("onestep")
    items = []
    for i in range(6):
        T = 150 + 10 * i
        text = TEXTS[i % 2]
        name = f"clip{i:03d}"
        inter = Interaction(Motion(fk_motion(T, 50 + i, offset=(1.0, 0.3), yaw0=np.pi)),
                            Motion(fk_motion(T, i)), text=(text,), name=name)
        save_npz(root / "data" / "clips" / f"{name}.npz", inter)
        items.append({"name": name, "kind": "test", "split": "val" if i == 5 else "train",
                      "frames": T, "texts": [text]})
    (root / "data" / "index.json").write_text(json.dumps({"clips": items}))
    cache = root / "cache"
    cache.mkdir()
    with open(cache / "text_minilm.npz", "wb") as f:   # the encoder is not needed
        np.savez(f, texts=np.array(sorted(TEXTS), dtype=np.str_),
                 embeddings=np.random.default_rng(0).normal(size=(2, 384)).astype(np.float32),
                 encoder=np.array("minilm"), max_length=np.int64(64))
    cfg = load_config("tiny", [f"data.cache_dir={cache}"])
    planner = Planner(cfg)
    params = _params(planner)
    ckpt.save(root / "teacher", 0, {"params": params, "ema": params, "stats": _stats()},
              _meta(cfg, "minilm", 384))
    return root


def test_distillation_loss_falls_resumes_and_loads(teacher, capsys):
    from humanx_jax.cli import main
    from train.planner import load_planner

    out = teacher / "run"
    args = ["train", "distill", "--teacher", str(teacher / "teacher"), "--out", str(out),
            "--config", "tiny", "--data", str(teacher / "data"), "--steps", "36",
            "--set", f"data.cache_dir={teacher / 'cache'}", "--set", "distill.batch=8",
            "--set", "distill.lr=3e-3", "--set", "distill.warmup=1", "--set", "distill.ema=0",
            "--set", "distill.log_every=1", "--set", "distill.val_every=100",
            "--set", "distill.ckpt_every=100"]
    assert main(args + ["--max-seconds", "0"]) == 0     # stops after one iteration
    assert ckpt.latest_step(out / "checkpoints") == 1
    assert main(args) == 2                              # a second run needs --resume
    assert "--resume" in capsys.readouterr().err
    assert main(args + ["--resume"]) == 0
    assert ckpt.latest_step(out / "checkpoints") == 36
    rows = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    train = [r for r in rows if r["split"] == "train"]
    assert [r["step"] for r in train] == list(range(1, 37))   # resumed where it stopped
    assert [r["student_steps"] for r in train[::12]] == [4, 2, 1]
    # The distillation loss on the fixed validation batch, from where a stage started (the
    # student = its teacher) to where it ended: it falls in the guided first stage (the student
    # learns to fold the guidance in) and in the one-step stage. The middle stage starts close
    # to its teacher (0.0099 here) and 12 steps at lr 3e-3 leave it about there (0.0110), so
    # only a blow-up fails it.
    val = {(r["stage"], r["when"]): r for r in rows if r["split"] == "val"}
    assert sorted(val) == [(s, w) for s in range(3) for w in ("end", "start")]
    ratio = [val[s, "end"]["loss"] / val[s, "start"]["loss"] for s in range(3)]
    assert ratio[0] < 0.6 and ratio[2] < 0.8 and ratio[1] < 1.5, (ratio, val)
    assert all(np.isfinite(r["gap"]) for r in val.values())
    # Stage 1 folds in the guidance: its training loss falls too.
    loss = [r["loss"] for r in train if r["stage"] == 0]
    assert np.mean(loss[-3:]) < 0.7 * np.mean(loss[:3]), loss
    # The run's checkpoint is a planner checkpoint of the one-step sampler.
    planner, params, stats, meta = load_planner(out / "checkpoints")
    assert planner.cfg.diffusion.sampler == "distilled" and planner.network_calls == 1
    assert meta["distill"]["stages"] == [4, 2, 1]
    r, a = pair_batch(1, planner.h, seed=2)
    win = planner.sample_window_jit(params, stats, r, a, jnp.ones((1, 384)), jnp.ones(1),
                                    jax.random.PRNGKey(0))
    assert bool(jnp.all(jnp.isfinite(win["reactor"])))


def test_bench_planner_tiny_onestep(tmp_path, capsys):
    from humanx_jax.cli import main

    preset = tmp_path / "tiny-onestep.yaml"
    preset.write_text("base: tiny\ndiffusion: {sampler: distilled, student_steps: 1}\n")
    assert main(["bench", "planner", "--config", f"tiny,{preset}", "--batch", "1",
                 "--repeats", "3", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r["sampler"], r["network_calls"], r["batch"]) for r in rows] == [
        ("ddpm-8", 8, 1), ("distilled-1", 1, 1)]
    assert all(r["median_ms"] > 0 and r["frames_per_s"] > 0 for r in rows)
    assert rows[1]["config"] == "tiny-onestep"
    # --variant: the same preset again with overrides (here the contact guidance), one run
    guided = "diffusion.contact_guidance=0.08,diffusion.contact_root=0"
    assert main(["bench", "planner", "--config", "tiny", "--batch", "1", "--repeats", "3",
                 "--variant", guided, "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["variant"] for r in rows] == ["", guided]
    assert all(r["median_ms"] > 0 for r in rows)
