#!/usr/bin/env python3
"""Differential test of the robot-file loader against MuJoCo's compiler.

Usage: scripts/mjcf_differential_mujoco.py [--robots DIR] [--count 1500] [--seed 0]
           [--bin target/debug/morphadapt] [--out FILE.json] [--keep DIR] [--show N]

Writes COUNT mutants of the robots in DIR (default ../shared/unimal/train), one
change each, drawn from a seeded stream, to a temporary directory (--keep DIR:
there instead, and kept). A change is one of:
  numeric attribute (any element, defaults included, comments excepted):
    negate one number / all of them, swap two numbers (the two ends of a
    range), zero one / all, NaN, huge (1e300, -1e300, 1e309), tiny (1e-300),
    collapse a pair (its two ends made equal);
  interval added: a joint's range / actuatorfrcrange or a motor's ctrlrange /
    forcerange, increasing, backwards, collapsed or 0 0, with its limited flag
    true, false, auto or unwritten (the training files carry few of these).
Each mutant is loaded with mujoco.MjModel.from_xml_path and with
`BIN morph inspect --json FILE` (one file per call: inspect fails whole on
one bad file), and the four outcomes are counted. The contract: every file
MuJoCo refuses, we refuse (exit 1, never a panic); so every file we accept
loads in MuJoCo. Exit status 1 when MuJoCo refuses a file we accept, or our
exit is not 1.

We refuse some files MuJoCo loads, by design (counted by change under
"we_refuse_mujoco_loads_by_change"):
  - NaN in any number the loader reads or checks (MuJoCo loads NaN with a
    warning);
  - a range whose flag is auto (written so, or written neither on the
    element nor on its class) and whose ends are backwards, equal or 0 0:
    MuJoCo then takes it as no limit, we as a mistake;
  - a joint axis, quat or compiled mass, inertia or world pose that is not
    finite (an attribute near 1e300), and a quat shorter than 1e-10 (MuJoCo
    refuses only a zero one);
  - an integer attribute written empty (MuJoCo keeps its default for some).
Not reached by these changes, and not mirrored: MuJoCo's schema (an unknown
attribute, or an unknown element outside the bodies, is refused there and
ignored here), keywords other than the limited flags, and allocation limits
(a texture too large to allocate).
"""
import argparse
import json
import os
import random
import re
import subprocess
import sys
import tempfile
import time

import mujoco

from mj_common import robot_files

NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")
COMMENT = re.compile(r"<!--.*?-->", re.S)
TAG = re.compile(r"<([A-Za-z_][\w.-]*)((?:\s+[\w:.-]+\s*=\s*\"[^\"]*\")*)\s*/?>")
ATTR = re.compile(r"([\w:.-]+)\s*=\s*\"([^\"]*)\"")

KINDS = ["negate_one", "negate_all", "swap", "zero_one", "zero_all", "nan", "huge", "tiny",
         "collapse"]
ADDED = {
    "joint": [("range", "limited"), ("actuatorfrcrange", "actuatorfrclimited")],
    "motor": [("ctrlrange", "ctrllimited"), ("forcerange", "forcelimited")],
}
RANGES = {"increasing": "-0.5 0.5", "backwards": "0.5 -0.5", "collapsed": "0.5 0.5",
          "zero": "0 0"}
FLAGS = ["true", "false", "auto", None]


def tags(text):
    """(tag, attrs-span start, attrs text) of every start tag outside comments."""
    hidden = [(m.start(), m.end()) for m in COMMENT.finditer(text)]
    for m in TAG.finditer(text):
        if any(a <= m.start() < b for a, b in hidden):
            continue
        yield m


def numeric_attrs(text):
    """(tag, attr, value start, value end, numbers) of every numeric attribute."""
    out = []
    for t in tags(text):
        base = t.start(2)
        for a in ATTR.finditer(t.group(2)):
            toks = a.group(2).split()
            if toks and all(NUMBER.match(x) for x in toks):
                out.append((t.group(1), a.group(1), base + a.start(2), base + a.end(2), toks))
    return out


def negate(tok):
    """The token with its sign flipped, written as it was otherwise."""
    return tok[1:] if tok.startswith("-") else "-" + tok.lstrip("+")


def mutate_numbers(rng, toks):
    """(kind, new tokens), or None when the kind leaves the value as it was."""
    kind = rng.choice(KINDS)
    v = list(toks)
    k = rng.randrange(len(v))
    if kind == "negate_one":
        nz = [i for i, x in enumerate(v) if float(x) != 0.0]
        if not nz:
            return None
        k = rng.choice(nz)
        v[k] = negate(v[k])
    elif kind == "negate_all":
        if all(float(x) == 0.0 for x in v):
            return None
        v = [negate(x) if float(x) != 0.0 else x for x in v]
    elif kind == "swap":
        pairs = [(i, j) for i in range(len(v)) for j in range(i + 1, len(v))
                 if float(v[i]) != float(v[j])]
        if not pairs:
            return None
        i, j = rng.choice(pairs)
        v[i], v[j] = v[j], v[i]
    elif kind == "zero_one":
        if float(v[k]) == 0.0:
            return None
        v[k] = "0"
    elif kind == "zero_all":
        if all(float(x) == 0.0 for x in v):
            return None
        v = ["0"] * len(v)
    elif kind == "nan":
        v[k] = "nan"
    elif kind == "huge":
        v[k] = rng.choice(["1e300", "-1e300", "1e309"])
    elif kind == "tiny":
        v[k] = "1e-300"
    elif kind == "collapse":
        if len(v) != 2 or float(v[0]) == float(v[1]):
            return None
        v[1] = v[0]
    return kind, v


def add_interval(rng, text):
    """An interval attribute and its flag set on a random joint or motor tag
    (defaults included); (description, new text)."""
    spots = [t for t in tags(text) if t.group(1) in ADDED]
    t = rng.choice(spots)
    attr, flag = rng.choice(ADDED[t.group(1)])
    shape = rng.choice(sorted(RANGES))
    lim = rng.choice(FLAGS)
    attrs = [(a.group(1), a.group(2)) for a in ATTR.finditer(t.group(2))
             if a.group(1) not in (attr, flag)]
    attrs.append((attr, RANGES[shape]))
    if lim is not None:
        attrs.append((flag, lim))
    close = "/>" if t.group(0).rstrip().endswith("/>") else ">"
    new = "<" + t.group(1) + "".join(f' {k}="{v}"' for k, v in attrs) + close
    line = text.count("\n", 0, t.start()) + 1
    desc = {"element": t.group(1), "attr": attr, "kind": f"add_{shape}",
            "flag": "unwritten" if lim is None else lim, "line": line,
            "new": RANGES[shape]}
    return desc, text[:t.start()] + new + text[t.end():]


def mutant(rng, text):
    """One change to a robot file's text: (description, new text)."""
    if rng.random() < 0.2:
        return add_interval(rng, text)
    cands = numeric_attrs(text)
    while True:
        tag, attr, a, b, toks = rng.choice(cands)
        m = mutate_numbers(rng, toks)
        if m is None:
            continue
        kind, new = m
        line = text.count("\n", 0, a) + 1
        desc = {"element": tag, "attr": attr, "kind": kind, "line": line,
                "old": " ".join(toks), "new": " ".join(new)}
        return desc, text[:a] + " ".join(new) + text[b:]


def mujoco_verdict(path):
    try:
        mujoco.MjModel.from_xml_path(path)
        return None
    except Exception as e:  # ValueError: the compiler's message
        return " ".join(str(e).split())


def ours_verdict(binary, path):
    """None when inspect loads the file, else (exit code, last stderr line)."""
    out = subprocess.run([binary, "morph", "inspect", "--json", path], capture_output=True,
                         text=True)
    if out.returncode == 0:
        return None
    lines = [x for x in out.stderr.strip().splitlines() if x.strip()]
    return out.returncode, (lines[-1] if lines else "")


def mujoco_class(msg):
    """MuJoCo's message without the element's name, id and line."""
    msg = re.sub(r"^(XML )?Error:\s*", "", msg)
    return re.split(r" Element ", msg)[0].strip()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", default=os.path.join(os.path.dirname(__file__), "..", "..",
                                                     "shared", "unimal", "train"))
    ap.add_argument("--count", type=int, default=1500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--bin", default=os.environ.get("MORPHADAPT_BIN", "target/debug/morphadapt"))
    ap.add_argument("--out", help="write the counts and the disagreements as JSON here")
    ap.add_argument("--keep", help="write the mutants here (kept) instead of a temporary directory")
    ap.add_argument("--show", type=int, default=5, help="examples printed per class")
    a = ap.parse_args()
    binary = os.path.abspath(a.bin)
    if a.out:
        a.out = os.path.abspath(a.out)
    robots = [os.path.abspath(p) for p in robot_files(a.robots)]
    if not robots:
        print(f"no robot files in {a.robots}")
        return 1
    texts = {p: open(p).read() for p in robots}
    rng = random.Random(a.seed)
    tmp = None
    if a.keep:
        out_dir = os.path.abspath(a.keep)
        os.makedirs(out_dir, exist_ok=True)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="mjcf-differential-")
        out_dir = tmp.name
    # MuJoCo writes its warnings to MUJOCO_LOG.TXT in the working directory.
    os.chdir(out_dir)
    t0 = time.time()
    rows = []
    for i in range(a.count):
        src = rng.choice(robots)
        desc, text = mutant(rng, texts[src])
        path = os.path.join(out_dir, f"{i:05d}-{os.path.basename(src)}")
        with open(path, "w") as f:
            f.write(text)
        desc.update(file=os.path.basename(path), robot=os.path.basename(src))
        mj = mujoco_verdict(path)
        ours = ours_verdict(binary, path)
        desc["mujoco"] = "loads" if mj is None else mj
        desc["ours"] = "loads" if ours is None else f"exit {ours[0]}: {ours[1]}"
        rows.append((desc, mj, ours))
    both_load = [d for d, m, o in rows if m is None and o is None]
    both_refuse = [d for d, m, o in rows if m is not None and o is not None]
    missed = [d for d, m, o in rows if m is not None and o is None]
    stricter = [d for d, m, o in rows if m is None and o is not None]
    panics = [d for d, m, o in rows if o is not None and o[0] != 1]

    def by_class(ds, key):
        c = {}
        for d in ds:
            c.setdefault(key(d), []).append(d)
        return dict(sorted(c.items(), key=lambda kv: -len(kv[1])))

    change = lambda d: f"<{d['element']}> {d['attr']} {d['kind']}" + (
        f" ({d['flag']})" if "flag" in d else "")
    summary = {
        "command": "python3 scripts/mjcf_differential_mujoco.py " + " ".join(sys.argv[1:]),
        "date": time.strftime("%Y-%m-%d"),
        "mujoco": mujoco.__version__,
        "binary": a.bin,
        "seed": a.seed,
        "files": len(rows),
        "robots": len(robots),
        "both_load": len(both_load),
        "both_refuse": len(both_refuse),
        "mujoco_refuses_we_load": len(missed),
        "we_refuse_mujoco_loads": len(stricter),
        "our_exit_not_1": len(panics),
        "seconds": round(time.time() - t0, 1),
        "mujoco_refusals_by_message": {k: len(v) for k, v in by_class(
            [d for d, m, o in rows if m is not None], lambda d: mujoco_class(d["mujoco"])).items()},
        "we_refuse_mujoco_loads_by_change": {k: len(v) for k, v in by_class(stricter, change).items()},
        "mujoco_refuses_we_load_cases": missed,
        "our_exit_not_1_cases": panics,
    }
    for title, ds in [("MuJoCo refuses, we load", missed), ("we refuse, MuJoCo loads", stricter)]:
        if not ds:
            continue
        print(f"{title}: {len(ds)}")
        for k, v in by_class(ds, change).items():
            print(f"  {len(v):4d}  {k}")
            for d in v[:a.show]:
                print(f"          {d['file']} line {d['line']}: {d.get('old', '')!r} -> "
                      f"{d['new']!r}; mujoco: {d['mujoco'][:100]}; ours: {d['ours'][-140:]}")
    print(f"{len(rows)} mutants of {len(robots)} robots (seed {a.seed}), MuJoCo "
          f"{mujoco.__version__}: both load {len(both_load)}, both refuse {len(both_refuse)}, "
          f"MuJoCo refuses and we load {len(missed)}, we refuse and MuJoCo loads "
          f"{len(stricter)}, our exit not 1 {len(panics)} ({summary['seconds']} s)")
    if a.out:
        with open(a.out + ".tmp", "w") as f:
            json.dump(summary, f, indent=1)
            f.write("\n")
        os.replace(a.out + ".tmp", a.out)
        print(f"wrote {a.out}")
    return 1 if missed or panics else 0


if __name__ == "__main__":
    sys.exit(main())
