#!/usr/bin/env python3
"""Features a base never saw vary, and what they do to its zero-shot return.

The observation normaliser keeps a mean and variance per (limb slot,
feature) over the base's training robots. A feature that never varied in a
slot (variance 0) normalises any other value to +-10 (the clip) on a new
robot. This script:

    unseen_features.py count BASE.safetensors ROBOT.xml...
        per robot, how many of its static token features (body and joint
        geometry, mass, gear: observation.rs 13..30 and each joint slot's
        2..11) land at the clip, computed with MuJoCo from the robot file;
    unseen_features.py mask BASE.safetensors OUT.safetensors [FLOOR]
        a copy of BASE whose normaliser maps every feature with a training
        variance below FLOOR (1e-6) to 0 (its variance set to 1e12), for
        `morphadapt eval`.
"""
import json
import struct
import sys

import numpy as np

SLOTS, FEATS, CLIP = 12, 52, 10.0
STATIC = list(range(13, 30)) + [30 + 11 * s + k for s in (0, 1) for k in range(2, 11)]


def static_tokens(xml):
    """[12, 52] tokens with the static features filled (observation.rs)."""
    import mujoco

    m = mujoco.MjModel.from_xml_path(xml)
    t = np.zeros((SLOTS, FEATS))
    for b in range(1, m.nbody):
        row = t[b - 1]
        row[13:16], row[16:19], row[19:23] = m.body_pos[b], m.body_ipos[b], m.body_iquat[b]
        geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == b]
        if geoms:
            g = geoms[0]
            row[23:27] = m.geom_quat[g]
            row[28] = m.geom_size[g][0]
            row[29] = m.geom_size[g][1] if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE else 0.0
        row[27] = m.body_mass[b]
        hinges = [j for j in range(m.njnt)
                  if m.jnt_bodyid[j] == b and m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
        slots, rest = {}, []
        for j in hinges:
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or ""
            if "limbx" in name:
                slots[0] = j
            elif "limby" in name:
                slots[1] = j
            else:
                rest.append(j)
        for j in rest:
            free = [s for s in (0, 1) if s not in slots]
            if free:
                slots[free[0]] = j
        for s, j in slots.items():
            o = 30 + 11 * s
            row[o + 2:o + 5], row[o + 5:o + 7], row[o + 7:o + 10] = m.jnt_pos[j], m.jnt_range[j], m.jnt_axis[j]
            act = [a for a in range(m.nu) if m.actuator_trnid[a, 0] == j]
            row[o + 10] = m.actuator_gear[act[0], 0] if act else 0.0
    return t, m.nbody - 1


def load_norm(path):
    """The normaliser's f64 mean and variance, from the checkpoint's PPO state."""
    from safetensors import safe_open

    with safe_open(path, "np") as f:
        meta = f.metadata()
    state = json.loads(meta["morphadapt.ppo_state"])
    vals = [struct.unpack("<d", struct.pack("<Q", b))[0] for b in state["obs_rms"]]
    n = (len(vals) - 1) // 2
    return meta, state, vals, n


def count(base, robots):
    _, _, vals, n = load_norm(base)
    mean = np.array(vals[1:1 + n]).reshape(SLOTS, FEATS)
    var = np.array(vals[1 + n:]).reshape(SLOTS, FEATS)
    for xml in robots:
        t, limbs = static_tokens(xml)
        z = ((t - mean) / np.sqrt(var + 1e-8))[:limbs][:, STATIC]
        print(f"{xml}: {limbs} limbs, {(np.abs(z) >= CLIP).sum()} of {z.size} static features at the clip")


def mask(base, out, floor):
    from safetensors.numpy import load_file, save_file

    meta, state, vals, n = load_norm(base)
    hit = 0
    for i in range(1 + n, 1 + 2 * n):
        if vals[i] < floor:
            vals[i], hit = 1e12, hit + 1
    state["obs_rms"] = [struct.unpack("<Q", struct.pack("<d", v))[0] for v in vals]
    meta["morphadapt.ppo_state"] = json.dumps(state, separators=(",", ":"))
    tensors = load_file(base)
    var = tensors["obs_rms.var"].copy()
    var[var < floor] = 1e12
    tensors["obs_rms.var"] = var
    save_file(tensors, out, metadata=meta)
    print(f"{out}: {hit} of {n} features masked")


if __name__ == "__main__":
    if len(sys.argv) >= 4 and sys.argv[1] == "count":
        count(sys.argv[2], sys.argv[3:])
    elif len(sys.argv) in (4, 5) and sys.argv[1] == "mask":
        mask(sys.argv[2], sys.argv[3], float(sys.argv[4]) if len(sys.argv) == 5 else 1e-6)
    else:
        sys.exit(__doc__)
