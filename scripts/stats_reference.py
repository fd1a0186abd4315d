#!/usr/bin/env python3
"""Reference values for src/stats, computed with scipy and rliable, written to
tests/data/stats_reference.json (read by tests/stats_reference.rs).

Samples come from fixed seeds and are stored with the values, so the Rust
test reads the very inputs used here. Bootstrap intervals come from rliable's
numpy resampling and can only be matched to Monte Carlo error; the test
states its tolerance.

Usage: pip install scipy rliable; scripts/stats_reference.py [--out PATH]
"""
import argparse
import json
import os

import numpy as np
import rliable
import scipy
import scipy.stats as st
from rliable import library as rly
from rliable import metrics

REPS = 50000
ALPHA_NORMAL = 0.05


def f(x):
    """Plain float; NaN becomes None (JSON null), an infinity "inf" or "-inf"."""
    x = float(x)
    if np.isnan(x):
        return None
    if np.isinf(x):
        return "inf" if x > 0 else "-inf"
    return x


def shapiro(x):
    if len(x) < 3:
        return None
    r = st.shapiro(x)
    return {"W": f(r.statistic), "p": f(r.pvalue)}


def mann_whitney(x, y, **kw):
    r = st.mannwhitneyu(x, y, alternative="two-sided", use_continuity=True, **kw)
    return {"U": f(r.statistic), "p": f(r.pvalue)}


def compare_case(name, a, b):
    a, b = [float(v) for v in a], [float(v) for v in b]
    sa, sb = shapiro(a), shapiro(b)
    with np.errstate(all="ignore"):
        w = st.ttest_ind(a, b, equal_var=False)
    mw = mann_whitney(a, b, method="auto")
    pooled = np.concatenate([a, b])
    ties = len(np.unique(pooled)) < len(pooled)
    # scipy's 'auto' rule, restated to record which method it took.
    mw["method"] = "asymptotic" if (len(a) > 8 and len(b) > 8) or ties else "exact"
    mw_forced = {"asymptotic": mann_whitney(a, b, method="asymptotic")}
    if not ties:
        mw_forced["exact"] = mann_whitney(a, b, method="exact")
    # Without continuity correction, for the test to show it would notice.
    mw_forced["asymptotic_no_continuity"] = {
        "p": f(st.mannwhitneyu(a, b, alternative="two-sided", use_continuity=False,
                               method="asymptotic").pvalue)}
    normal = all(s is not None and s["p"] > ALPHA_NORMAL and np.std(x) > 0
                 for s, x in ((sa, a), (sb, b)))
    chosen = "T" if normal else "M"
    return {
        "name": name, "a": a, "b": b,
        "expected": {
            "n_a": len(a), "n_b": len(b),
            "mean_a": f(np.mean(a)), "std_a": f(np.std(a)),
            "mean_b": f(np.mean(b)), "std_b": f(np.std(b)),
            "shapiro_a": sa, "shapiro_b": sb,
            "welch": {"t": f(w.statistic), "p": f(w.pvalue)},
            "mann_whitney": mw,
            "chosen": chosen,
            "p": f(w.pvalue) if chosen == "T" else mw["p"],
        },
        "mann_whitney_methods": mw_forced,
    }


def compare_cases():
    g = np.random.default_rng(20250101)
    r = lambda k, loc=0.0, sd=1.0: list(np.round(g.normal(loc, sd, k), 6))
    cases = [
        ("n3_vs_n3", [1.2, 3.4, 2.2], [4.1, 5.0, 6.3]),
        ("n3_skewed", [1.0, 1.1, 9.0], [0.5, 2.5, 4.5]),
        ("n4_vs_n5", r(4), r(5, 1.0)),
        ("n5_vs_n6", r(5), r(6, 0.5)),
        ("n7_vs_n8", r(7), r(8, 2.0)),
        ("n8_vs_n8_separated", r(8), r(8, 10.0)),
        ("n6_ties_vs_n5", [1.0, 2.0, 2.0, 3.0, 4.0, 4.0], [2.0, 5.0, 6.0, 6.0, 7.0]),
        ("n3_ties_vs_n4", [1.0, 1.0, 2.0], [2.0, 3.0, 3.0, 5.0]),
        ("n2_vs_n4", [0.3, 0.9], [1.0, 1.7, 2.2, 2.9]),
        ("n1_vs_n5", [0.5], [0.1, 0.9, 1.3, 2.0, 2.4]),
        ("n8_vs_n30", r(8, 0.4), r(30)),
        ("n11_vs_n12", r(11), r(12, 0.8)),
        ("n20_vs_n25_normal", r(20, 5.0, 2.0), r(25, 6.0, 1.5)),
        ("equal_samples", [0.2, 0.5, 0.9, 1.4, 2.0], [0.2, 0.5, 0.9, 1.4, 2.0]),
        ("zero_variance_a", [3.0, 3.0, 3.0, 3.0, 3.0], [2.0, 2.5, 3.5, 4.0, 4.5]),
        ("both_constant_equal", [1.0, 1.0, 1.0, 1.0], [1.0, 1.0, 1.0]),
        ("both_constant_different", [1.0, 1.0, 1.0], [2.0, 2.0, 2.0, 2.0]),
        ("exponential_n15_vs_n15", list(np.round(g.exponential(1.0, 15), 6)),
         list(np.round(g.exponential(2.0, 15), 6))),
        ("lognormal_n30_vs_n40", list(np.round(g.lognormal(0.0, 1.0, 30), 6)),
         list(np.round(g.lognormal(0.3, 1.0, 40), 6))),
        ("bimodal_n24_vs_normal_n24",
         list(np.round(np.concatenate([g.normal(-3, 0.5, 12), g.normal(3, 0.5, 12)]), 6)), r(24)),
        ("integer_ties_n50_vs_n60", [float(v) for v in g.integers(0, 6, 50)],
         [float(v) for v in g.integers(1, 7, 60)]),
        ("n9_vs_n10_no_ties", r(9), r(10, 0.7)),
    ]
    return [compare_case(*c) for c in cases]


def shapiro_cases():
    """Shapiro–Wilk alone over the sizes where AS R94 changes branch."""
    g = np.random.default_rng(7)
    out = []
    for n in [3, 4, 5, 6, 7, 11, 12, 20, 50, 200, 1000]:
        for kind, x in (("normal", g.normal(0, 1, n)), ("exponential", g.exponential(1, n)),
                        ("uniform", g.uniform(0, 1, n))):
            x = [float(v) for v in np.round(x, 8)]
            out.append({"name": f"{kind}_n{n}", "x": x, "expected": shapiro(x)})
    # W below the n <= 11 fit: p is the floor value 1e-19.
    x = [0.0] * 9 + [1.0, 100.0]
    out.append({"name": "extreme_n11", "x": x, "expected": shapiro(x)})
    return out


def aggregate_case(name, score_dict, taus, seed):
    score_dict = {k: np.asarray(v, dtype=np.float64) for k, v in score_dict.items()}
    estimates = lambda x: np.array([metrics.aggregate_iqm(x), metrics.aggregate_mean(x),
                                    metrics.aggregate_median(x), metrics.aggregate_optimality_gap(x)])
    np.random.seed(seed)  # rliable's resampling draws from numpy's global generator
    points, cis = rly.get_interval_estimates(score_dict, estimates, reps=REPS)
    # A second, independently seeded bootstrap: how far two honest runs differ.
    np.random.seed(seed + 1)
    _, cis2 = rly.get_interval_estimates(score_dict, estimates, reps=REPS)
    profiles = {k: [f(v) for v in rly.score_distributions(s, taus)] for k, s in score_dict.items()}
    expected, rerun = {}, {}
    keys = ["iqm", "mean", "median", "optimality_gap"]
    for k in score_dict:
        expected[k] = {}
        for i, key in enumerate(keys):
            expected[k][key] = f(points[k][i])
            expected[k][key + "_ci"] = [f(cis[k][0, i]), f(cis[k][1, i])]
        rerun[k] = {key + "_ci": [f(cis2[k][0, i]), f(cis2[k][1, i])] for i, key in enumerate(keys)}
    poi = {f"{a}>{b}": f(metrics.probability_of_improvement(score_dict[a], score_dict[b]))
           for a in sorted(score_dict) for b in sorted(score_dict) if a != b}
    return {
        "name": name, "reps": REPS,
        "scores": {k: v.tolist() for k, v in score_dict.items()},
        "expected": expected,
        "probability_of_improvement": poi,
        "rliable_rerun": rerun,
        "profile_taus": list(taus),
        "profiles": profiles,
    }


def aggregate_cases():
    g = np.random.default_rng(42)
    # Tasks at very different levels, so resampling across tasks would show.
    level = np.array([0.1, 0.4, 0.7, 0.9, 1.1])

    def method(runs, shift, sd):
        return np.round(level[None, :] + shift + g.normal(0, sd, (runs, len(level))), 3)

    three = {"A": method(10, 0.0, 0.15), "B": method(10, 0.05, 0.2), "C": method(7, -0.1, 0.1)}
    # Coarse scores: ties within and across methods, an even number of tasks.
    coarse = {"X": np.round(g.uniform(0, 1.2, (6, 4)), 1), "Y": np.round(g.uniform(0.2, 1.4, (8, 4)), 1)}
    taus = np.linspace(0.0, 1.4, 15)
    return [aggregate_case("three_methods_5_tasks", three, taus, 0),
            aggregate_case("coarse_ties_4_tasks", coarse, taus, 10)]


def main():
    ap = argparse.ArgumentParser()
    here = os.path.dirname(os.path.abspath(__file__))
    ap.add_argument("--out", default=os.path.join(here, "..", "tests", "data", "stats_reference.json"))
    args = ap.parse_args()
    doc = {
        "generated_by": "scripts/stats_reference.py",
        "versions": {"numpy": np.__version__, "scipy": scipy.__version__,
                     "rliable": getattr(rliable, "__version__", "1.2.0")},
        "compare": compare_cases(),
        "shapiro": shapiro_cases(),
        "aggregate": aggregate_cases(),
    }
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    tmp = args.out + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(doc, fh, indent=1, allow_nan=False)
        fh.write("\n")
    os.replace(tmp, args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
