#!/usr/bin/env python3
"""MuJoCo reference trajectories of a joint limit, written to
tests/data/limit_reference.json (read by tests/env_limit_mujoco.rs).

One limb on a ±30° hinge under a torso, falling freely (no floor, so only
the hinge and its limit act between the bodies), driven by a fixed action
schedule that presses it into both limits, lets it go and pushes weakly.
Each case is a robot file with a different solreflimit / solimplimit; the
first is the UNIMAL files' "0 0.99 0.01". MuJoCo runs as Metamorph runs it
(0.005 s, 4 steps per 0.02 s control step, Euler). Stored: the files, the
actions and the hinge angle and velocity after every control step.

Usage: pip install mujoco==4.0.1; scripts/limit_reference_mujoco.py [--out PATH]
"""
import mujoco
import numpy as np

from mj_common import FRAME_SKIP, reference_out, save_reference

ROBOT = """<mujoco model="unimal">
  <compiler angle="degree"/>
  <option timestep=".005"><flag filterparent="enable"/></option>
  <worldbody>
    <body name="torso/0" pos="0 0 1">
      <joint name="root" type="free" limited="false" damping="0" armature="0" stiffness="0"/>
      <geom name="torso/0" type="sphere" size="0.1" density="1000"/>
      <body name="limb/1" pos="0 0 -0.1">
        <joint name="limbx/1" type="hinge" axis="1 0 0" pos="0 0 0" range="-30 30"
               limited="true" damping="{damping}" stiffness="1" armature="0.01"{limit}/>
        <geom name="limb/1" type="capsule" fromto="0 0 0 0 0 -0.3" size="0.05" density="500"/>
      </body>
    </body>
  </worldbody>
  <actuator><motor joint="limbx/1" gear="{gear}" ctrlrange="-1 1" ctrllimited="true"/></actuator>
</mujoco>"""

CASES = [
    ("unimal", dict(damping=0.2, gear=100, limit=' solimplimit="0 0.99 0.01"')),
    ("unimal-gear-300", dict(damping=0.2, gear=300, limit=' solimplimit="0 0.99 0.01"')),
    ("mujoco-defaults", dict(damping=0.2, gear=40, limit="")),
    (
        "soft-slow",
        dict(damping=1.0, gear=40, limit=' solreflimit="0.05 0.5" solimplimit="0.2 0.9 0.05 0.3 3"'),
    ),
]


def actions():
    """Into the upper limit, into the lower one, released, a weak push."""
    return [1.0] * 25 + [-1.0] * 25 + [0.0] * 15 + [0.3] * 25 + [-0.6] * 10


def run(xml, acts):
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    q, v = [], []
    for a in acts:
        d.ctrl[0] = a
        for _ in range(FRAME_SKIP):
            mujoco.mj_step(m, d)
        q.append(float(d.qpos[7]))
        v.append(float(d.qvel[6]))
    return q, v


def main():
    out = reference_out("limit_reference.json", __doc__)
    acts = actions()
    cases = []
    for name, c in CASES:
        xml = ROBOT.format(**c)
        q, v = run(xml, acts)
        cases.append({"name": name, "xml": xml, "q": q, "v": v})
        hi = np.deg2rad(30)
        print(f"{name}: max q past the limit {max(q) - hi:.4f} rad, min {min(q) + hi:.4f}")
    save_reference(out, acts, cases)


if __name__ == "__main__":
    main()
