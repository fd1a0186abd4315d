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
    for key, value in SETTINGS:
        _SETTERS[key](model, value)
    return model


CONTROL_DT = TIMESTEP * FRAME_SKIP


def frame_skip(model):
    """MuJoCo steps per 0.02 s control step at the model's timestep."""
    return max(1, round(CONTROL_DT / model.opt.timestep))


def _floats(n):
    def parse(v):
        xs = [float(x) for x in v.split(",")]
        if len(xs) != n:
            raise ValueError(f"{n} comma-separated numbers expected")
        return xs
    return parse


def _set_rows(field, n):
    def set_(model, v):
        getattr(model, field)[:, :n] = v
    return set_


_ENUMS = {
    "cone": (mujoco.mjtCone, "mjCONE_"),
    "integrator": (mujoco.mjtIntegrator, "mjINT_"),
}


def _enum(key):
    """(parse, set) of an `opt` field that takes one of a MuJoCo enum's names."""
    enum, prefix = _ENUMS[key]

    def parse(v):
        try:
            return int(getattr(enum, prefix + v.upper()))
        except AttributeError:
            raise ValueError(f"not a MuJoCo {key}")
    return parse, lambda m, v: setattr(m.opt, key, v)


# MuJoCo-side factors for the closed-loop study (`--mj-set KEY=VALUE`):
# each changes one thing in the model Metamorph runs, to find which of
# MuJoCo's differences from rapier a policy trained here cannot stand.
#   cone=elliptic|pyramidal   friction cone (MuJoCo's default: pyramidal)
#   impratio=F                friction-to-normal impedance ratio (default 1)
#   noslip_iterations=N       post-solve no-slip pass (default 0)
#   integrator=euler|implicitfast|implicit|rk4
#   substeps=N                N steps of 0.02/N s per control step (default 4)
#   contact_solref=T,Z        every geom's solref (default 0.02,1)
#   contact_solimp=D0,DMAX,W  every geom's solimp (default 0.9,0.95,0.001)
#   limit_solref=T,Z          every joint's solreflimit
#   limit_solimp=D0,DMAX,W    every joint's solimplimit (the files: 0,0.99,0.01)
#   friction=F                every geom's sliding friction (default 0.7)
_PARSERS = {
    "impratio": (float, lambda m, v: setattr(m.opt, "impratio", v)),
    "noslip_iterations": (int, lambda m, v: setattr(m.opt, "noslip_iterations", v)),
    "substeps": (int, lambda m, v: setattr(m.opt, "timestep", CONTROL_DT / v)),
    "contact_solref": (_floats(2), _set_rows("geom_solref", 2)),
    "contact_solimp": (_floats(3), _set_rows("geom_solimp", 3)),
    "limit_solref": (_floats(2), _set_rows("jnt_solref", 2)),
    "limit_solimp": (_floats(3), _set_rows("jnt_solimp", 3)),
    "friction": (float, lambda m, v: m.geom_friction.__setitem__((slice(None), 0), v)),
    **{k: _enum(k) for k in _ENUMS},
}
_SETTERS = {k: s for k, (_, s) in _PARSERS.items()}
SETTINGS = []


def use_settings(pairs):
    """Parses `KEY=VALUE` strings (the --mj-set flags) into the settings
    load_with_floor applies; a bad one raises ValueError naming it."""
    SETTINGS.clear()
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or key not in _PARSERS:
            raise ValueError(f"--mj-set {pair}: expected KEY=VALUE, KEY one of {sorted(_PARSERS)}")
        try:
            SETTINGS.append((key, _PARSERS[key][0](value)))
        except ValueError as e:
            raise ValueError(f"--mj-set {pair}: {e}") from None


def ours_rollout(binary, path, steps, extra=()):
    """`morphadapt env rollout` on one robot (flat task); its JSON line."""
    cmd = [binary, "env", "rollout", "--robot", path, "--task", "flat", "--steps", str(steps),
           "--json", *extra]
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"{path}: {out.stderr.strip()}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def reference_out(name, doc):
    """The --out of a script that writes a reference file for the Rust
    tests: tests/data/NAME by default."""
    import argparse

    default = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "data", name)
    ap = argparse.ArgumentParser(description=doc)
    ap.add_argument("--out", default=default)
    return ap.parse_args().out


def save_reference(path, actions, cases):
    """Writes {mujoco, control_dt, actions, cases} to path (temp file, then rename)."""
    out = {"mujoco": mujoco.__version__, "control_dt": CONTROL_DT, "actions": actions, "cases": cases}
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(out, f, indent=1)
        f.write("\n")
    os.replace(tmp, path)
    print(f"wrote {path}")
