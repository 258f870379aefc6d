"""End to end: planner training with real Orbax checkpoints, resume after a kill, errors, and
online sampling (Algorithm 1) from the trained checkpoint."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from humanx_jax import checkpoint as ckpt
from humanx_jax import skeleton as S
from humanx_jax.config import load_config
from humanx_jax.motion import Interaction, Motion, save_npz
from planner_utils import fk_motion

REPO = Path(__file__).resolve().parents[1]
TINY = ["planner_train.batch=2", "planner_train.log_every=1", "planner_train.val_every=3",
        "planner_train.ckpt_every=3", "planner_train.warmup=1"]


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    """A folder in the `humanx data synth` layout: clips/*.npz + index.json."""
    root = tmp_path_factory.mktemp("data")
    items = []
    for i in range(6):
        T = 150 + 10 * i
        r = fk_motion(T, i)
        a = fk_motion(T, 50 + i, offset=(1.0, 0.3), yaw0=np.pi)
        text = ("two people shake hands", "one person waves and the other waves back")[i % 2]
        name = f"clip{i:03d}"
        save_npz(root / "clips" / f"{name}.npz",
                 Interaction(Motion(a), Motion(r), text=(text,), name=name))
        items.append({"name": name, "kind": "test", "split": "val" if i == 5 else "train",
                      "frames": T, "texts": [text]})
    (root / "index.json").write_text(json.dumps({"clips": items}))
    return root


def _cfg(tmp_path, total, extra=()):
    return load_config("tiny", [*TINY, f"planner_train.phase_steps=[{total},0,0]",
                                f"data.cache_dir={tmp_path / 'cache'}", *extra])


def test_train_checkpoint_resume_and_errors(tmp_path, data_dir):
    from train.planner import load_planner, train_planner

    out = tmp_path / "run"
    s1 = train_planner(_cfg(tmp_path, 6), out, data_dir, progress=False)
    assert s1["step"] == 6 and s1["finished"]
    assert ckpt.latest_step(out / "checkpoints") == 6
    assert (out / "training_curves.png").stat().st_size > 1000
    rows = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    assert {r["split"] for r in rows} == {"train", "val"}
    assert all(np.isfinite(r["loss"]) for r in rows)
    # Text embeddings were cached, so a second run does not need the encoder.
    assert (tmp_path / "cache" / "text_minilm.npz").exists()

    with pytest.raises(FileExistsError):
        train_planner(_cfg(tmp_path, 9), out, data_dir, progress=False)
    s2 = train_planner(_cfg(tmp_path, 9), out, data_dir, resume=True, progress=False)
    assert s2["step"] == 9

    # A checkpoint of another model size is refused with a clear message.
    with pytest.raises(ckpt.CheckpointError, match="this model/config|another denoiser"):
        train_planner(_cfg(tmp_path, 12, ["denoiser.hidden=48"]), out, data_dir, resume=True,
                      progress=False)

    planner, params, stats, meta = load_planner(out / "checkpoints")
    assert meta["kind"] == "planner" and stats["mean"].shape == (443,)
    # The checkpoint records where its reactor waits: the training clips' median first-frame
    # pelvis distance (every clip here starts with the actor at (1.0, 0.3) from the reactor).
    assert meta["config"]["representation"]["warmup_distance"] == pytest.approx(1.044, abs=1e-3)
    assert S.warmup_distance(planner.cfg) == pytest.approx(np.hypot(1.0, 0.3), abs=1e-3)

    # Fine-tuning from an export: its (EMA) weights and stats, a fresh optimizer and step count.
    from train.planner import export_planner

    export_planner(out / "checkpoints", tmp_path / "export")
    s3 = train_planner(_cfg(tmp_path, 3), tmp_path / "tuned", data_dir, progress=False,
                       init_from=tmp_path / "export")
    assert s3["step"] == 3 and s3["finished"]
    _, p0, st0, _ = load_planner(tmp_path / "export")
    _, p3, st3, _ = load_planner(tmp_path / "tuned" / "checkpoints")
    np.testing.assert_array_equal(np.asarray(st3["mean"]), np.asarray(st0["mean"]))
    import jax

    moved = [float(np.abs(np.asarray(a, np.float32) - np.asarray(b, np.float32)).max())
             for a, b in zip(jax.tree_util.tree_leaves(p0), jax.tree_util.tree_leaves(p3))]
    assert 0.0 < max(moved) < 1.0, max(moved)     # started from the export, then trained
    with pytest.raises(ckpt.CheckpointError, match="another denoiser"):
        train_planner(_cfg(tmp_path, 3, ["denoiser.hidden=48"]), tmp_path / "tuned2", data_dir,
                      progress=False, init_from=tmp_path / "export")

    # A corrupt checkpoint folder gives CheckpointError, not a traceback from deep inside Orbax.
    bad = tmp_path / "bad"
    (bad / "3").mkdir(parents=True)
    with pytest.raises(ckpt.CheckpointError):
        load_planner(bad)


def test_killed_run_resumes_from_last_checkpoint(tmp_path, data_dir):
    from train.planner import train_planner

    out = tmp_path / "run"
    args = [sys.executable, "-m", "humanx_jax.cli", "train", "planner", "--config", "tiny",
            "--data", str(data_dir), "--out", str(out)]
    for s in [*TINY, "planner_train.phase_steps=[3000,0,0]", f"data.cache_dir={tmp_path / 'c'}"]:
        args += ["--set", s]
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    proc = subprocess.Popen(args, cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.time() + 400
        while time.time() < deadline:
            step = ckpt.latest_step(out / "checkpoints") if (out / "checkpoints").exists() else None
            if step is not None and step >= 6:
                break
            if proc.poll() is not None:
                pytest.fail(f"training exited early: {proc.stderr.read().decode()[-2000:]}")
            time.sleep(0.5)
        else:
            pytest.fail("no checkpoint appeared in time")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the hardest kill: no handler runs
        proc.wait()
    last = ckpt.latest_step(out / "checkpoints")
    assert last is not None and last >= 6
    s = train_planner(_cfg(tmp_path, last + 3, [f"data.cache_dir={tmp_path / 'c'}"]), out,
                      data_dir, resume=True, progress=False)
    assert s["step"] == last + 3


def test_online_planner_react(tmp_path, data_dir):
    from humanx_jax.planner.online import OnlinePlanner
    from humanx_jax.text import TextEncoder
    from train.planner import load_planner, train_planner

    import jax

    out = tmp_path / "run"
    train_planner(_cfg(tmp_path, 3), out, data_dir, progress=False)
    planner, params, stats, _ = load_planner(out / "checkpoints")
    # Three iterations leave the zero-initialised output layer nearly zero; perturb the weights
    # so the sample depends on the noise, as a trained model's does.
    params = jax.tree_util.tree_map(
        lambda x: x + 0.05 * jax.random.normal(jax.random.PRNGKey(0), x.shape), params)
    enc = TextEncoder.load("minilm")
    actor = fk_motion(130, 7, offset=(1.0, 0.0), yaw0=np.pi)
    online = OnlinePlanner(planner, params, stats, enc.embed, seed=3)
    res = online.react(actor, "two people shake hands")
    assert res["reactor"].shape == (130, 22, 3) and np.isfinite(res["reactor"]).all()
    assert res["plan_starts"] == [20, 60, 100]
    # Warm-up: the reactor stands facing the actor, at the checkpoint's distance (1.044 m, not
    # the built-in data's 1.9), until h frames have arrived.
    assert np.allclose(res["reactor"][0], res["reactor"][19])
    gap = np.linalg.norm(res["reactor"][0, 0, :2] - actor[0, 0, :2])
    assert gap == pytest.approx(np.hypot(1.0, 0.3), abs=1e-3)
    again = OnlinePlanner(planner, params, stats, enc.embed, seed=3).react(
        actor, "two people shake hands")
    np.testing.assert_array_equal(res["reactor"], again["reactor"])  # deterministic per seed
    other = OnlinePlanner(planner, params, stats, enc.embed, seed=4).react(
        actor, "two people shake hands")
    assert np.abs(other["reactor"][20:] - res["reactor"][20:]).max() > 1e-4
    # The prompt may change at any window, and no prompt at all works too.
    changing = online.react(actor, lambda i: ["wave", None, "hug"][i])
    assert np.isfinite(changing["reactor"]).all()
    with pytest.raises(ValueError, match="NaN"):
        online.react(np.full((40, 22, 3), np.nan, np.float32))
