#!/usr/bin/env python3
"""The README's "Results" figures from a sweep's report and runs: per method
group (its best configuration, as the report chooses it) the mean final
return over robots, on how many robots its mean is above Zero Shot's and on
how many it is so at p < 0.01 (the report's †), the paper's mean over the
same robots beside it; then how often, per (robot, seed), each method
clears Zero Shot of the same robot and seed by 20 % (the demo's target);
then every prefix configuration against Zero Shot, robot by robot (the
paper's prefix findings: sensitivity to init and layer, and whether
pretrained tokens keep the zero-shot floor), with the study's test of the
two seed samples (`morphadapt stats compare`).

    python3 scripts/results_summary.py docs/results/repro-flat \
        [--report DIR/report] [--paper ../shared/paper/tables.md] \
        [--bin target/release/morphadapt]

Reads only committed files: REPORT/tables.json and DIR/runs/*/result.json.
"""
import argparse
import glob
import json
import os
import re
import subprocess
import sys

# the paper's row names for the study's group names
PAPER_NAMES = {"Full Model": "Full Model", "Layer 2": "Layer 4", "Lora": "Lora",
               "Decoder Only": "Decoder Only", "Embedding": "Embeding",
               "Input Adapter": "Input Adapt", "Prefix": "Prefix", "Scratch": "Scratch",
               "Zero Shot": "Zero Shot"}


def paper_means(path, task):
    """Mean over robots of each row of the paper's table for `task`."""
    if not path or not os.path.exists(path):
        return {}
    text = open(path).read()
    m = re.search(rf"^## {task}\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    out = {}
    for line in (m.group(1) if m else "").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 7 or cells[0] in ("method", "---"):
            continue
        vals = [float(re.match(r"-?[\d.]+", c).group()) for c in cells[1:7]]
        out[cells[0]] = mean(vals)
    return out


def mean(v):
    return sum(v) / len(v)


def clears(x, zs):
    """x at least 20 % above zs (for a negative zs: 20 % of |zs| above it)."""
    return x >= zs + 0.2 * abs(zs)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep")
    ap.add_argument("--report")
    ap.add_argument("--bin", default=os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                                  "..", "target", "release", "morphadapt"))
    ap.add_argument("--paper", default=os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                                    "..", "..", "shared", "paper", "tables.md"))
    a = ap.parse_args()
    report = a.report or os.path.join(a.sweep, "report")
    tpath = os.path.join(report, "tables.json")
    if not os.path.exists(tpath):
        sys.exit(f"{tpath}: missing (morphadapt report {a.sweep} --out {report})")
    t = json.load(open(tpath))
    results = {}
    for f in glob.glob(os.path.join(a.sweep, "runs", "*", "result.json")):
        r = json.load(open(f))
        results[r["id"]] = r
    print(f"{t['runs_with_results']} of {t['runs_planned']} runs")
    for task in t["tasks"]:
        name = task["task"]
        paper = paper_means(a.paper, name)
        rows = [r for r in t["rows"] if r["task"] == name]
        robots = task["robots"]
        zs = {r["robot"]: r["mean"] for r in rows if r["group"] == "Zero Shot"}
        cfg = {c["group"]: c for c in t["configurations"] if c.get("best") and c.get("task", name) == name}
        print(f"\n| group (best configuration) | trainable % | mean return | robots above Zero Shot (p < 0.01) | paper |")
        print("| --- | --- | --- | --- | --- |")
        groups = []
        for r in rows:
            if r["group"] not in groups:
                groups.append(r["group"])
        for g in groups:
            gr = [r for r in rows if r["group"] == g]
            if len(gr) < len(robots):
                print(f"| {g} | | ({len(gr)} of {len(robots)} robots so far) | | |")
                continue
            avg = mean([r["mean"] for r in gr])
            above = sum(1 for r in gr if r["mean"] > zs.get(r["robot"], float("inf")))
            sig = sum(1 for r in gr if r["p_vs_zero_shot"] is not None and r["p_vs_zero_shot"] < 0.01
                      and r["mean"] > zs[r["robot"]])
            c = cfg.get(g, {})
            pct = c.get("trainable_percent")
            pm = paper.get(PAPER_NAMES.get(g, g))
            zs_row = g == "Zero Shot"
            label = c.get("label", g)
            print(f"| {g if label == g else f'{g} ({label})'} | {'' if pct is None else f'{pct:.2f}'} | {avg:.1f} | "
                  f"{'–' if zs_row else f'{above} ({sig})'} | "
                  f"{'' if pm is None else f'{pm:.0f}'} |")
        # the demo's target, per (robot, seed), for every configuration
        zs_of = {(r["robot"], r["seed"]): r["final_return_mean"] for r in results.values()
                 if r["task"] == name and r["group"] == "Zero Shot"}
        print(f"\n| configuration | (robot, seed) pairs | ≥ 20 % above Zero Shot | best of the configurations |")
        print("| --- | --- | --- | --- |")
        by_method, first = {}, {}
        for r in results.values():
            if r["task"] == name and r["group"] != "Zero Shot" and (r["robot"], r["seed"]) in zs_of:
                by_method.setdefault(r["method"], {})[(r["robot"], r["seed"])] = r["final_return_mean"]
                first[r["method"]] = min(first.get(r["method"], r["index"]), r["index"])
        best = {}
        for m, d in by_method.items():
            for k, v in d.items():
                if k not in best or v > best[k][1]:
                    best[k] = (m, v)
        for m in sorted(by_method, key=first.get):  # in plan order
            d = by_method[m]
            ok = sum(1 for k, v in d.items() if clears(v, zs_of[k]))
            top = sum(1 for k in d if best[k][0] == m)
            print(f"| {m} | {len(d)} | {ok} | {top} |")
        prefix_findings(a.bin, [r for r in results.values() if r["task"] == name])


def compare(binary, a, b):
    """The study's p-value of samples a against b (Shapiro–Wilk, then Welch
    or Mann–Whitney), from morphadapt's own `stats compare`."""
    out = subprocess.run([binary, "stats", "compare", "--a", ",".join(map(repr, a)),
                          "--b", ",".join(map(repr, b)), "--json"],
                         check=True, capture_output=True, text=True).stdout
    return json.loads(out)["p"]


def prefix_findings(binary, results):
    """Per prefix configuration: the mean over robots, on how many robots its
    seed mean is above Zero Shot's, the smallest difference, and the
    smallest p-value against Zero Shot over the robots."""
    seeds = {}
    for r in results:
        seeds.setdefault((r["method"], r["robot"]), []).append(r["final_return_mean"])
    zs = {rob: v for (m, rob), v in seeds.items() if m == "Zero Shot"}
    prefixes = sorted({r["method"] for r in results if r["options"].get("method") == "prefix"},
                      key=lambda m: min(r["index"] for r in results if r["method"] == m))
    if not prefixes or not zs:
        return
    print("\n| prefix configuration | mean return | robots above Zero Shot | "
          "smallest difference (robot) | smallest p against Zero Shot |")
    print("| --- | --- | --- | --- | --- |")
    for m in prefixes:
        rob = sorted(rb for (mm, rb) in seeds if mm == m and rb in zs)
        if len(rob) < len(zs):
            print(f"| {m} | ({len(rob)} of {len(zs)} robots so far) | | | |")
            continue
        diffs = {rb: mean(seeds[(m, rb)]) - mean(zs[rb]) for rb in rob}
        worst = min(diffs, key=diffs.get)
        ps = [compare(binary, seeds[(m, rb)], zs[rb]) for rb in rob]
        print(f"| {m} | {mean([mean(seeds[(m, rb)]) for rb in rob]):.1f} | "
              f"{sum(1 for d in diffs.values() if d > 0)} of {len(rob)} | "
              f"{diffs[worst]:+.1f} ({worst}) | {min(ps):.3f} |")


if __name__ == "__main__":
    main()
