#!/usr/bin/env python3
"""The physics fidelity benchmark against MuJoCo 4 as Metamorph runs it
(robot file + floor, filterparent enabled, 0.005 s x 4).

Parts (--parts, comma-separated; default all but speed):
  closed    trained policies closed loop: per (policy, robot) the mean
            return over --episodes episodes here (`morphadapt eval`) and in
            MuJoCo (the float64 PyTorch build of the checkpoint's model,
            scripts/eval_mujoco.py), and the share kept in MuJoCo;
  zeroshot  the same for each policy on the robots of the other runs
            (a base evaluated on robots it was not trained on);
  onestep   from every --every'th state of one traced episode per
            (policy, robot) here, one control step in MuJoCo with the same
            action (scripts/step_fidelity_mujoco.py): hinge-velocity and
            torso-velocity error;
  drops     zero-action torso height after 200 control steps from the rest
            pose on the --drop-robots (default the 100 training robots):
            how many end within 0.1 m of MuJoCo;
  overshoot joint-limit overshoot under full torque +-1 for 50 steps, median
            and worst robot (`bench env --overshoot` vs bench_mujoco.py);
  speed     env steps per CPU-second on the first 20 training robots,
            `bench env` (1 thread) and bench_mujoco.py in the same run;
  inertia   each actuated hinge's diag(M^-1) at the rest pose, armature
            included, rapier's multibody (`env rollout --json`) against
            MuJoCo's (mj_fullM) on the --drop-robots.

The policies are the run directories under --policies (what
scripts/fidelity_policies.sh trains); our side runs in each checkpoint's own
physics unless --physics / --physics-set say otherwise (then the same
changes go to drops, overshoot and speed, which have no checkpoint).

    python3 scripts/fidelity_mujoco.py --policies DIR --bin BIN --out OUT.json \
        [--md OUT.md] [--parts closed,onestep] [--physics fast] \
        [--physics-set substeps=2 ...] [--episodes 4] [--cache DIR]
        [--mj-set cone=elliptic ...]   (closed, zeroshot, onestep: a MuJoCo-side factor)

Summary figures: `kept_mean` is the mean over (policy, robot) pairs of
MuJoCo's mean return / ours, each capped at 1 (a policy cannot keep more
than all of its return; `kept_mean_uncapped` leaves the cap off);
`kept_min_robot` is the lowest robot's mean over its policies (capped).
"""
import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from mj_common import robot_files, use_settings  # noqa: E402

SHARED = os.path.normpath(os.path.join(HERE, "..", "..", "shared", "unimal"))
DEFAULT_PARTS = "closed,zeroshot,onestep,drops,overshoot"


def sh(cmd):
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: {out.stderr.strip()}")
    return out.stdout


def physics_flags(a):
    f = []
    if a.physics:
        f += ["--physics", a.physics]
    for s in a.physics_set:
        f += ["--physics-set", s]
    return f


def runs_of(policies):
    """Run directories (those with a final checkpoint), sorted by name."""
    rs = []
    for name in sorted(os.listdir(policies)):
        d = os.path.join(policies, name)
        if os.path.isfile(os.path.join(d, "checkpoints", "final.safetensors")):
            rs.append(d)
    if not rs:
        sys.exit(f"{policies}: no run directory with checkpoints/final.safetensors")
    return rs


def run_robots(run):
    """The run's robot files: robots.json's entries {"path", "sha256"} are
    relative to the run directory; an old record's absolute strings are
    used as they are."""
    with open(os.path.join(run, "robots.json")) as f:
        entries = json.load(f)
    return [e if isinstance(e, str) else os.path.normpath(os.path.join(os.path.abspath(run), e["path"]))
            for e in entries]


def command_line():
    """This command as run, absolute paths in it made relative to the
    working directory (the record names no machine's directories)."""
    return " ".join(os.path.relpath(x) if os.path.isabs(x) else x for x in sys.argv)


def ours_eval(a, run, robots, episodes):
    cmd = [a.bin, "eval", "--checkpoint", run, "--episodes", str(episodes), "--json",
           "--device", "cpu", "--seed", str(a.seed), *physics_flags(a)]
    if robots:
        cmd += ["--robots", *robots]
    rep = json.loads(sh(cmd))
    return {r["robot"]: r for r in rep["robots"]}


def ours_trace(a, run, robots, path):
    cmd = [a.bin, "eval", "--checkpoint", run, "--trace", path, "--device", "cpu",
           "--seed", str(a.seed), *physics_flags(a)]
    if robots:
        cmd += ["--robots", *robots]
    sh(cmd)
    with open(path) as f:
        return json.load(f)


def mujoco_closed_loop(ckpt, eps, episodes, seed):
    import torch  # noqa: F401  (the policy runs in PyTorch)
    from eval_mujoco import episode, load_normaliser
    from torch_metamorph import load_torch_model
    policy, _ = load_torch_model(ckpt)
    norm = load_normaliser(ckpt)
    rng = np.random.default_rng(seed)
    out = {}
    for ep in eps:
        runs = [episode(ep, policy, norm, rng, k == 0) for k in range(episodes)]
        rets = [r[0] for r in runs]
        out[ep["robot"]] = {
            "mujoco_mean": float(np.mean(rets)),
            "mujoco_std": float(np.std(rets)),
            "mujoco_lengths": [r[1] for r in runs],
            "obs0_max_abs_diff": runs[0][2],
        }
    return out


def traced(a, runs, tmp, zeroshot):
    """Per run: the robots it is evaluated on (its own, or with `zeroshot`
    those of the other runs) and one traced episode per robot here."""
    out = []
    all_robots = {r: run_robots(r) for r in runs}
    for run in runs:
        own = all_robots[run]
        if zeroshot:
            robots = sorted({f for r in runs if r != run for f in all_robots[r]} - set(own))
            if not robots:
                continue
        else:
            robots = own
        tr = os.path.join(tmp, f"{os.path.basename(run)}-{'zs' if zeroshot else 'own'}.json")
        out.append((run, robots, tr, ours_trace(a, run, robots, tr)))
    return out


def closed_loop_rows(a, traces):
    """One row per (policy, robot): ours and MuJoCo's mean return."""
    rows = []
    for run, robots, tr, eps in traces:
        ours = ours_eval(a, run, robots, a.episodes)
        ck = os.path.join(run, "checkpoints", "final.safetensors")
        mj = mujoco_closed_loop(ck, eps, a.episodes, a.seed)
        for ep in eps:
            o = ours[ep["robot"]]["mean_return"]
            m = mj[ep["robot"]]["mujoco_mean"]
            rows.append({
                "policy": os.path.basename(run),
                "robot": ep["robot"],
                "split": "holdout" if "/holdout/" in ep["file"] else "train",
                "ours_mean": o,
                "ours_std": ours[ep["robot"]]["std_return"],
                "ours_traced": ep["ret"],
                **mj[ep["robot"]],
                "kept": m / o if o > 0 else None,
            })
    return rows


def summarise_closed(rows):
    ks = [r["kept"] for r in rows if r["kept"] is not None]
    if not ks:
        return {}
    capped = [min(k, 1.0) for k in ks]
    per_robot = {}
    for r in rows:
        if r["kept"] is not None:
            per_robot.setdefault(r["robot"], []).append(min(r["kept"], 1.0))
    robot_means = {k: float(np.mean(v)) for k, v in per_robot.items()}
    worst = min(robot_means, key=robot_means.get)
    return {
        "pairs": len(ks),
        "pairs_without_ratio": len(rows) - len(ks),
        "kept_mean": float(np.mean(capped)),
        "kept_mean_uncapped": float(np.mean(ks)),
        "kept_median": float(np.median(capped)),
        "kept_min_robot": robot_means[worst],
        "worst_robot": worst,
        "robots_below_half": sum(v < 0.5 for v in robot_means.values()),
        "per_robot": robot_means,
        "ours_mean_return": float(np.mean([r["ours_mean"] for r in rows])),
        "mujoco_mean_return": float(np.mean([r["mujoco_mean"] for r in rows])),
    }


def onestep(traces, every):
    from step_fidelity_mujoco import compare
    out = []
    for run, _, _, eps in traces:
        for ep in eps:
            if len(ep["obs"]) < 2:
                continue
            c = compare(ep, "metamorph", every)
            c["policy"] = os.path.basename(run)
            out.append(c)
    if not out:
        return {"episodes": []}
    w = np.array([c["steps"] for c in out], dtype=float)
    return {
        "episodes": out,
        "hinge_vel_err_rms": float(np.sqrt(np.sum(w * np.square([c["hinge_vel_err_rms"] for c in out])) / w.sum())),
        "torso_vel_err_rms": float(np.sqrt(np.sum(w * np.square([c["torso_vel_err_rms"] for c in out])) / w.sum())),
        "steps": int(w.sum()),
    }


def cached(cache, name, fn):
    if cache:
        p = os.path.join(cache, name)
        if os.path.exists(p):
            with open(p) as f:
                return json.load(f)
    v = fn()
    if cache:
        os.makedirs(cache, exist_ok=True)
        with open(p, "w") as f:
            json.dump(v, f)
    return v


def drops(a):
    from compare_drop_mujoco import mujoco_drop, ours_drop
    files = robot_files(a.drop_robots, a.drop_limit)
    mj = cached(a.cache, f"mujoco_drops_{a.drop_limit}.json",
                lambda: {f: mujoco_drop(f, 200)[2] for f in files})
    rows = []
    for f in files:
        z = ours_drop(a.bin, f, 200, physics_flags(a))[2]
        rows.append({"robot": os.path.basename(f)[:-4], "mujoco_z": mj[f], "ours_z": z,
                     "diff": z - mj[f]})
    return {"robots": len(rows), "within_0.1m": sum(abs(r["diff"]) <= 0.1 for r in rows),
            "mean_abs_diff": float(np.mean([abs(r["diff"]) for r in rows])), "per_robot": rows}


def overshoot(a):
    mj = cached(a.cache, f"mujoco_overshoot_{a.drop_limit}.json", lambda: json.loads(sh([
        sys.executable, os.path.join(HERE, "bench_mujoco.py"), "--robots", a.drop_robots,
        "--limit", str(a.drop_limit), "--overshoot", "--steps", "50"])))
    ours = json.loads(sh([a.bin, "bench", "env", "--robots", a.drop_robots, "--limit",
                          str(a.drop_limit), "--overshoot", "--steps", "50", *physics_flags(a)]))
    return {
        "ours_median": ours["median_robot_overshoot"], "ours_max": ours["max_overshoot"],
        "mujoco_median": mj["median_robot_overshoot"], "mujoco_max": mj["max_overshoot"],
        "ours_per_robot": ours["per_robot"], "mujoco_per_robot": mj["per_robot"],
    }


def inertia(a):
    import mujoco
    worst, n, cut = 0.0, 0, []
    for f in robot_files(a.drop_robots, a.drop_limit):
        ours = json.loads(sh([a.bin, "env", "rollout", "--robot", f, "--steps", "0", "--json"]))
        m = mujoco.MjModel.from_xml_path(f)
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        inv = np.zeros((m.nv, m.nv))
        mujoco.mj_solveM(m, d, inv, np.eye(m.nv))
        inv = np.diag(inv)
        for k, (x, c) in enumerate(zip(ours["inv_inertia"], ours["inv_inertia_cut"])):
            mj = inv[m.jnt_dofadr[m.actuator_trnid[k][0]]]
            worst = max(worst, abs(x - mj) / mj)
            cut.append(c / mj)
            n += 1
    return {"hinges": n, "max_rel_diff": worst,
            "cut_over_mujoco_median": float(np.median(cut)), "cut_over_mujoco_max": float(np.max(cut))}


def speed(a):
    ours = json.loads(sh([a.bin, "bench", "env", "--robots", a.drop_robots, "--limit", "20",
                          "--threads", "1", "--steps", "200", "--json", *physics_flags(a)]))
    mj = json.loads(sh([sys.executable, os.path.join(HERE, "bench_mujoco.py"), "--robots",
                        a.drop_robots, "--limit", "20", "--steps", "200"]))
    ours_rate = ours["per_cpu_s"] or ours["per_core"]
    return {"ours_per_cpu_s": ours_rate, "mujoco_per_cpu_s": mj["per_core"],
            "ratio": ours_rate / mj["per_core"], "params": ours["params"]}


def markdown(res):
    L = [f"# Fidelity against MuJoCo {res['mujoco']}", "",
         f"{res['date']}, {res['machine']}; load average at the start {res['load_avg']}; "
         f"physics flags: `{' '.join(res['physics_flags']) or '(each checkpoint its own)'}`", "",
         "```", res["command"], "```", ""]
    for part, title in (("closed", "Trained policies closed loop"),
                        ("zeroshot", "Zero-shot (policies on robots they were not trained on)")):
        if part not in res:
            continue
        s = res[part]["summary"]
        L += [f"## {title}", ""]
        if s:
            L += [f"kept in MuJoCo: mean {100 * s['kept_mean']:.1f} % (uncapped "
                  f"{100 * s['kept_mean_uncapped']:.1f} %), lowest robot {s['worst_robot']} "
                  f"{100 * s['kept_min_robot']:.1f} %, robots below 50 %: {s['robots_below_half']}; "
                  f"mean return ours {s['ours_mean_return']:.1f}, MuJoCo {s['mujoco_mean_return']:.1f}", ""]
        L += ["| policy | robot | split | ours | MuJoCo | kept | MuJoCo lengths |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
        for r in res[part]["rows"]:
            k = "—" if r["kept"] is None else f"{100 * r['kept']:.0f} %"
            L.append(f"| {r['policy']} | {r['robot']} | {r['split']} | {r['ours_mean']:.1f} ± "
                     f"{r['ours_std']:.1f} | {r['mujoco_mean']:.1f} ± {r['mujoco_std']:.1f} | {k} | "
                     f"{r['mujoco_lengths']} |")
        L.append("")
    if "onestep" in res and res["onestep"].get("episodes"):
        o = res["onestep"]
        L += ["## One-step error from visited states", "",
              f"{o['steps']} steps: hinge velocity {o['hinge_vel_err_rms']:.3f} rad/s RMS, torso "
              f"velocity {o['torso_vel_err_rms']:.3f} m/s RMS", ""]
    if "drops" in res:
        d = res["drops"]
        L += ["## Zero-action drops", "",
              f"{d['within_0.1m']} / {d['robots']} within 0.1 m of MuJoCo (mean |diff| "
              f"{d['mean_abs_diff']:.3f} m)", ""]
    if "overshoot" in res:
        v = res["overshoot"]
        L += ["## Joint-limit overshoot (full torque ±1, 50 steps)", "",
              f"ours median {100 * v['ours_median']:.1f} % / worst {100 * v['ours_max']:.1f} %; "
              f"MuJoCo {100 * v['mujoco_median']:.1f} % / {100 * v['mujoco_max']:.1f} %", ""]
    if "inertia" in res:
        v = res["inertia"]
        L += ["## Joint inertia (diag M⁻¹ at rest, armature included)", "",
              f"{v['hinges']} hinges, largest relative difference to MuJoCo {v['max_rel_diff']:.1e}; "
              f"the speculative cut's factor ÷ MuJoCo's: median {v['cut_over_mujoco_median']:.2f}, "
              f"largest {v['cut_over_mujoco_max']:.2f}", ""]
    if "speed" in res:
        v = res["speed"]
        L += ["## Speed (first 20 training robots, 1 thread, per CPU-second)", "",
              f"ours {v['ours_per_cpu_s']:.0f}, MuJoCo {v['mujoco_per_cpu_s']:.0f} env steps/s: "
              f"{v['ratio']:.2f}×", ""]
    return "\n".join(L)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policies", help="directory of run directories (fidelity_policies.sh)")
    ap.add_argument("--bin", default="target/release/morphadapt")
    ap.add_argument("--out", required=True)
    ap.add_argument("--md")
    ap.add_argument("--parts", default=DEFAULT_PARTS)
    ap.add_argument("--physics")
    ap.add_argument("--physics-set", action="append", default=[])
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--every", type=int, default=5)
    ap.add_argument("--drop-robots", default=os.path.join(SHARED, "train"))
    ap.add_argument("--drop-limit", type=int, default=100)
    ap.add_argument("--cache", help="keep MuJoCo's drop and overshoot figures here")
    ap.add_argument("--mj-set", action="append", default=[], metavar="KEY=VALUE",
                    help="closed, zeroshot, onestep: change one MuJoCo factor (scripts/mj_common.py)")
    a = ap.parse_args()
    parts = a.parts.split(",")
    unknown = set(parts) - set(DEFAULT_PARTS.split(",") + ["speed", "inertia"])
    if unknown:
        sys.exit(f"--parts: unknown {sorted(unknown)}")
    if a.mj_set and set(parts) - {"closed", "zeroshot", "onestep"}:
        sys.exit("--mj-set applies to the closed, zeroshot and onestep parts only")
    try:
        use_settings(a.mj_set)
    except ValueError as e:
        sys.exit(str(e))
    import mujoco
    res = {
        "date": datetime.date.today().isoformat(),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs",
        "load_avg": os.getloadavg()[0],
        "command": command_line(),
        "mujoco": mujoco.__version__,
        "physics_flags": physics_flags(a),
        "mj_set": a.mj_set,
    }
    t0 = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        if {"closed", "onestep", "zeroshot"} & set(parts):
            if not a.policies:
                sys.exit("--policies is needed for closed, zeroshot and onestep")
            runs = runs_of(a.policies)
            res["policies"] = [os.path.basename(r) for r in runs]
            if {"closed", "onestep"} & set(parts):
                own = traced(a, runs, tmp, zeroshot=False)
            if "closed" in parts:
                rows = closed_loop_rows(a, own)
                res["closed"] = {"rows": rows, "summary": summarise_closed(rows)}
            if "onestep" in parts:
                res["onestep"] = onestep(own, a.every)
            if "zeroshot" in parts:
                zs = closed_loop_rows(a, traced(a, runs, tmp, zeroshot=True))
                res["zeroshot"] = {"rows": zs, "summary": summarise_closed(zs)}
        if "drops" in parts:
            res["drops"] = drops(a)
        if "overshoot" in parts:
            res["overshoot"] = overshoot(a)
        if "speed" in parts:
            res["speed"] = speed(a)
        if "inertia" in parts:
            res["inertia"] = inertia(a)
    res["wall_s"] = time.time() - t0
    with open(a.out, "w") as f:
        json.dump(res, f, indent=1)
    md = markdown(res)
    if a.md:
        with open(a.md, "w") as f:
            f.write(md + "\n")
    print(md)


if __name__ == "__main__":
    main()
