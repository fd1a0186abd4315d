#!/usr/bin/env python3
"""Episode lengths under uniformly random actions (or zero torque), in
MuJoCo (as Metamorph runs it: filterparent on, fall height 0.5 x (rest
height - 0.2 m)) and in morphadapt (`env rollout --actions random|zero`), 5
seeds per robot (1 with zero torque). Says whether robots fall as fast in
both simulators; `--summary` prints only how many robots fall in each.

usage: episode_lengths_mujoco.py ROBOT.xml... [--bin target/release/morphadapt]
                                 [--actions random|zero] [--summary]
"""
import argparse

import mujoco
import numpy as np

from mj_common import FRAME_SKIP, fall_height, load_with_floor, ours_rollout

EPISODE_STEPS = 1000


def mujoco_length(path, seed, actions="random"):
    m = load_with_floor(path)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    mujoco.mj_forward(m, d)
    z0 = d.xpos[1][2]
    for t in range(EPISODE_STEPS):
        d.ctrl[:] = rng.uniform(-1, 1, m.nu) if actions == "random" else 0.0
        for _ in range(FRAME_SKIP):
            mujoco.mj_step(m, d)
        mujoco.mj_forward(m, d)  # xpos after mj_step is the pre-step pose
        if d.xpos[1][2] <= fall_height(z0):
            return t + 1
    return EPISODE_STEPS


def ours_length(binary, path, seed, actions="random"):
    r = ours_rollout(binary, path, EPISODE_STEPS, ["--actions", actions, "--seed", str(seed)])
    return r["terminated_at"] or EPISODE_STEPS


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("robots", nargs="+")
    ap.add_argument("--bin", default="target/release/morphadapt")
    ap.add_argument("--seeds", type=int, default=None, help="5 (random), 1 (zero)")
    ap.add_argument("--actions", choices=["random", "zero"], default="random")
    ap.add_argument("--summary", action="store_true")
    a = ap.parse_args()
    seeds = a.seeds or (5 if a.actions == "random" else 1)
    falls = [0, 0, 0]  # MuJoCo, ours, both agree (fall or stand) on every seed
    for f in a.robots:
        mj = [mujoco_length(f, s, a.actions) for s in range(seeds)]
        ours = [ours_length(a.bin, f, s, a.actions) for s in range(seeds)]
        falls[0] += any(x < EPISODE_STEPS for x in mj)
        falls[1] += any(x < EPISODE_STEPS for x in ours)
        falls[2] += all((x < EPISODE_STEPS) == (y < EPISODE_STEPS) for x, y in zip(mj, ours))
        if not a.summary:
            print(f"{f.split('/')[-1][:32]:<32} mujoco {mj} ours {ours}")
    print(f"{len(a.robots)} robots: {falls[0]} fall in MuJoCo, {falls[1]} in ours; "
          f"the two agree (fall or stand, every seed) on {falls[2]}")


if __name__ == "__main__":
    main()
