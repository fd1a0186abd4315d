#!/usr/bin/env python3
"""The demo's targets over several `morphadapt demo --json` outputs.

    python3 scripts/demo_targets.py docs/results/demo/*.json [--walls WALLS.json]
    python3 scripts/demo_targets.py docs/results/demo/s3/*.json --by-robot --default gen-s7-0047

Per file (one robot and seed): each method's return, and whether
- every finetuned method is at least 20 % above Zero Shot (return >=
  zs + 0.2 |zs|, so that a negative zero-shot return has a target too);
- e2e is the best, or within one std (of the best) of the best.
These are the rules of src/demo/targets.rs, which each demo prints
under its table. Prints a markdown table and how often each target holds.
With `--by-robot` the table has one row per robot, its seeds side by side
(files named ROBOT-sSEED.json; testN is test robot N), the best return of
each demo in bold: the README's table.
A demo's wall time is its JSON's `wall_s` (null when the call picked up an
earlier demo), else what `--walls` gives for the file's name, in seconds
(outputs from before `wall_s` hold only each run's wall, not the whole
demo's, which runs 2 at a time).
"""
import argparse
import json
import os
import re
import sys

E2E = "Full Model (e2e)"


def above_zero_shot(ret, zs):
    return ret >= zs + 0.2 * abs(zs)


def e2e_best(rows):
    best = max(rows, key=lambda r: r["return_mean"])
    e2e = next(r for r in rows if r["method"] == E2E)
    return e2e["return_mean"] >= best["return_mean"] - best["return_std"]


def num(x):
    """A return as the README prints it: one decimal, a true minus sign."""
    return f"{x:.1f}".replace("-", "\u2212")


def print_by_robot(methods, demos, default):
    """One row per robot: each method's returns over its seeds, "a / b"."""
    groups = {}
    for name, rows, checks, wall in demos:
        m = re.fullmatch(r"(.+)-s(\d+)\.json", name)
        if not m:
            sys.exit(f"{name}: --by-robot needs files named ROBOT-sSEED.json")
        groups.setdefault(m.group(1), []).append((int(m.group(2)), rows, checks, wall))
    head = ["robot, seeds"] + methods + ["wall"]
    print("| " + " | ".join(head) + " |")
    print("|" + " --- |" * len(head))
    for robot, runs in groups.items():
        runs.sort(key=lambda r: r[0])
        t = re.fullmatch(r"test(\d+)", robot)
        label = f"test {t.group(1)}" if t else robot + (" (default)" if robot == default else "")
        cells = [label + ", " + " / ".join(str(r[0]) for r in runs)]
        for i, method in enumerate(methods):
            vals = []
            for _, rows, checks, _ in runs:
                r = rows[i]
                v = num(r["return_mean"])
                if r["return_mean"] == max(x["return_mean"] for x in rows):
                    v = f"**{v}**"
                if method != "Zero Shot" and not checks[method]:
                    v += " ✗"
                vals.append(v)
            cells.append(" / ".join(vals))
        walls = [f"{r[3] / 60:.1f}" if r[3] is not None else "–" for r in runs]
        cells.append(" / ".join(walls) + " min")
        print("| " + " | ".join(cells) + " |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="+")
    ap.add_argument("--walls", help="JSON: {file name: demo wall seconds}")
    ap.add_argument("--by-robot", action="store_true",
                    help="one row per robot, seeds side by side (the README's table)")
    ap.add_argument("--default", metavar="ROBOT", help="the robot to mark (default) with --by-robot")
    a = ap.parse_args()
    walls = json.load(open(a.walls)) if a.walls else {}
    methods, table, held, demos = None, [], {}, []
    for path in a.files:
        try:
            d = json.load(open(path))
            rows = d["rows"]
            zs = next(r for r in rows if r["method"] == "Zero Shot")["return_mean"]
        except (OSError, ValueError, KeyError, StopIteration) as e:
            sys.exit(f"{path}: not a `demo --json` output ({e})")
        names = [r["method"] for r in rows]
        if methods is None:
            methods = names
        elif names != methods:
            sys.exit(f"{path}: methods {names} differ from {methods}")
        checks = {r["method"]: above_zero_shot(r["return_mean"], zs)
                  for r in rows if r["method"] != "Zero Shot"}
        checks["e2e best"] = e2e_best(rows)
        wall = d.get("wall_s")
        if wall is None:
            wall = walls.get(os.path.basename(path))
        if wall is not None:
            checks["<= 15 min"] = wall <= 900
        for k, v in checks.items():
            held.setdefault(k, []).append(v)
        cells = [f"{r['return_mean']:.1f}" + ("" if r["method"] == "Zero Shot" or checks[r["method"]] else " ✗")
                 for r in rows]
        demos.append((os.path.basename(path), rows, checks, wall))
        table.append([os.path.basename(path)] + cells
                     + [f"{wall / 60:.1f} min" if wall is not None else "–"]
                     + ["yes" if all(checks.values()) else "no"])
    if a.by_robot:
        print_by_robot(methods, demos, a.default)
    else:
        head = ["demo"] + methods + ["wall", "all targets"]
        print("| " + " | ".join(head) + " |")
        print("|" + " --- |" * len(head))
        for row in table:
            print("| " + " | ".join(row) + " |")
    print()
    n = len(table)
    for k, v in held.items():
        target = "e2e best or within one std" if k == "e2e best" else (
            k if k == "<= 15 min" else f"{k} >= 20 % above Zero Shot")
        print(f"- {target}: {sum(v)} of {len(v)}")
    print(f"- every target: {sum(1 for r in table if r[-1] == 'yes')} of {n}")


if __name__ == "__main__":
    main()
