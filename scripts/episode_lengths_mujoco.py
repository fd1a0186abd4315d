#!/usr/bin/env python3
"""Episode lengths under uniformly random actions, in MuJoCo (as Metamorph
runs it: filterparent on, fall height 0.5 x (rest height - 0.2 m)) and in
morphadapt (`env rollout --actions random`), 5 seeds per robot. Says whether
robots fall as fast in both simulators.

usage: episode_lengths_mujoco.py ROBOT.xml... [--bin target/release/morphadapt]
"""
import argparse

import mujoco
import numpy as np

from mj_common import FRAME_SKIP, fall_height, load_with_floor, ours_rollout

EPISODE_STEPS = 1000


def mujoco_length(path, seed):
    m = load_with_floor(path)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    mujoco.mj_forward(m, d)
    z0 = d.xpos[1][2]
    for t in range(EPISODE_STEPS):
        d.ctrl[:] = rng.uniform(-1, 1, m.nu)
        for _ in range(FRAME_SKIP):
            mujoco.mj_step(m, d)
        mujoco.mj_forward(m, d)  # xpos after mj_step is the pre-step pose
        if d.xpos[1][2] <= fall_height(z0):
            return t + 1
    return EPISODE_STEPS


def ours_length(binary, path, seed):
    r = ours_rollout(binary, path, EPISODE_STEPS, ["--actions", "random", "--seed", str(seed)])
    return r["terminated_at"] or EPISODE_STEPS


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("robots", nargs="+")
    ap.add_argument("--bin", default="target/release/morphadapt")
    ap.add_argument("--seeds", type=int, default=5)
    a = ap.parse_args()
    for f in a.robots:
        mj = [mujoco_length(f, s) for s in range(a.seeds)]
        ours = [ours_length(a.bin, f, s) for s in range(a.seeds)]
        print(f"{f.split('/')[-1][:32]:<32} mujoco {mj} ours {ours}")


if __name__ == "__main__":
    main()
