#!/usr/bin/env python3
"""MuJoCo speed on the same robots and random actions as `morphadapt bench
env`: timestep 0.005, frame_skip 4 (one env step = 0.02 s), one process on
one core. Prints JSON {"env_steps_per_s", "per_core", "threads": 1, ...}.

usage: bench_mujoco.py --robots DIR [--limit 20] [--steps 200] [--overshoot]

--overshoot: instead of timing, hold every control at +1, then at -1, for
--steps control steps from the rest pose and print how far the hinges pass
their ranges (fraction of the range), as `morphadapt bench env --overshoot`.
"""
import argparse
import json
import time

import mujoco
import numpy as np

from mj_common import FRAME_SKIP, load_with_floor, robot_files


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--robots", required=True)
    ap.add_argument("--limit", type=int, default=20)
    ap.add_argument("--steps", type=int, default=200, help="env steps per robot")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--overshoot", action="store_true")
    a = ap.parse_args()
    if a.overshoot:
        return overshoot(a)
    rng = np.random.default_rng(a.seed)
    envs = []
    for f in robot_files(a.robots, a.limit):
        m = load_with_floor(f)
        envs.append((m, mujoco.MjData(m)))
    total = 0
    elapsed = 0.0
    cpu = 0.0
    for m, d in envs:
        init_h = None
        torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "torso/0")
        acts = rng.uniform(-1.0, 1.0, size=(a.steps, m.nu))
        t0 = time.perf_counter()
        c0 = time.process_time()
        for s in range(a.steps):
            d.ctrl[:] = acts[s]
            for _ in range(FRAME_SKIP):
                mujoco.mj_step(m, d)
            # the per-step work an env does besides physics: read the torso
            if init_h is None:
                init_h = d.xpos[torso][2]
        elapsed += time.perf_counter() - t0
        cpu += time.process_time() - c0
        total += a.steps
    sps = total / elapsed
    # per_core uses CPU time so a loaded machine doesn't count against it.
    print(json.dumps({"env_steps_per_s": sps, "per_core": total / cpu, "threads": 1,
                      "wall_s": elapsed, "cpu_s": cpu,
                      "robots": len(envs), "env_steps": total,
                      "mujoco": mujoco.__version__}))


def overshoot(a):
    per_robot = []
    for f in robot_files(a.robots, a.limit):
        m = load_with_floor(f)
        hinges = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
                  and m.jnt_limited[j]]
        worst = 0.0
        for sign in (1.0, -1.0):
            d = mujoco.MjData(m)
            d.ctrl[:] = sign
            for _ in range(a.steps * FRAME_SKIP):
                mujoco.mj_step(m, d)
                for j in hinges:
                    lo, hi = m.jnt_range[j]
                    q = (d.qpos[m.jnt_qposadr[j]] - lo) / (hi - lo)
                    worst = max(worst, q - 1.0, -q)
        per_robot.append(float(worst))
    s = sorted(per_robot)
    print(json.dumps({"robots": len(s), "steps": a.steps, "max_overshoot": s[-1],
                      "median_robot_overshoot": s[len(s) // 2],
                      "robots_over_5pct": int(sum(x > 0.05 for x in s)),
                      "robots_over_10pct": int(sum(x > 0.10 for x in s)),
                      "per_robot": per_robot}))


if __name__ == "__main__":
    main()
