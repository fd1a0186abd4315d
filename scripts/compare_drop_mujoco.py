#!/usr/bin/env python3
"""Zero-action drop: torso height after N control steps (0.02 s each) in
MuJoCo (timestep 0.005, frame_skip 4) and in morphadapt (`env rollout
--actions zero --reset-noise 0`), both from the exact rest pose (noise
would tip robots balanced on a knife edge one way or the other). Prints per-robot heights and how many are within --tol m.

usage: compare_drop_mujoco.py --robots DIR [--limit 20] [--steps 200]
       [--bin target/release/morphadapt] [--json]
"""
import argparse
import json
import sys

import mujoco

from mj_common import FRAME_SKIP, load_with_floor, ours_rollout, robot_files


def mujoco_drop(path, steps):
    model = load_with_floor(path)
    data = mujoco.MjData(model)
    torso = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "torso/0")
    for _ in range(steps * FRAME_SKIP):
        mujoco.mj_step(model, data)
    mujoco.mj_forward(model, data)  # xpos after mj_step is the pre-step pose
    return [float(v) for v in data.xpos[torso]]


def ours_drop(binary, path, steps, extra):
    args = ["--actions", "zero", "--no-terminate", "--reset-noise", "0", *extra]
    return ours_rollout(binary, path, steps, args)["torso_final"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--robots", required=True)
    ap.add_argument("--limit", type=int, default=20)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--tol", type=float, default=0.1)
    ap.add_argument("--bin", default="target/release/morphadapt")
    ap.add_argument("--extra", default="", help="extra args for env rollout (solver study)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    rows = []
    for f in robot_files(a.robots, a.limit):
        mj = mujoco_drop(f, a.steps)
        ours = ours_drop(a.bin, f, a.steps, a.extra.split())
        rows.append({"file": f, "mujoco_z": mj[2], "ours_z": ours[2], "diff": ours[2] - mj[2]})
    within = sum(abs(r["diff"]) <= a.tol for r in rows)
    summary = {"robots": len(rows), "within_tol": within, "tol": a.tol, "steps": a.steps,
               "mean_abs_diff": sum(abs(r["diff"]) for r in rows) / max(1, len(rows))}
    if a.json:
        print(json.dumps({"summary": summary, "robots": rows}))
    else:
        for r in rows:
            print(f'{r["file"].split("/")[-1]:45s} mujoco {r["mujoco_z"]:.3f} ours {r["ours_z"]:.3f} diff {r["diff"]:+.3f}')
        print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
