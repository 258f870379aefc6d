"""Data-parallel planner training (jax.sharding) on 4 virtual CPU devices.

XLA's device count is fixed when JAX starts, so the scenario runs in a subprocess with
``XLA_FLAGS=--xla_force_host_platform_device_count=4`` (this file run as a script); it writes a
JSON of what it saw and the test asserts on it. Real training runs with real Orbax checkpoints:

* the same tiny run on 4 devices and on 1 device gives the same losses and parameters (data
  parallelism must not change the maths; random numbers are sharding-invariant in JAX);
* the batch is really split over the 4 devices and the parameters replicated on them;
* a checkpoint written on 4 devices resumes on 1 (and one from 1 on 4) and continues exactly;
* a global batch not divisible by the device count, or more devices than exist, is a ValueError.

The scenario uses only the rollout phase (``phase_steps=[0,0,6]``), which exercises the whole
step (loss, update, full-sampling rollout) with one compiled variant per device count, a
persistent compilation cache so the resumed runs do not compile again, and a lower XLA CPU
optimisation level (faster compiles). About 60 s of CPU time (60-110 s wall on the shared
2-core machine).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
N_DEV = 4


def _write_data(root: Path):
    """Five small clips in the `humanx data synth` layout (clips/*.npz + index.json)."""
    sys.path.insert(0, str(REPO / "tests"))
    from planner_utils import fk_motion

    from humanx_jax.motion import Interaction, Motion, save_npz

    items = []
    for i in range(5):
        T = 150 + 10 * i
        r = fk_motion(T, i)
        a = fk_motion(T, 50 + i, offset=(1.0, 0.3), yaw0=np.pi)
        text = ("two people shake hands", "one person waves and the other waves back")[i % 2]
        name = f"clip{i:03d}"
        save_npz(root / "clips" / f"{name}.npz",
                 Interaction(Motion(a), Motion(r), text=(text,), name=name))
        items.append({"name": name, "kind": "test", "split": "val" if i == 4 else "train",
                      "frames": T, "texts": [text]})
    (root / "index.json").write_text(json.dumps({"clips": items}))


def _scenario(work: Path) -> dict:
    import jax

    jax.config.update("jax_compilation_cache_dir", str(work / "xla_cache"))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)

    from humanx_jax import checkpoint as ckpt
    from humanx_jax.config import load_config
    from train.planner import make_mesh, mesh_shardings, shard_batch, train_planner

    data = work / "data"
    _write_data(data)
    res = {"local_devices": len(jax.local_devices())}

    def cfg(devices, batch=4):
        return load_config("tiny", [
            f"planner_train.devices={devices}", f"planner_train.batch={batch}",
            "planner_train.phase_steps=[0,0,6]", "planner_train.log_every=1",
            "planner_train.val_every=6", "planner_train.ckpt_every=3", "planner_train.warmup=1",
            f"data.cache_dir={work / 'cache'}"])

    def run(name, devices, resume=False):
        s = train_planner(cfg(devices), work / name, data, resume=resume, progress=False)
        rows = [json.loads(x) for x in (work / name / "metrics.jsonl").read_text().splitlines()]
        state, _, step = ckpt.restore(work / name / "checkpoints")
        leaves = [np.asarray(x, np.float64).ravel() for x in
                  jax.tree_util.tree_leaves((state["params"], state["ema"]))]
        return {"step": int(step), "throughput": s["throughput"],
                "train": {str(r["step"]): r["loss"] for r in rows if r["split"] == "train"},
                "val": {str(r["step"]): r["loss"] for r in rows if r["split"] == "val"},
                "params": np.concatenate(leaves)}

    def drop_last(src, dst):
        """Copy a run's checkpoints without the last step: as if killed after step 3."""
        shutil.copytree(work / src / "checkpoints", work / dst / "checkpoints")
        shutil.rmtree(work / dst / "checkpoints" / "6")

    runs = {"dp4": run("dp4", N_DEV), "dp1": run("dp1", 1)}
    drop_last("dp4", "from4on1")
    runs["from4on1"] = run("from4on1", 1, resume=True)
    drop_last("dp1", "from1on4")
    runs["from1on4"] = run("from1on4", N_DEV, resume=True)
    ref = runs["dp1"]["params"]
    for name, r in runs.items():
        p = r.pop("params")
        r["param_max_abs_diff_vs_dp1"] = float(np.max(np.abs(p - ref)))
        r["param_scale"] = float(np.max(np.abs(ref)))

    # The helpers the loop uses, checked directly: a (8, 3) batch -> four (2, 3) shards.
    mesh = make_mesh(N_DEV)
    (x,) = shard_batch((np.arange(24, dtype=np.float32).reshape(8, 3),), mesh)
    res["helper"] = {"spec": str(x.sharding.spec),
                     "shards": sorted((s.device.id, list(s.data.shape), float(s.data[0, 0]))
                                      for s in x.addressable_shards),
                     "replicated_spec": str(mesh_shardings(mesh)[1].spec)}

    errors = {}
    for label, devices, batch in [("indivisible", N_DEV, 6), ("too_many", 8, 8)]:
        try:
            train_planner(cfg(devices, batch), work / label, data, progress=False)
            errors[label] = None
        except ValueError as e:
            errors[label] = str(e)
    res.update(runs=runs, errors=errors)
    return res


@pytest.mark.slow
def test_data_parallel_matches_single_device_and_resumes_across_device_counts(tmp_path):
    # Quicker compiles (tests/conftest.py) plus the device count; both device counts use the
    # same flags, so the comparison is unaffected.
    env = dict(os.environ, JAX_PLATFORMS="cpu",
               XLA_FLAGS=f"{os.environ['HUMANX_TEST_XLA_FLAGS_OPT0']} "
                         f"--xla_force_host_platform_device_count={N_DEV}",
               PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, __file__, str(tmp_path)], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads((tmp_path / "result.json").read_text())
    assert res["local_devices"] == N_DEV
    runs = res["runs"]
    dp4, dp1 = runs["dp4"], runs["dp1"]

    # The batch is split over the mesh; params and optimiser state are replicated on it.
    sh4 = dp4["throughput"]["sharding"]
    assert dp4["throughput"]["devices"] == N_DEV and dp1["throughput"]["devices"] == 1
    assert sh4["batch"]["spec"] in ("PartitionSpec('data',)", "P('data',)")
    assert sh4["batch"]["devices"] == N_DEV
    assert sh4["batch"]["shape"][0] == 4 and sh4["batch"]["shard_shape"][0] == 1
    assert sh4["batch"]["shard_shape"][1:] == sh4["batch"]["shape"][1:]
    for part in ("params", "opt_state"):
        assert sh4[part]["spec"] in ("PartitionSpec()", "P()")
        assert sh4[part]["devices"] == N_DEV
        assert sh4[part]["shard_shape"] == sh4[part]["shape"]
    assert dp1["throughput"]["sharding"]["batch"]["shard_shape"][0] == 4
    helper = res["helper"]
    assert helper["shards"] == [[0, [2, 3], 0.0], [1, [2, 3], 6.0], [2, [2, 3], 12.0],
                                [3, [2, 3], 18.0]]

    # Same maths on 4 devices as on 1: losses per logged step and the final weights.
    assert set(dp4["train"]) == {"3", "6"} and set(dp4["val"]) == {"6"}
    for split in ("train", "val"):
        for step, loss in dp1[split].items():
            assert np.isfinite(loss)
            np.testing.assert_allclose(dp4[split][step], loss, rtol=1e-4, atol=1e-6)
    assert dp4["param_max_abs_diff_vs_dp1"] < 1e-4 * max(dp4["param_scale"], 1.0)

    # A 4-device checkpoint resumes on 1 device (and vice versa) and continues the same run.
    for name in ("from4on1", "from1on4"):
        r = runs[name]
        assert r["step"] == 6 and r["throughput"]["start_step"] == 3
        assert r["throughput"]["iterations"] == 3
        assert r["throughput"]["iterations_per_s"] is None  # its only group was the compile
        np.testing.assert_allclose(r["train"]["6"], dp1["train"]["6"], rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(r["val"]["6"], dp1["val"]["6"], rtol=1e-4, atol=1e-6)
        assert r["param_max_abs_diff_vs_dp1"] < 1e-4 * max(r["param_scale"], 1.0)
    assert runs["from4on1"]["throughput"]["devices"] == 1
    assert runs["from1on4"]["throughput"]["devices"] == N_DEV

    # Throughput record: the first group (compile) is timed apart from the steady iterations.
    for r in (dp4, dp1):
        t = r["throughput"]
        assert t["compile_s"].keys() == {"rollout"} and t["compile_s"]["rollout"] > 0
        assert t["steady_iterations"] == 3 and t["steady_seconds"] > 0
        assert t["iterations_per_s"] > 0 and t["samples_per_s"] == t["iterations_per_s"] * 4

    errors = res["errors"]
    assert errors["indivisible"] and "not divisible by the 4 devices" in errors["indivisible"]
    assert errors["too_many"] and "only 4 local" in errors["too_many"]


if __name__ == "__main__":
    out = Path(sys.argv[1])
    (out / "result.json").write_text(json.dumps(_scenario(out)))
