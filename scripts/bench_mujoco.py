#!/usr/bin/env python3
"""MuJoCo speed on the same robots and random actions as `morphadapt bench
env`: timestep 0.005, frame_skip 4 (one env step = 0.02 s), one process on
one core. Prints JSON {"env_steps_per_s", "per_core", "threads": 1, ...}.

usage: bench_mujoco.py --robots DIR [--limit 20] [--steps 200]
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
    a = ap.parse_args()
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


if __name__ == "__main__":
    main()
