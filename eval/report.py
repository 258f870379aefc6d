"""A docs-ready report of a ``humanx eval table`` run: markdown, plots, example videos.

``write_report(table_dir, report_dir)`` reads ``table_dir/table.json`` (and the rows' saved
example reactors) and writes into ``report_dir``:

* ``results.md`` -- the card (device, JAX, data, seeds, budget, evaluator), the commands that
  reproduce it, the time it took (per row: training and evaluation), the table in the paper's
  layout, where "ours" beats each baseline and where it does not (by the 95% intervals), the
  skipped rows with their reasons, and links to the plots and videos;
* ``metrics.png``, ``training_curves.png`` -- copies of the table's plots;
* ``videos/example_<i>.mp4`` -- the same test interaction side by side: ground truth, the
  baselines, ours and (when it ran) ours with physics; actor blue, reactor red
  (``humanx_jax.viz``'s matplotlib renderer, imageio/ffmpeg).
"""

from __future__ import annotations

import datetime
import json
import shutil
from pathlib import Path

import numpy as np

from eval.results import COLUMNS, markdown_table, slug


def compare(result: dict, ours: str, other: str) -> dict:
    """Per metric, is ``ours`` better, worse, or not separable from ``other`` by the 95%
    intervals? Returns {"better": [...], "worse": [...], "tie": [...]} of column labels
    (latency excluded: it is a single timing, not a distribution over seeds)."""
    a, b = result["rows"].get(ours), result["rows"].get(other)
    gt = result["rows"]["ground truth"]
    out = {"better": [], "worse": [], "tie": []}
    if not a or not b:
        return out
    for group, key, label, d in COLUMNS:
        if group == "Latency" or key not in a or key not in b:
            continue
        ma, ca, mb, cb = a[key]["mean"], a[key]["ci95"], b[key]["mean"], b[key]["ci95"]
        if d == 0:
            if key not in gt:
                continue
            g = gt[key]["mean"]
            # distance to the ground truth; intervals carried over unchanged
            ma, mb = abs(ma - g), abs(mb - g)
            d = -1
        if abs(ma - mb) <= ca + cb:
            out["tie"].append(label)
        elif (ma - mb) * d > 0:
            out["better"].append(label)
        else:
            out["worse"].append(label)
    return out


def _video_rows(result: dict, ours: str) -> list[str]:
    info = result["info"]
    done = [n for n, i in info.items() if i["status"] == "done"]
    rows = [n for n in done if info[n]["group"] == "Baselines" and info[n]["text"]]
    if ours in done:
        rows.append(ours)
    rows += [n for n in done if info[n]["physics"]][:1]
    return rows[:4]


def write_videos(table_dir, out_dir, result: dict, ours: str, every: int = 2,
                 size: int = 320) -> list[Path]:
    """Side-by-side mp4s of the saved example interactions (see the module docstring)."""
    from humanx_jax.viz import ACTOR_COLOUR, REACTOR_COLOUR, render_frames, write_video

    table_dir, out_dir = Path(table_dir), Path(out_dir)
    gt_file = table_dir / "rows" / "ground_truth_samples.npz"
    if not gt_file.exists():
        return []
    with np.load(gt_file) as f:
        actor, gt, texts = f["actor"], f["reactor"], [str(t) for t in f["texts"]]
    names = _video_rows(result, ours)
    reactors = {}
    for n in names:
        p = table_dir / "rows" / f"{slug(n)}_samples.npz"
        if p.exists():
            with np.load(p) as f:
                reactors[n] = f["reactor"]
    paths = []
    for i in range(len(actor)):
        panels = [("ground truth", gt[i])] + [(n, r[i]) for n, r in reactors.items() if len(r) > i]
        frames = [render_frames([actor[i], r], [ACTOR_COLOUR, REACTOR_COLOUR],
                                ["actor", "reactor"], caption=f"{n}: {texts[i]}",
                                size=(size, size), every=every) for n, r in panels]
        video = np.concatenate(frames, axis=2)
        path = out_dir / "videos" / f"example_{i}.mp4"
        path.parent.mkdir(parents=True, exist_ok=True)
        write_video(path, video, fps=30.0 / every)
        paths.append(path)
    return paths


def write_report(table_dir, report_dir, command: str | None = None, videos: bool = True) -> Path:
    """Write the report of the table run in ``table_dir`` to ``report_dir``; returns the path of
    ``results.md``."""
    table_dir, report_dir = Path(table_dir), Path(report_dir)
    path = table_dir / "table.json"
    if not path.exists():
        raise FileNotFoundError(f"{path}: no table here (run `humanx eval table` first)")
    result = json.loads(path.read_text())
    spec = result["config"]["table"]
    ours = spec.get("ours", "ours")
    report_dir.mkdir(parents=True, exist_ok=True)
    for png in ("metrics.png", "training_curves.png"):
        src = table_dir / "plots" / png
        if src.exists():
            shutil.copyfile(src, report_dir / png)
    vids = write_videos(table_dir, report_dir, result, ours) if videos else []

    cfg, ev = result["config"], spec["eval"]
    info = result["info"]
    own = [f"{r['name']}: {r['iterations']}" for r in spec["rows"] if r["iterations"]]
    own_budget = f" (except {', '.join(own)})" if own else ""
    shared = ", ".join(f"`{s}`" for s in spec["set"]) or "none"
    cmd = command or result.get("command") or \
        f"humanx eval table --config configs/eval/{spec['name']}.yaml --out {table_dir}"
    cmd = cmd.replace(" --resume", "")
    cmd = (f"{cmd}   # trains and evaluates every row; resumable with --resume\n"
           f"{cmd} --resume --report {report_dir}   # reuses all of it, writes this report")
    lines = [f"# Results table: {spec['name']}", "",
             f"Written {datetime.date.today().isoformat()} from `{table_dir}/table.json`.", "",
             "## Card", "",
             f"- device: {cfg['device']} (JAX {cfg.get('jax')})",
             f"- data: the built-in synthetic set ({ev['n_clips']} clips, seed {ev['data_seed']}); "
             f"test split, {cfg['clips']} interactions cropped to {cfg['frames']} frames (30 fps); "
             "training on the planner preset's own training split",
             f"- planner preset: `{spec['base']}`; every row trains {spec['iterations']} "
             f"iterations{own_budget}; shared settings: {shared}",
             f"- evaluation: {cfg['seeds']} seeds per row, mean ± half-width of the 95% interval "
             f"(Student t); evaluator `{cfg.get('evaluator')}`; interpenetration volume on every "
             f"{ev['iv_every']}th frame",
             "", "## Commands", "", "```bash", cmd, "```", "",
             "## Time", "",
             f"Wall time, all {len(result.get('runs', [None]))} invocation(s) of the table "
             f"together: {result['seconds']:.0f} s. Training (all models, summed over resumed "
             f"runs): {result['train_seconds']:.0f} s; evaluation: {result['eval_seconds']:.0f} s.",
             "", "| row | model folder | training s | evaluation s |", "| --- | --- | --- | --- |"]
    for n, i in info.items():
        if i["status"] == "done":
            lines.append(f"| {n} | `{i['model_dir']}` | {i.get('train_seconds', 0):.0f} | "
                         f"{i.get('eval_seconds', 0):.0f} |")
        else:
            lines.append(f"| {n} | {i['status']} | - | - |")
    lines += ["", "(Rows that share a model folder share one training; its time is listed on "
              "each of them and counted once in the total.)", "",
              "## Table", "", markdown_table(result), ""]
    baselines = [n for n, i in info.items() if i["group"] == "Baselines" and i["status"] == "done"]
    mine = [n for n in [ours] + [n for n, i in info.items() if i["physics"]]
            if result["rows"].get(n)]
    for m in mine if baselines else []:
        lines += [f"## {m} against the baselines", "",
                  "By the 95% intervals over seeds (→ metrics: distance to the ground truth):", ""]
        for b in baselines:
            c = compare(result, m, b)
            lines.append(f"- vs {b}: better on {', '.join(c['better']) or 'nothing'}; worse on "
                         f"{', '.join(c['worse']) or 'nothing'}; not separable on "
                         f"{', '.join(c['tie']) or 'nothing'}.")
        lines.append("")
    lines += ["## Plots", "", "![metrics with 95% intervals](metrics.png)", "",
              "![training curves](training_curves.png)", ""]
    if vids:
        panels = ", ".join(["ground truth", *_video_rows(result, ours)])
        lines += ["## Example videos", "", f"Side by side: {panels} (actor blue, reactor red).", ""]
        lines += [f"- [{p.name}](videos/{p.name})" for p in vids]
        lines.append("")
    out = report_dir / "results.md"
    out.write_text("\n".join(lines))
    return out
