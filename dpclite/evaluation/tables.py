"""Tables I and II of the paper from measured metrics: Markdown and JSON (``python -m dpclite paper``).

Layout of the paper's tables: per test sequence (with its length), one row per estimator
and correction type, the m-ATE (eq. 30; translation in m, rotation in deg) and the mean
segment errors (eq. 32; translation in %, rotation in millideg/m). Beside our columns
stand the paper's numbers for the same row (:data:`PAPER`, copied from the paper's
Tables I and II; :func:`parse_paper_tables` reads them from the LaTeX source). The paper
measured KITTI 00, 02 and 05; on other data (the synthetic world) its three numbers are
printed side by side as a reference for that row, not as a comparison of the same data.

A table here is a dict (what :func:`dpclite.paper` builds)::

    {"title", "caption", "experiment", "kitti": bool, "seg_step",
     "sequences": {seq_id: {"label", "length_m", "rows": {row_key: metrics}}}}

``row_key`` is ``"svo"``, ``"svo-undistorted"`` or ``"<corrector>/<fuse>"`` with a
corrector of :data:`ROWS` and ``fuse`` ``posegraph`` (fused, eqs. 21-25) or ``none`` (the
replacement scheme); ``metrics`` holds the keys of :data:`COLUMNS` (NaN where undefined).
"""

from __future__ import annotations

import json
import math
import re

# metric key -> column header
COLUMNS = {
    "m_ate_trans_m": "m-ATE trans. (m)",
    "m_ate_rot_deg": "m-ATE rot. (deg)",
    "seg_trans_pct": "Seg. trans. (%)",
    "seg_rot_millideg_per_m": "Seg. rot. (millideg/m)",
}

# row name -> (estimator, correction type, the paper's row of the same kind or None)
ROWS = {
    "svo": ("S-VO", "---", "S-VO"),
    "svo-undistorted": ("S-VO, undistorted images", "---", None),
    "constant": ("S-VO + blind", "Constant", None),
    "linear": ("S-VO + blind", "Linear", None),
    "pose": ("S-VO + DPC-Net", "Pose", "Pose"),
    "rotation": ("S-VO + DPC-Net", "Rotation", "Rotation"),
    "yaw": ("S-VO + DPC-Net", "Yaw", "Yaw"),
    "residual": ("S-VO + DPC-Net", "Residual (linear + images, beyond the paper)", None),
    "truth": ("S-VO + ground truth", "Pose (perfect)", None),
}
CORRECTED = ("constant", "linear", "pose", "rotation", "yaw", "residual", "truth")
FUSES = {"posegraph": "fused (pose graph, eqs. 21-25)", "none": "unfused (replacement scheme)"}

# The paper's Tables I and II: sequence -> (length in km, {row: (m-ATE m, m-ATE deg, seg %, seg millideg/m)})
PAPER = {
    "table1": {
        "00": (3.7, {"S-VO": (60.22, 18.25, 2.88, 11.18), "Dense": (12.41, 2.45, 1.28, 5.42),
                     "Pose": (15.68, 3.07, 1.62, 5.59), "Rotation": (26.67, 7.41, 1.70, 6.14),
                     "Yaw": (29.27, 8.32, 1.94, 7.47)}),
        "02": (5.1, {"S-VO": (83.17, 14.87, 2.05, 7.25), "Dense": (16.33, 3.19, 1.21, 4.67),
                     "Pose": (17.69, 2.86, 1.16, 4.36), "Rotation": (20.66, 3.10, 1.21, 4.28),
                     "Yaw": (49.07, 10.17, 1.53, 6.56)}),
        "05": (2.2, {"S-VO": (27.59, 9.54, 1.99, 9.47), "Dense": (5.83, 2.05, 0.69, 3.20),
                     "Pose": (9.82, 3.57, 1.34, 5.62), "Rotation": (9.67, 2.53, 1.10, 4.68),
                     "Yaw": (18.37, 6.15, 1.37, 6.90)}),
    },
    "table2": {
        "00": (3.7, {"S-VO": (168.27, 37.15, 14.52, 46.43), "Pose": (114.35, 28.64, 6.73, 29.93),
                     "Rotation": (84.54, 21.90, 9.58, 25.28)}),
        "02": (5.1, {"S-VO": (335.82, 51.05, 13.74, 34.37), "Pose": (196.90, 23.66, 7.49, 25.20),
                     "Rotation": (269.90, 53.11, 9.25, 25.99)}),
        "05": (2.2, {"S-VO": (73.44, 12.27, 14.99, 42.45), "Pose": (47.50, 10.54, 7.11, 24.60),
                     "Rotation": (71.42, 13.10, 8.14, 23.56)}),
    },
}
PAPER_SEQUENCES = ("00", "02", "05")
_PAPER_ROW = {"S-VO": "S-VO", "Dense": "Dense", "S-VO + DPC-Net": "Pose", "S-VO + DPC": "Pose"}


def parse_paper_tables(tex: str) -> dict:
    """The numbers of the paper's Tables I and II from its LaTeX source, in :data:`PAPER`'s layout."""
    out = {}
    for key, label in (("table1", "tab:nondistorted_stats"), ("table2", "tab:distorted_stats")):
        body = tex.split(f"\\label{{{label}}}", 1)[1].split("\\bottomrule", 1)[0]
        body = body.split("\\midrule", 1)[1]
        table, seq = {}, None
        for line in body.split("\\\\"):
            cells = [re.sub(r"\\textbf\{([^}]*)\}|\\tnote\{[^}]*\}", r"\1", c).strip() for c in line.split("&")]
            if len(cells) != 7 or not cells[3]:
                continue
            m = re.search(r"\\texttt\{(\d\d)[^}]*\}\s*\(([\d.]+) km\)", cells[0])
            if m:
                seq = m.group(1)
                table[seq] = (float(m.group(2)), {})
            row = _PAPER_ROW.get(cells[1], "S-VO") if cells[1] and cells[2] in ("---", "") else cells[2]
            table[seq][1][row] = tuple(float(c) for c in cells[3:])
        out[key] = table
    return out


def paper_reference(table_key: str, row: str, seq_id: str, kitti: bool) -> dict | None:
    """The paper's numbers for ``row`` (a key of :data:`ROWS`): on KITTI those of the same
    sequence, elsewhere all three test sequences' (a reference). None when the paper has no such row."""
    name = ROWS[row.split("/")[0]][2] if row.split("/")[0] in ROWS else row
    seqs = ([seq_id] if seq_id in PAPER[table_key] else []) if kitti else list(PAPER_SEQUENCES)
    found = {s: dict(zip(COLUMNS, PAPER[table_key][s][1][name])) for s in seqs
             if name is not None and name in PAPER[table_key][s][1]}
    return found or None


def _clean(value):
    """JSON-ready: NaN and infinities become None (``null``), numpy scalars Python numbers."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def table_json(table_key: str, table: dict) -> dict:
    """One table as JSON-ready dict: per sequence, per row, ours and the paper's numbers."""
    seqs = {}
    for seq_id, seq in table["sequences"].items():
        rows = {}
        for key, metrics in seq["rows"].items():
            name, fuse = (key.split("/") + [None])[:2]
            estimator, corr, _ = ROWS[name]
            rows[key] = {"estimator": estimator, "correction": corr, "fuse": fuse,
                         **{k: metrics.get(k, math.nan) for k in COLUMNS},
                         "c_ate_trans_m": metrics.get("c_ate_trans_m", math.nan),
                         "c_ate_rot_deg": metrics.get("c_ate_rot_deg", math.nan),
                         "n_segments": metrics.get("n_segments"),
                         "paper": paper_reference(table_key, key, seq_id, table["kitti"])}
        seqs[seq_id] = {"label": seq["label"], "length_m": seq["length_m"], "rows": rows}
    head = {k: table[k] for k in ("title", "caption", "experiment", "kitti", "seg_step")}
    return _clean({**head, "sequences": seqs})


def tables_json(tables: dict) -> str:
    """``tables.json``: ``{"table1": ..., "table2": ...}`` (NaN as ``null``; strict JSON)."""
    return json.dumps({k: table_json(k, t) for k, t in tables.items()}, indent=1, allow_nan=False)


def fmt(value) -> str:
    """A number as the tables print it: 2 decimals (3 below 1), an em dash where undefined."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    return f"{value:.3f}" if abs(value) < 1 else f"{value:.2f}"


def _paper_cells(ref: dict | None, kitti: bool) -> list[str]:
    if ref is None:
        return ["" for _ in COLUMNS]
    if kitti:
        (values,) = ref.values()
        return [f"{values[k]:.2f}" for k in COLUMNS]
    return [" / ".join(f"{ref[s][k]:.2f}" if s in ref else "—" for s in PAPER_SEQUENCES) for k in COLUMNS]


def length_label(metres: float) -> str:
    """A sequence length as the tables print it: km with one decimal (the paper's), metres below 1 km."""
    return f"{metres / 1000:.1f} km" if metres >= 1000 else f"{metres:.0f} m"


def _markdown_rows(table_key: str, table: dict, fuse: str, extra_paper_rows: bool) -> list[str]:
    kitti = table["kitti"]
    head = ["Sequence (length)", "Estimator", "Corr. type", *COLUMNS.values(),
            *(("Paper: " if kitti else "Paper 00 / 02 / 05: ") + c for c in COLUMNS.values())]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] * 3 + ["---:"] * 2 * len(COLUMNS)) + "|"]
    for seq_id, seq in table["sequences"].items():
        first = f"{seq['label']} ({length_label(seq['length_m'])})"
        keys = [k for k in seq["rows"] if "/" not in k] if fuse == "posegraph" else []
        keys += [f"{c}/{fuse}" for c in CORRECTED if f"{c}/{fuse}" in seq["rows"]]
        last_estimator = None
        for key in keys:
            estimator, corr, _ = ROWS[key.split("/")[0]]
            ref = paper_reference(table_key, key, seq_id, kitti)
            ours = [fmt(seq["rows"][key].get(k)) for k in COLUMNS]
            shown = "" if estimator == last_estimator else estimator
            lines.append("| " + " | ".join([first, shown, corr, *ours, *_paper_cells(ref, kitti)]) + " |")
            first, last_estimator = "", estimator
        if extra_paper_rows and "Dense" in PAPER[table_key]["00"][1]:
            ref = paper_reference(table_key, "Dense", seq_id, kitti)
            if ref is not None:
                lines.append("| " + " | ".join(["", "Dense (paper only; not run here)", "---",
                                                *["" for _ in COLUMNS], *_paper_cells(ref, kitti)]) + " |")
    return lines


def table_markdown(table_key: str, table: dict) -> str:
    """``table1.md`` / ``table2.md``: the fused rows in the paper's layout, then the same correctors unfused."""
    kitti = table["kitti"]
    note = ("Columns marked *Paper* are the paper's numbers for the same sequence and kind of row (its "
            "training: 30 epochs)." if kitti else
            "Columns marked *Paper* list the paper's numbers on KITTI 00 / 02 / 05 for the same kind of row: a "
            "reference measured on other data (real KITTI, 30 epochs), not a comparison of the same data.")
    note += (" The paper's DPC-Net numbers stand beside both the fused and the unfused rows: its tables do not "
             "separate the two schemes. The paper has no blind or ground-truth rows; its dense estimator was "
             "not run here.")
    out = [f"# {table['title']}", "", table["caption"], "", note, "",
           "## Corrections fused by pose-graph relaxation (eqs. 21-25)", "",
           *_markdown_rows(table_key, table, "posegraph", True), "",
           "## The same corrections unfused (replacement scheme: each window's end replaced, eq. 4)", "",
           *_markdown_rows(table_key, table, "none", False), ""]
    return "\n".join(out)


# --------------------------------------------------------------------------- shares of the error removed
REDUCED = ("m_ate_trans_m", "seg_trans_pct", "seg_rot_millideg_per_m")  # the columns the paper's claims use


def removed_pct(before: float | None, after: float | None) -> float:
    """The share of an error that a correction removed, in %: ``100 (1 - after / before)``
    (negative when it made the error worse; NaN where either is undefined)."""
    if before is None or after is None or not (math.isfinite(before) and math.isfinite(after)) or before == 0:
        return math.nan
    return 100.0 * (1.0 - after / before)


def paper_removed(table_key: str) -> dict:
    """The paper's shares of the S-VO's error removed (:data:`PAPER`): ``{row: {seq or "mean": {column: %}}}``
    for every row beside the S-VO's; "mean" is the mean over 00, 02 and 05 (Table I, pose: 40 % / 44 %
    of the segment errors; Table II, pose: 50 % / 35 %)."""
    out: dict = {}
    for seq, (_, rows) in PAPER[table_key].items():
        svo = dict(zip(COLUMNS, rows["S-VO"]))
        for name, values in rows.items():
            if name != "S-VO":
                out.setdefault(name, {})[seq] = {k: removed_pct(svo[k], v) for k, v in zip(COLUMNS, values)}
    for per_seq in out.values():
        per_seq["mean"] = {k: sum(per_seq[s][k] for s in PAPER_SEQUENCES) / len(PAPER_SEQUENCES) for k in COLUMNS}
    return out


def paper_removed_mean(table_key: str, row: str) -> dict | None:
    """The paper's mean share removed (over 00, 02, 05; :func:`paper_removed`) for the same kind of row
    as ``row`` (a key of :data:`ROWS`), per column; None where the paper has no such row."""
    paper_row = ROWS[row][2]
    return paper_removed(table_key).get(paper_row, {}).get("mean") if paper_row else None


def removed(table: dict) -> dict:
    """Shares of the S-VO's error removed by every row of a table of ``tables.json``:
    ``{seq_id: {row_key: {column: %}}}`` for the columns of :data:`COLUMNS`, each against the
    sequence's ``svo`` row (a row without a number gives NaN)."""
    out = {}
    for seq_id, seq in table["sequences"].items():
        base = seq["rows"]["svo"]
        out[seq_id] = {key: {k: removed_pct(base.get(k), row.get(k)) for k in COLUMNS}
                       for key, row in seq["rows"].items() if key != "svo"}
    return out


def removed_mean(table: dict) -> dict:
    """The mean over a table's test sequences of :func:`removed`: ``{row_key: {column: %}}``, the finite
    values only (NaN where no sequence has one): what the paper's means over 00, 02 and 05 compare with."""
    from dpclite.evaluation.metrics import finite_mean

    got = removed(table)
    keys = dict.fromkeys(k for rows in got.values() for k in rows)
    return {key: {col: finite_mean([rows[key][col] for rows in got.values() if key in rows]) for col in COLUMNS}
            for key in keys}


def _pct(value: float) -> str:
    return "—" if not math.isfinite(value) else f"{value:+.0f}"


def removed_markdown(tables: dict) -> str:
    """``removed.md``: per table and test sequence, the share of the S-VO's m-ATE and mean segment
    errors that each fused correction removed, beside the paper's for the same kind of row."""
    lines = ["# Share of the S-VO's error removed (this run)", "",
             "100 (1 - corrected / S-VO), in %, from `tables.json`; negative: the correction made it worse. "
             "Corrections fused by the pose graph (eqs. 21-25); the unfused ones in the last columns. *Paper*: "
             "the paper's shares for the same kind of row, the mean over KITTI 00, 02 and 05 (real KITTI, "
             "not the same data).", ""]
    for key, table in tables.items():
        lines += [f"## {table['title']}", "",
                  "| Sequence | Correction | m-ATE trans. | Seg. trans. | Seg. rot. | unfused: Seg. trans. | "
                  "unfused: Seg. rot. | Paper: Seg. trans. | Paper: Seg. rot. |",
                  "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
        blocks = [(table["sequences"][s]["label"], rows) for s, rows in removed(table).items()]
        if len(blocks) > 1:  # the mean first: what the paper's column compares with
            names = ", ".join(label for label, _ in blocks)
            blocks.insert(0, (f"mean of {len(blocks)} ({names})", removed_mean(table)))
        for label, rows in blocks:
            for name in CORRECTED:
                fused, unfused = rows.get(f"{name}/posegraph"), rows.get(f"{name}/none")
                if fused is None:
                    continue
                p = paper_removed_mean(key, name)
                cells = [label, f"{ROWS[name][0].replace('S-VO + ', '')}: {ROWS[name][1]}",
                         *(_pct(fused[k]) for k in REDUCED),
                         *(_pct(unfused[k]) if unfused else "—" for k in REDUCED[1:]),
                         *((_pct(p[k]) for k in REDUCED[1:]) if p else ("", ""))]
                lines.append("| " + " | ".join(cells) + " |")
                label = ""
        lines.append("")
    return "\n".join(lines)

