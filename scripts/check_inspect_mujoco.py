#!/usr/bin/env python3
"""Compare `morphadapt morph inspect` with what MuJoCo compiles from the same files.

Usage: scripts/check_inspect_mujoco.py [--bin PATH] [--tol 1e-9] FILE_OR_DIR...

A directory stands for its *.xml files (or DIR/xml/*.xml). For each file it
runs `inspect --json` (the summary) and `inspect --json --full` (the whole
compiled morphology), loads the file with mujoco.MjModel, runs mj_forward at
qpos0 and compares:
  summary: num_limbs (nbody-2), dof (nu), total_mass, per body mass
           (body_mass), pos (xpos), parent, joint axis (jnt_axis), range
           (jnt_range, degrees), gear (actuator_gear)
  full:    body_pos/quat, ipos/iquat, inertia, geom size/pos/quat/friction,
           jnt_pos, jnt_range (radians), damping, stiffness, armature,
           world quat (xquat)
Prints one line per failing file and a pass/fail summary; exits 1 on any
failure.
"""
import argparse
import glob
import json
import os
import subprocess
import sys

import mujoco
import numpy as np


def expand(paths):
    files = []
    for p in paths:
        if os.path.isdir(p):
            sub = os.path.join(p, "xml")
            d = sub if os.path.isdir(sub) else p
            files += sorted(glob.glob(os.path.join(d, "*.xml")))
        else:
            files.append(p)
    return files


def inspect(binary, files, full):
    args = [binary, "morph", "inspect", "--json"] + (["--full"] if full else []) + files
    out = subprocess.run(args, capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(out.stderr.strip())
    return json.loads(out.stdout)


def compare(summary, full, path, tol):
    """Returns a list of mismatch descriptions (empty when all agree)."""
    errs = []
    m = mujoco.MjModel.from_xml_path(path)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)

    def close(what, ours, theirs):
        a, b = np.asarray(ours, dtype=float), np.asarray(theirs, dtype=float)
        if a.shape != b.shape or not np.allclose(a, b, rtol=0, atol=tol):
            errs.append(f"{what}: ours {a.tolist()} mujoco {b.tolist()}")

    nbody = m.nbody - 1  # without the world body
    if summary["num_limbs"] != nbody - 1:
        errs.append(f"num_limbs {summary['num_limbs']} vs {nbody - 1}")
    if summary["dof"] != m.nu:
        errs.append(f"dof {summary['dof']} vs {m.nu}")
    close("total_mass", summary["total_mass"], m.body_mass[1:].sum())
    if len(summary["limbs"]) != nbody:
        errs.append(f"{len(summary['limbs'])} limbs listed, mujoco has {nbody} bodies")
        return errs
    for i, (limb, body) in enumerate(zip(summary["limbs"], full["bodies"])):
        b = i + 1
        name = m.body(b).name
        if limb["name"] != name:
            errs.append(f"body {i} name {limb['name']} vs {name}")
            continue
        parent = m.body_parentid[b] - 1
        if (limb["parent"] if limb["parent"] is not None else -1) != parent:
            errs.append(f"{name} parent {limb['parent']} vs {parent}")
        close(f"{name} mass", limb["mass"], m.body_mass[b])
        close(f"{name} pos", limb["pos"], d.xpos[b])
        close(f"{name} body_pos", body["pos"], m.body_pos[b])
        close(f"{name} body_quat", body["quat"], m.body_quat[b])
        close(f"{name} xquat", body["world_quat"], d.xquat[b])
        close(f"{name} ipos", body["ipos"], m.body_ipos[b])
        close(f"{name} iquat", body["iquat"], m.body_iquat[b])
        close(f"{name} inertia", body["inertia"], m.body_inertia[b])
        g = m.body_geomadr[b]
        if m.body_geomnum[b] != 1:
            errs.append(f"{name}: mujoco has {m.body_geomnum[b]} geoms")
            continue
        geom = body["geom"]
        close(f"{name} geom radius", geom["radius"], m.geom_size[g][0])
        if geom["kind"] == "capsule":
            close(f"{name} geom half_length", geom["half_length"], m.geom_size[g][1])
        close(f"{name} geom_pos", geom["pos"], m.geom_pos[g])
        close(f"{name} geom_quat", geom["quat"], m.geom_quat[g])
        close(f"{name} friction", geom["friction"], m.geom_friction[g])
        # Hinge joints of this body (the torso's free joint is not listed).
        jadr, jnum = m.body_jntadr[b], m.body_jntnum[b]
        hinges = [j for j in range(jadr, jadr + jnum) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
        if len(hinges) != len(limb["joints"]):
            errs.append(f"{name}: {len(limb['joints'])} joints vs {len(hinges)}")
            continue
        for js, jf, j in zip(limb["joints"], body["joints"], hinges):
            jn = m.joint(j).name
            if js["name"] != jn:
                errs.append(f"{name} joint {js['name']} vs {jn}")
                continue
            close(f"{jn} axis", js["axis"], m.jnt_axis[j])
            close(f"{jn} range_deg", js["range_deg"], np.degrees(m.jnt_range[j]))
            close(f"{jn} range_rad", jf["range_rad"], m.jnt_range[j])
            close(f"{jn} jnt_pos", jf["pos"], m.jnt_pos[j])
            dof = m.jnt_dofadr[j]
            close(f"{jn} damping", jf["damping"], m.dof_damping[dof])
            close(f"{jn} armature", jf["armature"], m.dof_armature[dof])
            close(f"{jn} stiffness", jf["stiffness"], m.jnt_stiffness[j])
            acts = [a for a in range(m.nu) if m.actuator_trnid[a][0] == j]
            gear = m.actuator_gear[acts[0]][0] if acts else 0.0
            close(f"{jn} gear", js["gear"], gear)
    return errs


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("paths", nargs="+")
    ap.add_argument("--bin", default=os.environ.get("MORPHADAPT_BIN", "target/debug/morphadapt"))
    ap.add_argument("--tol", type=float, default=1e-9)
    ap.add_argument("--chunk", type=int, default=50, help="files per inspect call")
    a = ap.parse_args()
    files = expand(a.paths)
    if not files:
        print("no files")
        return 1
    failed = 0
    for start in range(0, len(files), a.chunk):
        chunk = files[start:start + a.chunk]
        summaries = inspect(a.bin, chunk, False)
        fulls = inspect(a.bin, chunk, True)
        for path, s, f in zip(chunk, summaries, fulls):
            try:
                errs = compare(s, f, path, a.tol)
            except Exception as e:  # a file mujoco refuses counts as a failure
                errs = [f"mujoco: {e}"]
            if errs:
                failed += 1
                print(f"FAIL {path}: {len(errs)} mismatches; first: {errs[0]}")
    print(f"{len(files) - failed}/{len(files)} files match MuJoCo {mujoco.__version__} "
          f"(tolerance {a.tol:g}); {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
