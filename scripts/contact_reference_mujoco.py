#!/usr/bin/env python3
"""MuJoCo reference trajectories of robots touching the floor, written to
tests/data/contact_reference.json (read by tests/env_contact_mujoco.rs).

Each case is a small robot file dropped onto Metamorph's floor (mj_common's
FLOOR: condim 3, friction 0.7, MuJoCo's default solref / solimp), left to
settle, then driven by a fixed action schedule that presses its limbs into
the ground, and let go. MuJoCo runs as Metamorph runs it (0.005 s, 4 steps
per 0.02 s control step, Euler, filterparent on). Stored: the files, the
actions and the torso's height and forward position after every control
step.

Usage: pip install mujoco==4.0.1; scripts/contact_reference_mujoco.py [--out PATH]
"""
import mujoco

from mj_common import FLOOR, FRAME_SKIP, reference_out, save_reference

HEAD = """<mujoco model="unimal">
  <compiler angle="degree"/>
  <option timestep=".005"><flag filterparent="enable"/></option>
  <default>
    <joint type="hinge" damping="0.2" stiffness="1" armature="0.01" limited="true"
           solimplimit="0 0.99 0.01"/>
    <geom type="capsule" condim="3" friction="0.7 0.1 0.1"/>
  </default>
  <worldbody>"""

# A torso and one limb that hangs from its side: it lands on sphere and
# capsule together, then the motor swings the limb against the ground.
SPHERE_LIMB = HEAD + """
    <body name="torso/0" pos="0 0 0.25">
      <joint name="root" type="free" limited="false" damping="0" armature="0" stiffness="0"/>
      <geom name="torso/0" type="sphere" size="0.1" density="1000"/>
      <body name="limb/1" pos="0.1 0 0">
        <joint name="limby/1" axis="0 1 0" pos="0 0 0" range="-45 45"/>
        <geom name="limb/1" fromto="0 0 0 0.3 0 0" size="0.05" density="500"/>
      </body>
    </body>
  </worldbody>
  <actuator><motor joint="limby/1" gear="{gear}" ctrlrange="-1 1" ctrllimited="true"/></actuator>
</mujoco>"""

# A torso on four legs: it stands on the capsule tips, then the legs push
# down together and let go.
TABLE = HEAD + """
    <body name="torso/0" pos="0 0 0.35">
      <joint name="root" type="free" limited="false" damping="0" armature="0" stiffness="0"/>
      <geom name="torso/0" type="sphere" size="0.1" density="1000"/>
{legs}
    </body>
  </worldbody>
  <actuator>
{motors}
  </actuator>
</mujoco>"""

LEG = """      <body name="limb/{i}" pos="{x} {y} 0">
        <joint name="limb{ax}/{i}" axis="{axis}" pos="0 0 0" range="-30 30"/>
        <geom name="limb/{i}" fromto="0 0 0 {dx} {dy} -0.25" size="0.04" density="500"/>
      </body>"""


def table(gear):
    legs, motors = [], []
    for i, (sx, sy) in enumerate([(1, 1), (-1, 1), (-1, -1), (1, -1)], start=1):
        # each leg swings outward-down about the horizontal axis across it
        axis = f"{-sy} {sx} 0"
        legs.append(
            LEG.format(i=i, x=0.07 * sx, y=0.07 * sy, ax="x", axis=axis, dx=0.12 * sx, dy=0.12 * sy)
        )
        motors.append(f'    <motor joint="limbx/{i}" gear="{gear}" ctrlrange="-1 1" ctrllimited="true"/>')
    return TABLE.format(legs="\n".join(legs), motors="\n".join(motors))


CASES = [
    ("sphere-limb", SPHERE_LIMB.format(gear=60)),
    ("table", table(60)),
    ("table-gear-150", table(150)),
]


def actions():
    """Settle, press into the ground, release, press the other way, settle.
    One value per control step, the same for every motor."""
    return [0.0] * 40 + [1.0] * 15 + [0.0] * 20 + [-0.5] * 15 + [0.0] * 20


def run(xml, acts):
    xml = xml.replace("<worldbody>", "<worldbody>" + FLOOR, 1)
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    z, x = [], []
    for a in acts:
        d.ctrl[:] = a
        for _ in range(FRAME_SKIP):
            mujoco.mj_step(m, d)
        z.append(float(d.qpos[2]))
        x.append(float(d.qpos[0]))
    return z, x


def main():
    out = reference_out("contact_reference.json", __doc__)
    acts = actions()
    cases = []
    for name, xml in CASES:
        z, x = run(xml, acts)
        cases.append({"name": name, "xml": xml, "z": z, "x": x})
        print(f"{name}: torso z at rest {z[39]:.5f} m, min {min(z):.5f}, max {max(z):.5f}; x end {x[-1]:.4f}")
    save_reference(out, acts, cases)


if __name__ == "__main__":
    main()
