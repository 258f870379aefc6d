"""The results table's layout, one definition for ``humanx eval`` (eval/sweep.py), ``humanx eval
table`` (eval/table.py) and the report (eval/report.py): the columns in the paper's order with
their labels and which direction is better, the number format, the best row per column, the
markdown table, and the file-name form of a row name.
"""

from __future__ import annotations

import re

import numpy as np

def slug(name: str) -> str:
    """File-name form of a row name: 'w/o L_inter' -> 'w-o-l_inter'."""
    s = re.sub(r"[^a-z0-9_]+", "-", name.lower()).strip("-")
    return s or "row"


# (group, key, label, direction) in the paper's order; direction: -1 lower is better, +1 higher,
# 0 closer to the ground truth is better.
COLUMNS = [
    ("Reaction", "fid", "FID", -1),
    ("Reaction", "r_precision_top3", "R-prec. top-3", 1),
    ("Reaction", "diversity", "Div.", 0),
    ("Reaction", "mm_dist", "MMDist", -1),
    ("Physics", "penetration_mm", "Pene. (mm)", -1),
    ("Physics", "floating_mm", "Float. (mm)", -1),
    ("Physics", "skating_mm", "Skate. (mm)", -1),
    ("Physics", "resets", "Resets", -1),      # physics rows: falls / NaN states per interaction
    ("Interaction", "iv_cm3", "IV (cm³)", -1),
    ("Interaction", "fid_cd", "FID_cd", -1),
    ("Interaction", "div_cd", "Div_cd", 0),
    ("Latency", "window_latency_ms_batch1", "ms / window", -1),
]
# ``humanx eval --robot h1``'s rows only (eval/robot.py): shown by eval.sweep.markdown_table when
# a row has them.
ROBOT_COLUMNS = [
    ("Robot", "keypoint_error_mm", "keypoint err. (mm)", -1),
    ("Robot", "limit_violations", "limit viol.", -1),
    ("Robot", "robot_ms_per_frame_batch1", "ms / frame", -1),
]
ARROW = {-1: "↓", 1: "↑", 0: "→"}


def fmt(x: float) -> str:
    """Compact number: 4 significant digits, no exponent in [1e-3, 1e5)."""
    if x is None or not np.isfinite(x):
        return "nan"
    a = abs(x)
    if a == 0:
        return "0"
    if a >= 1e5 or a < 1e-3:
        return f"{x:.2e}"
    digits = max(0, 3 - int(np.floor(np.log10(a))))
    return f"{x:.{digits}f}"


def best_rows(result: dict) -> dict:
    """{metric: set of row names with the best mean among the model rows} (ties included)."""
    gt = result["rows"]["ground truth"]
    out = {}
    for _, key, _, d in COLUMNS:
        vals = {n: m[key]["mean"] for n, m in result["rows"].items()
                if n != "ground truth" and m and key in m and np.isfinite(m[key]["mean"])}
        if not vals:
            continue
        if d == 0:
            if key not in gt:
                continue
            score = {n: abs(v - gt[key]["mean"]) for n, v in vals.items()}
        else:
            score = {n: -d * v for n, v in vals.items()}
        b = min(score.values())
        out[key] = {n for n, s in score.items() if s <= b + 1e-12}
    return out


def markdown_table(result: dict) -> str:
    """The table in the paper's layout (Class | Setting | Reaction | Physics | Interaction |
    Latency), mean ± 95% half-width; best model value per column in bold; skipped rows noted."""
    best = best_rows(result)
    head = ["Class", "Setting"] + [f"{g}: {lab} {ARROW[d]}" for g, _, lab, d in COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    info = result.get("info", {})
    last_group = None
    notes = []
    for name, row in result["rows"].items():
        group = info.get(name, {}).get("group", "") if name != "ground truth" else ""
        cells = [group if group != last_group else "", name]
        last_group = group
        for _, key, _, _ in COLUMNS:
            v = (row or {}).get(key)
            if v is None:
                cells.append("-")
                continue
            s = fmt(v["mean"]) + (f" ± {fmt(v['ci95'])}" if v["ci95"] > 0 else "")
            cells.append(f"**{s}**" if name in best.get(key, ()) else s)
        lines.append("| " + " | ".join(cells) + " |")
        if row is None:
            i = info.get(name, {})
            notes.append(f"- {name}: {i.get('status', 'skipped')} — {i.get('note', '')}")
    cfg = result.get("config", {})
    lines.append("")
    lines.append(f"{cfg.get('clips')} test interactions x {cfg.get('frames')} frames, "
                 f"{cfg.get('seeds')} seeds; mean ± half-width of the 95% interval over seeds "
                 "(no ± when the interval is 0). ↓ lower is better, ↑ higher, → closer to the "
                 "ground truth; bold: best model row. Latency: one planner window at batch 1 on "
                 f"{cfg.get('device')}.")
    if notes:
        lines += ["", *notes]
    return "\n".join(lines)
