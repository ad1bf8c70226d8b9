"""Exports of a study's data and results: CSV (long, wide, scale scores), SPSS .sav with value
and variable labels, LaTeX tables and a codebook.

Every export function returns the file's bytes and, given a ``path``, also writes them there.
"""

from __future__ import annotations

import os
import re
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd
import pyreadstat

from study_app.analysis import apa
from study_app.analysis.study import StudyAnalysis
from study_app.analysis.tidy import TIDY_COLUMNS

EXPORT_FORMATS = ("html", "pdf", "csv", "sav", "tex", "codebook", "json")


def _emit(data: bytes, path: str | os.PathLike[str] | None) -> bytes:
    if path is not None:
        Path(path).write_bytes(data)
    return data


def _csv_bytes(frame: pd.DataFrame) -> bytes:
    # Full double precision: repr-exact floats, so re-reading gives the same numbers.
    return frame.to_csv(index=False, float_format="%.17g", lineterminator="\n").encode("utf-8")


def long_csv(tidy: pd.DataFrame, path: str | os.PathLike[str] | None = None) -> bytes:
    """The tidy long table, one row per participant x condition x item."""
    missing = [column for column in TIDY_COLUMNS if column not in tidy.columns]
    if missing:
        raise ValueError(f"long export needs the tidy columns; missing {missing}")
    return _emit(_csv_bytes(tidy[TIDY_COLUMNS]), path)


def _variable(name: str) -> str:
    """A variable name SPSS and most tools accept: letters, digits, underscores, letter first."""
    cleaned = re.sub(r"[^0-9A-Za-z_]", "_", str(name)).strip("_") or "v"
    return cleaned if cleaned[0].isalpha() else f"v_{cleaned}"


def wide_variable(item: str, condition: str) -> str:
    """Column name of an item (or scale) in one condition in the wide tables: ``item_condition``."""
    return _variable(f"{item}_{condition}")


def wide_table(tidy: pd.DataFrame, scores: pd.DataFrame | None = None) -> pd.DataFrame:
    """One row per participant: order, then each item in each condition, then scale scores."""
    conditions = list(pd.unique(tidy["condition"]))
    items = list(pd.unique(tidy["item"]))
    values = tidy.pivot_table(index="participant", columns=["item", "condition"], values="value",
                              aggfunc="first", dropna=False, sort=False)
    columns = [(item, condition) for item in items for condition in conditions]
    values = values.reindex(columns=pd.MultiIndex.from_tuples(columns))
    values.columns = [wide_variable(item, condition) for item, condition in columns]
    if values.columns.duplicated().any():
        clash = values.columns[values.columns.duplicated()][0]
        raise ValueError(f"two item x condition pairs give the same wide column name {clash!r}; rename one")
    participants = tidy.drop_duplicates("participant").set_index("participant")[["order", "excluded"]]
    wide = participants.join(values, how="left")
    if scores is not None:
        wide = wide.join(wide_scores_table(scores).set_index("participant"), how="left")
    return wide.reset_index()


def wide_csv(tidy: pd.DataFrame, path: str | os.PathLike[str] | None = None,
             scores: pd.DataFrame | None = None) -> bytes:
    """:func:`wide_table` as CSV."""
    return _emit(_csv_bytes(wide_table(tidy, scores)), path)


def wide_scores_table(scores: pd.DataFrame) -> pd.DataFrame:
    """Scale scores with one row per participant and a column ``<scale>_<condition>`` each."""
    scales = list(pd.unique(scores["scale"]))
    conditions = list(pd.unique(scores["condition"]))
    wide = scores.pivot_table(index="participant", columns=["scale", "condition"], values="score",
                              aggfunc="first", dropna=False, sort=False)
    columns = [(scale, condition) for scale in scales for condition in conditions]
    wide = wide.reindex(columns=pd.MultiIndex.from_tuples(columns))
    wide.columns = [wide_variable(scale, condition) for scale, condition in columns]
    return wide.reset_index()


def scale_scores_csv(scores: pd.DataFrame, path: str | os.PathLike[str] | None = None, *,
                     layout: str = "long") -> bytes:
    """Scale scores as CSV, ``long`` (participant, condition, ..., score) or ``wide``."""
    if layout not in ("long", "wide"):
        raise ValueError(f"layout must be 'long' or 'wide'; got {layout!r}")
    frame = scores if layout == "long" else wide_scores_table(scores)
    return _emit(_csv_bytes(frame), path)


def _endpoint_labels(low: float, high: float) -> dict[float, str]:
    return {float(low): f"{low:g} (low)", float(high): f"{high:g} (high)"}


def spss_sav(
    tidy: pd.DataFrame,
    path: str | os.PathLike[str] | None = None,
    *,
    scores: pd.DataFrame | None = None,
    item_text: Mapping[str, str] | None = None,
    value_labels: Mapping[float, str] | None = None,
    value_range: tuple[float, float] | None = None,
) -> bytes:
    """An SPSS .sav file in wide layout (one case per participant, as SPSS's repeated-measures GLM
    wants), with variable labels (item text and condition) and value labels.

    ``value_labels`` label the response codes of every item (default: the endpoints, e.g.
    "1 (low)" and "7 (high)"); the order variable is stored as numeric codes labelled with the
    order names; ``excluded`` as 0/1 labelled no/yes.
    """
    wide = wide_table(tidy, scores)
    conditions = list(pd.unique(tidy["condition"]))
    items = list(pd.unique(tidy["item"]))
    present = tidy["value"].dropna()
    low, high = value_range or ((float(present.min()), float(present.max())) if len(present) else (1.0, 7.0))
    item_labels = {float(k): str(v) for k, v in (value_labels or _endpoint_labels(low, high)).items()}

    orders = [str(order) for order in pd.unique(wide["order"].dropna())]
    order_codes = {order: float(code) for code, order in enumerate(orders, start=1)}
    frame = pd.DataFrame({"participant": wide["participant"].astype(str)})
    frame["order"] = wide["order"].map(order_codes).astype("float64")
    frame["excluded"] = wide["excluded"].astype("float64")
    labels: dict[str, str] = {"participant": "Participant code", "order": "Presentation order",
                              "excluded": "Excluded from analysis"}
    value_label_map: dict[str, dict[float, str]] = {
        "order": {code: order for order, code in order_codes.items()},
        "excluded": {0.0: "no", 1.0: "yes"},
    }
    for item in items:
        for condition in conditions:
            name = wide_variable(item, condition)
            frame[name] = wide[name].astype("float64")
            text = (item_text or {}).get(item, item)
            labels[name] = f"{text} [{condition}]"
            value_label_map[name] = item_labels
    if scores is not None:
        for scale in pd.unique(scores["scale"]):
            for condition in conditions:
                name = wide_variable(scale, condition)
                frame[name] = wide[name].astype("float64")
                labels[name] = f"{scale} scale score (mean of items) [{condition}]"
    measures = {name: "scale" for name in frame.columns if name not in ("participant", "order", "excluded")}
    measures.update(participant="nominal", order="nominal", excluded="nominal")
    with tempfile.TemporaryDirectory() as folder:
        target = Path(folder) / "study.sav"
        pyreadstat.write_sav(
            frame, str(target), column_labels=[labels[c] for c in frame.columns],
            variable_value_labels=value_label_map, variable_measure=measures,
        )
        return _emit(target.read_bytes(), path)


_LATEX_SPECIAL = {"&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_", "{": r"\{", "}": r"\}",
                  "~": r"\textasciitilde{}", "^": r"\textasciicircum{}", "\\": r"\textbackslash{}",
                  apa.MINUS: "$-$", "–": "--", "×": r"$\times$"}


def latex_escape(text: str) -> str:
    """Escape LaTeX's special characters in table text."""
    return "".join(_LATEX_SPECIAL.get(char, char) for char in str(text))


def latex_table(headers: Sequence[str], rows: Iterable[Sequence[str]], *, caption: str, label: str,
                note: str = "") -> str:
    """A booktabs table; ``headers`` are LaTeX already (math allowed), cells are escaped text."""
    body = "\n".join("    " + " & ".join(latex_escape(cell) for cell in row) + r" \\" for row in rows)
    lines = [
        r"\begin{table}[htbp]",
        r"  \centering",
        rf"  \caption{{{latex_escape(caption)}}}",
        rf"  \label{{{label}}}",
        rf"  \begin{{tabular}}{{l{'r' * (len(headers) - 1)}}}",
        r"    \toprule",
        "    " + " & ".join(headers) + r" \\",
        r"    \midrule",
        body,
        r"    \bottomrule",
        r"  \end{tabular}",
    ]
    if note:
        lines.append(rf"  \par\smallskip\footnotesize\textit{{Note.}} {latex_escape(note)}")
    lines.append(r"\end{table}")
    return "\n".join(lines) + "\n"


def _p_plain(p: float) -> str:
    text = apa.p_value(p)
    return text[4:] if text.startswith("p = ") else text[2:]


def latex_tables(analysis: StudyAnalysis, path: str | os.PathLike[str] | None = None) -> bytes:
    """Descriptives, reliability, rm ANOVA, mixed ANOVA and pairwise tables (booktabs, APA numbers).

    Needs ``\\usepackage{booktabs}`` in the document.
    """
    parts = ["% Generated by study_app.analysis; needs \\usepackage{booktabs}\n"]
    desc_rows = [
        [row.scale, row.condition, str(row.n), apa.number(row.mean), apa.number(row.sd), apa.number(row.median)]
        for row in analysis.descriptives.itertuples()
    ]
    parts.append(latex_table(["Scale", "Condition", "$n$", "$M$", "$SD$", "$Mdn$"], desc_rows,
                             caption="Scale scores by condition", label="tab:descriptives"))
    rel_rows = [
        [row.scale, row.group, str(row.k_items), str(row.n), apa.bounded(row.alpha),
         f"[{apa.bounded(row.ci_low)}, {apa.bounded(row.ci_high)}]"]
        for row in analysis.reliability.itertuples()
    ]
    parts.append(latex_table([r"Scale", "Responses", "$k$", "$n$", r"$\alpha$", r"95\% CI"], rel_rows,
                             caption="Internal consistency (Cronbach's alpha, Feldt CI)", label="tab:reliability"))
    anova_rows = [
        [row.scale, apa.number(row.F), apa.degrees(row.df1), apa.degrees(row.df2), _p_plain(row.p),
         apa.bounded(row.np2), apa.bounded(row.ges)]
        for row in analysis.rm_anova.itertuples()
    ]
    parts.append(latex_table(["Scale", "$F$", "$df_1$", "$df_2$", "$p$", r"$\eta^2_p$", r"$\eta^2_G$"], anova_rows,
                             caption="Repeated-measures ANOVA of each scale", label="tab:anova"))
    if analysis.mixed_anova is not None and not analysis.mixed_anova.empty:
        mixed_rows = [
            [row.scale, row.source.replace(":", " × "), apa.number(row.F), apa.degrees(row.df1),
             apa.degrees(row.df2), _p_plain(row.p), apa.bounded(row.np2), apa.bounded(row.ges)]
            for row in analysis.mixed_anova.itertuples()
        ]
        parts.append(latex_table(["Scale", "Effect", "$F$", "$df_1$", "$df_2$", "$p$", r"$\eta^2_p$", r"$\eta^2_G$"],
                                 mixed_rows, caption="Mixed ANOVA with presentation order between subjects",
                                 label="tab:mixed"))
    pair_rows = [
        [row.scale, f"{row.a} − {row.b}", apa.number(row.mean_diff),
         f"[{apa.number(row.ci_low)}, {apa.number(row.ci_high)}]", apa.number(row.t), apa.degrees(row.dof),
         _p_plain(row.p_corr), apa.number(row.dz), apa.number(row.hedges_g)]
        for row in analysis.pairwise.itertuples()
    ]
    parts.append(latex_table(["Scale", "Comparison", r"$M_\mathrm{diff}$", r"95\% CI", "$t$", "$df$",
                              r"$p_\mathrm{corr}$", "$d_z$", "$g$"], pair_rows,
                             caption="Pairwise comparisons (paired t-tests)", label="tab:pairwise",
                             note=f"p corrected within each scale ({analysis.padjust})."))
    return _emit("\n".join(parts).encode("utf-8"), path)


def codebook(
    analysis: StudyAnalysis,
    path: str | os.PathLike[str] | None = None,
    *,
    item_text: Mapping[str, str] | None = None,
    title: str = "Codebook",
) -> bytes:
    """A Markdown codebook: files, variables, scales and their items, coding of values."""
    low, high = analysis.value_range
    lines = [
        f"# {title}", "",
        f"{analysis.n_subjects} participants analysed, {analysis.n_excluded} excluded. "
        f"Conditions ({analysis.within_label}): {', '.join(analysis.conditions)}.", "",
        "## Long table (`long.csv`)", "",
        "| variable | type | meaning |", "|---|---|---|",
        "| participant | text | participant code (no names are stored) |",
        f"| condition | text | level of {analysis.within_label}: {', '.join(analysis.conditions)} |",
        "| period | integer | position of the condition in the participant's session (1 = first); empty if unknown |",
        "| order | text | the participant's presentation order, conditions joined by '-' |",
        "| item | text | item code (see below) |",
        "| scale | text | scale the item belongs to |",
        f"| value | number | response, {low:g} (low) to {high:g} (high); empty = not answered |",
        "| excluded | true/false | participant excluded from the analysis |", "",
        "## Wide table (`wide.csv`, `study.sav`)", "",
        "One row per participant: `order`, `excluded`, then `<item>_<condition>` for every item and "
        "condition, then `<scale>_<condition>` scale scores. In the .sav file, `order` is coded "
        "1, 2, ... with value labels, and `excluded` 0 = no, 1 = yes.", "",
        "## Scale scores (`scale_scores.csv`)", "",
        "Mean of a scale's answered items per participant and condition; missing when fewer than "
        "half of the scale's items were answered. `n_items` is the number of answered items.", "",
        "## Scales and items", "",
        "| scale | item | text |", "|---|---|---|",
    ]
    for scale in analysis.scales:
        for item in analysis.items[scale]:
            text = (item_text or {}).get(item, "")
            lines.append(f"| {scale} | {item} | {text.replace('|', '/')} |")
    lines += ["", "## Missing values", "", "Empty cells (CSV) and system-missing (SPSS) mean not answered.", ""]
    if analysis.orders:
        lines += ["## Orders", ""] + [f"- {order}: {count} participants" for order, count in analysis.orders.items()]
        lines.append("")
    return _emit("\n".join(lines).encode("utf-8"), path)


def export_formats(formats: Iterable[str]) -> list[str]:
    """The formats asked for, trimmed and lower-cased, once each; ValueError naming any unknown one."""
    chosen = list(dict.fromkeys(f.strip().lower() for f in formats if f.strip()))
    unknown = sorted(set(chosen) - set(EXPORT_FORMATS))
    if unknown:
        raise ValueError(f"unknown export format(s) {unknown}; choose from {list(EXPORT_FORMATS)}")
    return chosen


def render_exports(
    analysis: StudyAnalysis,
    *,
    formats: Iterable[str] = ("csv", "sav", "tex", "codebook"),
    title: str = "Study report",
    design: dict[str, Any] | None = None,
    demographics: pd.DataFrame | None = None,
    agreement: dict[str, Any] | None = None,
    item_text: Mapping[str, str] | None = None,
) -> dict[str, bytes]:
    """Render the chosen formats in memory; returns file name -> bytes.

    Formats: html, pdf (the report), csv (long.csv, wide.csv, scale_scores.csv), sav, tex,
    codebook (codebook.md), json (the CLI contract's results.json).
    """
    import json

    from study_app.analysis.report import render_html_report, render_pdf

    formats = export_formats(formats)
    files: dict[str, bytes] = {}
    html: str | None = None
    if "html" in formats or "pdf" in formats:
        html = render_html_report(analysis, title=title, design=design, demographics=demographics,
                                  agreement=agreement, item_labels=None)
    if "html" in formats and html is not None:
        files["report.html"] = html.encode("utf-8")
    if "pdf" in formats and html is not None:
        files["report.pdf"] = render_pdf(html)
    if "csv" in formats:
        files["long.csv"] = long_csv(analysis.tidy)
        files["wide.csv"] = wide_csv(analysis.tidy, scores=analysis.scores)
        files["scale_scores.csv"] = scale_scores_csv(analysis.scores)
    if "sav" in formats:
        files["study.sav"] = spss_sav(analysis.tidy, scores=analysis.scores, item_text=item_text,
                                      value_range=analysis.value_range)
    if "tex" in formats:
        files["tables.tex"] = latex_tables(analysis)
    if "codebook" in formats:
        files["codebook.md"] = codebook(analysis, item_text=item_text, title=f"{title}: codebook")
    if "json" in formats:
        files["results.json"] = json.dumps(analysis.to_json_dict(), indent=2, allow_nan=False).encode("utf-8")
    return files


def write_files(files: Mapping[str, bytes], out_dir: str | os.PathLike[str]) -> dict[str, Path]:
    """Write rendered files into ``out_dir`` (created if needed); returns name -> path."""
    folder = Path(out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    for name, data in files.items():
        target = folder / name
        target.write_bytes(data)
        written[name] = target
    return written


def write_exports(
    analysis: StudyAnalysis,
    out_dir: str | os.PathLike[str],
    *,
    formats: Iterable[str] = ("csv", "sav", "tex", "codebook"),
    title: str = "Study report",
    design: dict[str, Any] | None = None,
    demographics: pd.DataFrame | None = None,
    agreement: dict[str, Any] | None = None,
    item_text: Mapping[str, str] | None = None,
) -> dict[str, Path]:
    """:func:`render_exports`, written into ``out_dir`` (created if needed); returns name -> path."""
    files = render_exports(analysis, formats=formats, title=title, design=design, demographics=demographics,
                           agreement=agreement, item_text=item_text)
    return write_files(files, out_dir)


__all__ = [
    "EXPORT_FORMATS", "codebook", "export_formats", "latex_escape", "latex_table", "latex_tables", "long_csv", "scale_scores_csv",
    "render_exports", "spss_sav", "wide_csv", "wide_scores_table", "wide_table", "wide_variable", "write_exports",
    "write_files",
]
