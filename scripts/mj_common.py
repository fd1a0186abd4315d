"""Shared MuJoCo helpers for the comparison scripts: a UNIMAL file plus the
flat floor Metamorph's template adds (the robot files have it commented out)."""
import glob
import os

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


def load_with_floor(xml_path):
    with open(xml_path) as f:
        xml = f.read()
    if "<worldbody>" not in xml:
        raise ValueError(f"{xml_path}: no <worldbody>")
    xml = xml.replace("<worldbody>", "<worldbody>" + FLOOR, 1)
    model = mujoco.MjModel.from_xml_string(xml)
    model.opt.timestep = TIMESTEP
    return model
