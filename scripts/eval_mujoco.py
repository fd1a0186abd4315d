#!/usr/bin/env python3
"""Evaluates a checkpoint's policy closed loop in MuJoCo: the cross-simulator
check of what our rapier physics taught it.

A policy that walks in rapier but not in MuJoCo has found something in our
physics that MuJoCo (Metamorph's simulator) does not have. The episodes to
check come from a trace (`morphadapt eval --checkpoint C --trace T.json`):
it names the robot files and carries our raw observation after the reset,
from which this script takes the static features (morphology) and against
which it checks its own MuJoCo observation (printed as `obs0 diff`).

The policy is the float64 PyTorch build of Metamorph's model in
scripts/torch_metamorph.py, loaded from the checkpoint, with the
checkpoint's observation normaliser; actions at the mean, as `eval`.
The task is flat: reward torso dx / 0.02 s, the episode ends when the torso
falls to Metamorph's threshold (0.5 x (rest height - 0.2 m floor offset))
or after 1000 steps. MuJoCo as Metamorph runs it (filterparent enabled).

    python3 scripts/eval_mujoco.py --checkpoint C.safetensors --trace T.json \
        [--episodes 4] [--seed 0] [--json] [--mj-set cone=elliptic ...]
"""
import argparse
import json
import os
import struct
import sys

import mujoco
import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import load_file

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from mj_common import CONTROL_DT, fall_height, frame_skip, load_with_floor, use_settings  # noqa: E402
from torch_metamorph import load_torch_model  # noqa: E402

EPISODE_STEPS = 1000
FALL_RATIO = 0.5
RESET_NOISE = 5e-3
LIMB_FEATS = 52
F_JOINT = 30
JOINT_FEATS = 11
EPS = 1e-8


def load_normaliser(path):
    t = load_file(path)
    with safe_open(path, "pt") as f:
        meta = f.metadata() or {}
    state = json.loads(meta["morphadapt.ppo_state"])
    clip = struct.unpack("<d", struct.pack("<Q", state["obs_clip"]))[0]
    mean = t["obs_rms.mean"].double().numpy()
    var = t["obs_rms.var"].double().numpy()
    return lambda x: np.clip((x - mean) / np.sqrt(var + EPS), -clip, clip)


class MujocoObs:
    """Metamorph's 12 x 52 limb tokens (src/sim/observation.rs) from MuJoCo."""

    def __init__(self, model, ep):
        self.m = model
        self.statics = np.array(ep["obs0"], dtype=np.float64)
        self.slots = ep["actuator_slot"]
        self.nbody = int(round(sum(1 - x for x in ep["obs_padding_mask"])))
        self.jnt = [model.actuator(n).trnid[0] for n in ep["actuators"]]
        self.ranges = []
        for slot in self.slots:
            at = (slot // 2) * LIMB_FEATS + F_JOINT + (slot % 2) * JOINT_FEATS
            self.ranges.append((at, self.statics[at + 5], self.statics[at + 6]))

    def __call__(self, d):
        o = self.statics.copy()
        res = np.zeros(6)
        tx = d.xpos[1][0]
        for b in range(self.nbody):
            bid = b + 1  # body 0 is the world
            tok = o[b * LIMB_FEATS:(b + 1) * LIMB_FEATS]
            p = d.xpos[bid]
            tok[0:3] = [p[0] - tx, p[1], p[2]]
            # velocity of the body's centre of mass, world orientation
            mujoco.mj_objectVelocity(self.m, d, mujoco.mjtObj.mjOBJ_BODY, bid, res, 0)
            tok[3:6] = res[3:6]
            tok[6:9] = res[0:3]
            tok[9:13] = d.xquat[bid]
        for j, (at, lo, hi) in zip(self.jnt, self.ranges):
            q = d.qpos[self.m.jnt_qposadr[j]]
            o[at] = (q - lo) / (hi - lo) if hi > lo else 0.0
            o[at + 1] = d.qvel[self.m.jnt_dofadr[j]]
        return o


def episode(ep, policy, norm, rng, first):
    model = load_with_floor(ep["file"])
    skip = frame_skip(model)
    d = mujoco.MjData(model)
    mujoco.mj_resetData(model, d)
    obs_of = MujocoObs(model, ep)
    n = len(ep["actuators"])
    if first:
        q0, v0 = ep["qpos0"], ep["qvel0"]
    else:
        q0 = rng.uniform(-RESET_NOISE, RESET_NOISE, n)
        v0 = rng.uniform(-RESET_NOISE, RESET_NOISE, n)
    for j, q, v in zip(obs_of.jnt, q0, v0):
        d.qpos[model.jnt_qposadr[j]] = q
        d.qvel[model.jnt_dofadr[j]] = v
    mujoco.mj_forward(model, d)
    z0 = d.xpos[1][2]
    obs = obs_of(d)
    diff0 = float(np.abs(obs - obs_of.statics).max()) if first else None
    om = torch.tensor([ep["obs_padding_mask"]], dtype=torch.float64)
    am = torch.tensor([ep["act_padding_mask"]], dtype=torch.float64)
    ret, x = 0.0, d.xpos[1][0]
    for t in range(EPISODE_STEPS):
        with torch.no_grad():
            mu, _, _ = policy(torch.tensor(norm(obs))[None], om, am, None)
        mu = mu[0].numpy()
        d.ctrl[:] = [np.clip(mu[s], -1, 1) for s in obs_of.slots]
        for _ in range(skip):
            mujoco.mj_step(model, d)
        # mj_step leaves xpos/xquat/cvel at the pre-step state: refresh them
        mujoco.mj_forward(model, d)
        nx = d.xpos[1][0]
        ret += (nx - x) / CONTROL_DT
        x = nx
        if d.xpos[1][2] <= fall_height(z0, FALL_RATIO) or not np.isfinite(d.qpos).all():
            return ret, t + 1, diff0
        obs = obs_of(d)
    return ret, EPISODE_STEPS, diff0


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--trace", required=True)
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--mj-set", action="append", default=[], metavar="KEY=VALUE",
                    help="change one MuJoCo factor (scripts/mj_common.py lists them)")
    a = ap.parse_args()
    try:
        use_settings(a.mj_set)
    except ValueError as e:
        sys.exit(str(e))
    policy, c = load_torch_model(a.checkpoint)
    if c["hfield_dims"]:
        sys.exit(f"{a.checkpoint}: a terrain-task policy; this script runs the flat task only")
    norm = load_normaliser(a.checkpoint)
    with open(a.trace) as f:
        eps = json.load(f)
    rng = np.random.default_rng(a.seed)
    rows = []
    for ep in eps:
        if ep["task"] != "flat":
            sys.exit(f"{a.trace}: episode of {ep['robot']} is task {ep['task']}; flat only")
        runs = [episode(ep, policy, norm, rng, k == 0) for k in range(a.episodes)]
        rets = np.array([r[0] for r in runs])
        rows.append({
            "robot": ep["robot"],
            "ours_traced_return": ep["ret"],
            "mujoco_mean_return": float(rets.mean()),
            "mujoco_std_return": float(rets.std()),
            "mujoco_lengths": [r[1] for r in runs],
            "obs0_max_abs_diff": runs[0][2],
        })
    if a.json:
        print(json.dumps(rows, indent=1))
        return
    for r in rows:
        print(f"{r['robot']}: ours (traced episode) {r['ours_traced_return']:.1f}; "
              f"MuJoCo closed loop {r['mujoco_mean_return']:.1f} ± {r['mujoco_std_return']:.1f} "
              f"(lengths {r['mujoco_lengths']}); obs0 diff {r['obs0_max_abs_diff']:.2e}")
    print(f"mean: MuJoCo {np.mean([r['mujoco_mean_return'] for r in rows]):.1f}")


if __name__ == "__main__":
    main()
