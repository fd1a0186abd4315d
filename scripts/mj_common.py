"""Shared MuJoCo helpers for the comparison scripts: a UNIMAL file plus the
flat floor Metamorph's template adds (the robot files have it commented out)."""
import glob
import json
import os
import subprocess

import mujoco

FLOOR = '<geom name="floor" type="plane" pos="0 0 0" size="100 100 1" condim="3" friction="0.7 0.1 0.1"/>'
TIMESTEP = 0.005
FRAME_SKIP = 4


def robot_files(path, limit=None):
    """Robot files of a directory (its xml/ subdirectory if present), in file-name order."""
    if os.path.isfile(path):
        return [path]
    d = os.path.join(path, "xml") if os.path.isdir(os.path.join(path, "xml")) else path
    files = sorted(glob.glob(os.path.join(d, "*.xml")))
    return files[:limit] if limit else files


# Metamorph's `cfg.TERRAIN.FLOOR_OFFSET`: its fall threshold is
# STAND_HEIGHT_RATIO x (torso rest height - FLOOR_OFFSET) (Agent.modify_xml_step).
FLOOR_OFFSET = 0.2


def fall_height(z0, ratio=0.5):
    """Metamorph's fall threshold for a torso that starts at height z0."""
    return ratio * (z0 - FLOOR_OFFSET)


def load_with_floor(xml_path, filterparent=True):
    """The robot as Metamorph simulates it: its loader re-enables filterparent
    (metamorph/envs/modules/agent.py, modify_xml_attributes, with
    cfg.XML.FILTER_PARENT = "enable"), which the files disable, so a limb and
    its parent never collide. filterparent=False keeps the file's flag."""
    with open(xml_path) as f:
        xml = f.read()
    if "<worldbody>" not in xml:
        raise ValueError(f"{xml_path}: no <worldbody>")
    xml = xml.replace("<worldbody>", "<worldbody>" + FLOOR, 1)
    model = mujoco.MjModel.from_xml_string(xml)
    model.opt.timestep = TIMESTEP
    if filterparent:
        model.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_FILTERPARENT)
    return model


def ours_rollout(binary, path, steps, extra=()):
    """`morphadapt env rollout` on one robot (flat task); its JSON line."""
    cmd = [binary, "env", "rollout", "--robot", path, "--task", "flat", "--steps", str(steps),
           "--json", *extra]
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"{path}: {out.stderr.strip()}")
    return json.loads(out.stdout.strip().splitlines()[-1])
