"""How the full analysis scales with the number of participants; prints one JSON line.

The full analysis is ``analyze_study`` (scoring, reliability pooled and per condition with item
statistics, descriptives, rm ANOVA, mixed ANOVA with order, pairwise t and Wilcoxon tests, the
family correction; no figures) on simulated data of the paper's design (4 scales, 10 items, two
conditions, AB/BA). The baseline does the same work by direct pingouin calls, the way a notebook
would; ``ratio`` is baseline seconds / our seconds. Target: 10,000 participants in under 10 s.

Run: .venv/bin/python benchmarks/analysis_scaling.py
"""

from __future__ import annotations

import json
import os
import time
import warnings
from collections.abc import Callable

import pandas as pd
import pingouin as pg

from study_app.analysis.simulate import simulate_study
from study_app.analysis.study import analyze_study

SIZES = (15, 1_000, 10_000)
BASELINE_SIZES = (15, 10_000)
TARGET_SECONDS = 10.0


def pingouin_baseline(tidy: pd.DataFrame) -> None:
    """The same analysis written with pingouin functions directly."""
    scores = (
        tidy.groupby(["participant", "condition", "scale"], sort=False)["value"].mean()
        .rename("score").reset_index()
        .merge(tidy.drop_duplicates("participant")[["participant", "order"]], on="participant")
    )
    p_values = []
    for scale, rows in tidy.groupby("scale", sort=False):
        wide = rows.pivot_table(index=["participant", "condition"], columns="item", values="value")
        if wide.shape[1] >= 2:
            groups = [wide] + [wide.xs(c, level="condition") for c in rows["condition"].unique()]
            for cases in groups:
                pg.cronbach_alpha(cases)
                if cases.shape[1] > 2:
                    for item in cases.columns:
                        pg.cronbach_alpha(cases.drop(columns=item))
        scale_scores = scores[scores["scale"] == scale]
        scale_scores.groupby("condition")["score"].describe()
        pg.rm_anova(scale_scores, dv="score", within="condition", subject="participant", detailed=True)
        pg.rm_anova(scale_scores, dv="score", within="condition", subject="participant", effsize="ng2")
        pg.mixed_anova(scale_scores, dv="score", within="condition", subject="participant", between="order")
        for method in ("bonf", "holm"):
            pairs = pg.pairwise_tests(scale_scores, dv="score", within="condition", subject="participant",
                                      padjust=method, effsize="hedges")
        p_values += pairs["p-unc"].tolist()
        paired = scale_scores.pivot(index="participant", columns="condition", values="score")
        columns = list(paired.columns)
        for i, a in enumerate(columns):
            for b in columns[i + 1:]:
                pg.wilcoxon(paired[a], paired[b])
    pg.multicomp(p_values, method="bonf")
    pg.multicomp(p_values, method="holm")


def seconds(run: Callable[[], object], repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    warnings.simplefilter("ignore")  # pingouin 0.5.5 on pandas 3 is chatty; not what we measure
    data = {n: simulate_study(n, seed=0) for n in SIZES}
    ours = {n: seconds(lambda n=n: analyze_study(data[n]), repeats=3 if n <= 1_000 else 1) for n in SIZES}
    baseline = {n: seconds(lambda n=n: pingouin_baseline(data[n]), repeats=3 if n <= 1_000 else 1)
                for n in BASELINE_SIZES}
    print(json.dumps({
        "benchmark": "analysis_scaling",
        "seconds": {str(n): round(s, 3) for n, s in ours.items()},
        "pingouin_seconds": {str(n): round(s, 3) for n, s in baseline.items()},
        "ratio_pingouin_over_ours": {str(n): round(baseline[n] / ours[n], 2) for n in BASELINE_SIZES},
        "target_seconds_10000": TARGET_SECONDS,
        "meets_target": ours[10_000] < TARGET_SECONDS,
        "cpu_count": os.cpu_count(),
    }))


if __name__ == "__main__":
    main()
