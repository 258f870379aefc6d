"""The `humanx` command line end to end: data synth/convert/check, react, demo (shipped planner)."""

import json
from pathlib import Path

import numpy as np
import pytest

from humanx_jax.cli import main
from humanx_jax.motion import Interaction, load_npz

CMU = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "cmu"
needs_cmu = pytest.mark.skipif(not CMU.exists(), reason="../shared/data/cmu not present")


def test_data_synth_then_check(tmp_path, capsys):
    out = tmp_path / "synth"
    assert main(["data", "synth", "--out", str(out), "--n", "15", "--seed", "3"]) == 0
    index = json.loads((out / "index.json").read_text())
    assert len(index["clips"]) == 15
    from humanx_jax.data.windows import load_stats

    stats = load_stats(out / "stats.npz")
    assert stats["mean"].shape == (443,) and (stats["std"] > 0).all()
    capsys.readouterr()
    assert main(["data", "check", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["clips"] == 15
    assert report["roundtrip_error_m (first 50 clips)"] < 1e-4


@needs_cmu
def test_data_check_and_convert_cmu(tmp_path, capsys):
    src = CMU / "amc2bvh" / "18_01.bvh"
    assert main(["data", "check", str(src), "--fps", "120", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert rows[0]["roundtrip_error_m"] < 1e-4 and 1.4 < rows[0]["height"] < 2.0
    out = tmp_path / "walk.npz"
    assert main(["data", "convert", str(CMU / "iclone" / "002_01.bvh"), "--out", str(out)]) == 0
    m = load_npz(out)
    assert m.joints.shape[1:] == (22, 3) and m.fps == 30.0


def test_bad_input_is_one_clear_line(tmp_path, capsys):
    bad = tmp_path / "broken.bvh"
    bad.write_text("HIERARCHY\nROOT hip\n{\n OFFSET 0 0 0\n")
    assert main(["data", "convert", str(bad), "--out", str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err
    assert "broken.bvh" in err and "Traceback" not in err
    assert not (tmp_path / "x.npz").exists()
    assert main(["data", "check", str(tmp_path / "missing.npz")]) == 2


@needs_cmu
def test_react_on_cmu_capture_with_video(tmp_path):
    out = tmp_path / "react.npz"
    video = tmp_path / "react.mp4"
    rc = main(["react", "--actor", str(CMU / "iclone" / "002_05.bvh"), "--frames", "100",
               "--text", "the other person dodges the punch", "--out", str(out),
               "--video", str(video)])
    assert rc == 0
    inter = load_npz(out)
    assert isinstance(inter, Interaction) and inter.num_frames == 100
    r = inter.reactor.joints
    assert np.isfinite(r).all()
    # The planned reactor is a person: plausible height, on the floor, not inside the actor.
    assert 1.3 < r[:, 15, 2].max() < 2.1
    assert -0.1 < r[:, [7, 8, 10, 11], 2].min() < 0.15
    assert video.stat().st_size > 10_000


def test_demo_on_builtin_example(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--no-video"]) == 0
    inter = load_npz(tmp_path / "demo.npz")
    assert inter.text and np.isfinite(inter.reactor.joints).all()
    assert "closest pelvis distance" in capsys.readouterr().out
