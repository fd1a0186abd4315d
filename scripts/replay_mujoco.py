#!/usr/bin/env python3
"""Replays a traced episode (`morphadapt eval --trace FILE`) open loop in
MuJoCo and compares the torso path with ours.

Open loop means MuJoCo gets our action sequence, not our policy: a gait that
depends on feedback drifts apart after a while even in a perfect match, so
look at the early steps and at the speed, not at the final position alone.
A gait that moves fast in our physics but goes nowhere in MuJoCo from the
first steps on is a physics artefact the policy found.

    python3 scripts/replay_mujoco.py TRACE.json [--json]

Prints per episode: our and MuJoCo's torso x after 25, 50, 100, 200 and all
steps, the mean forward speed (m/s) over the first 100 steps, and the
number of steps MuJoCo's torso stays above Metamorph's fall height (0.5 x (initial - 0.2)).
"""
import argparse
import json
import os
import sys

import mujoco
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from mj_common import FRAME_SKIP, fall_height, load_with_floor  # noqa: E402

CONTROL_DT = 0.02
MARKS = [25, 50, 100, 200]


def replay(ep):
    model = load_with_floor(ep["file"])
    data = mujoco.MjData(model)
    mujoco.mj_resetData(model, data)
    # the same joint state after the reset as ours (hinges by name)
    for name, q, v in zip(ep["actuators"], ep["qpos0"], ep["qvel0"]):
        j = model.actuator(name).trnid[0]
        data.qpos[model.jnt_qposadr[j]] = q
        data.qvel[model.jnt_dofadr[j]] = v
    mujoco.mj_forward(model, data)
    torso = model.body("torso/0").id
    z0 = data.xpos[torso][2]
    path, alive = [], None
    for t, a in enumerate(ep["actions"]):
        # actuator order is MJCF <actuator> order, as in the trace
        data.ctrl[:] = a
        for _ in range(FRAME_SKIP):
            mujoco.mj_step(model, data)
        # mj_step leaves xpos/xquat/cvel at the pre-step state: refresh them
        mujoco.mj_forward(model, data)
        p = data.xpos[torso].copy()
        path.append(p)
        if alive is None and p[2] <= fall_height(z0):
            alive = t + 1
    return np.array(path), (alive if alive is not None else len(ep["actions"]))


def at(path, k):
    return float(path[min(k, len(path)) - 1][0]) if len(path) else float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trace")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    with open(a.trace) as f:
        eps = json.load(f)
    rows = []
    for ep in eps:
        ours = np.array(ep["torso"]) if ep["torso"] else np.zeros((0, 3))
        mj, mj_alive = replay(ep)
        x0 = ep["torso0"][0]
        n100 = min(100, len(ours), len(mj))
        row = {
            "robot": ep["robot"],
            "steps": len(ep["actions"]),
            "ours_return": ep["ret"],
            "ours_x": {str(k): at(ours, k) - x0 for k in MARKS + [len(ours)]},
            "mujoco_x": {str(k): at(mj, k) - x0 for k in MARKS + [len(mj)]},
            "ours_speed_100": (at(ours, n100) - x0) / (n100 * CONTROL_DT) if n100 else None,
            "mujoco_speed_100": (at(mj, n100) - x0) / (n100 * CONTROL_DT) if n100 else None,
            "mujoco_steps_standing": mj_alive,
        }
        rows.append(row)
    if a.json:
        print(json.dumps(rows, indent=1))
        return
    for r in rows:
        print(f"{r['robot']}: {r['steps']} steps, our return {r['ours_return']:.1f}")
        print("  step   " + "  ".join(f"{k:>8}" for k in r["ours_x"]))
        print("  ours x " + "  ".join(f"{v:8.3f}" for v in r["ours_x"].values()))
        print("  mj x   " + "  ".join(f"{v:8.3f}" for v in r["mujoco_x"].values()))
        print(
            f"  speed over the first 100 steps: ours {r['ours_speed_100']:.3f} m/s, "
            f"MuJoCo {r['mujoco_speed_100']:.3f} m/s; MuJoCo stands {r['mujoco_steps_standing']} steps"
        )


if __name__ == "__main__":
    main()
