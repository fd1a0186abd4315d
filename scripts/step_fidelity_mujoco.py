#!/usr/bin/env python3
"""One-step fidelity along a traced episode: from each state our physics
visited (`morphadapt eval --trace T.json` records the raw observations, which
hold the full state: torso pose and velocity, hinge angles and velocities),
MuJoCo takes the same action for one control step (0.005 s x 4) and its next
state is compared with ours.

Unlike an open-loop replay this does not drift: every step starts from our
state, so the error says where the two simulators' dynamics differ, along the
states a trained policy actually visits (which is where an exploited artefact
lives).

    python3 scripts/step_fidelity_mujoco.py T.json [--every 5] [--variants metamorph,parent-contacts]

Variants of the MuJoCo side: `metamorph` (as Metamorph runs it: filterparent
enabled, so a limb and its parent never collide), `parent-contacts` (the
file's own flag: parent-child contacts on), `nolimit` (metamorph with joint
limits off).
Prints per episode and variant: the RMS over steps of the hinge-velocity error
(rad/s), of the torso linear-velocity error (m/s), the mean forward torso
speed after the step in ours and in MuJoCo, and the 90th percentile of the
hinge-velocity error.
"""
import argparse
import json
import os
import sys

import mujoco
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from eval_mujoco import LIMB_FEATS, MujocoObs  # noqa: E402
from mj_common import frame_skip, load_with_floor, use_settings  # noqa: E402


def quat_rotate_inv(q, v):
    """R(q)^T v for a unit quaternion w x y z."""
    res = np.zeros(3)
    qc = np.array([q[0], -q[1], -q[2], -q[3]])
    mujoco.mju_rotVecQuat(res, np.asarray(v, dtype=np.float64), qc)
    return res


def set_state(m, d, obs_of, row, torso_x):
    """MuJoCo state from one of our raw observation rows."""
    o = np.asarray(row, dtype=np.float64)
    tok = o[0:LIMB_FEATS]
    d.qpos[0:3] = [torso_x, tok[1], tok[2]]
    q = tok[9:13] / np.linalg.norm(tok[9:13])
    d.qpos[3:7] = q
    d.qvel[0:3] = tok[3:6]
    # the free joint's angular velocity is in the body frame in MuJoCo
    d.qvel[3:6] = quat_rotate_inv(q, tok[6:9])
    for j, (at, lo, hi) in zip(obs_of.jnt, obs_of.ranges):
        d.qpos[m.jnt_qposadr[j]] = lo + o[at] * (hi - lo)
        d.qvel[m.jnt_dofadr[j]] = o[at + 1]
    d.qacc_warmstart[:] = 0
    mujoco.mj_forward(m, d)


def model_for(ep, variant):
    m = load_with_floor(ep["file"], filterparent=variant != "parent-contacts")
    if variant == "nolimit":
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_LIMIT)
    elif variant not in ("metamorph", "parent-contacts"):
        sys.exit(f"unknown variant {variant}")
    return m


def compare(ep, variant, every):
    m = model_for(ep, variant)
    d = mujoco.MjData(m)
    obs_of = MujocoObs(m, ep)
    qv_at = [at + 1 for at, _, _ in obs_of.ranges]
    xs = [ep["torso0"][0]] + [p[0] for p in ep["torso"]]
    n = min(len(ep["obs"]) - 1, len(xs) - 1)
    pos_err, qv_err, lv_err, v_ours, v_mj = [], [], [], [], []
    # what the step meets: floor contacts at its start, a limit constraint
    # active in any MuJoCo step, a hinge within 2 % of its range of a limit
    floor_contacts, limit_active, near_limit, speed = [], [], [], []
    q_at = [at for at, _, _ in obs_of.ranges]
    for t in range(0, n, every):
        set_state(m, d, obs_of, ep["obs"][t], xs[t])
        row = np.asarray(ep["obs"][t], dtype=np.float64)
        floor_contacts.append(sum(
            1 for c in d.contact[:d.ncon] if 0 in (m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2])))
        near_limit.append(bool(np.min(np.minimum(row[q_at], 1 - row[q_at])) < 0.02))
        speed.append(np.abs(row[qv_at]))
        active = False
        # the reconstruction must give back our body positions
        back = obs_of(d).reshape(12, LIMB_FEATS)
        ours_t = row.reshape(12, LIMB_FEATS)
        pos_err.append(np.abs(back[:obs_of.nbody, 0:3] - ours_t[:obs_of.nbody, 0:3]).max())
        d.ctrl[:] = ep["actions"][t]
        for _ in range(frame_skip(m)):
            mujoco.mj_step(m, d)
            active |= bool(np.any(d.efc_type[:d.nefc] == mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT))
        limit_active.append(active)
        # mj_step leaves xpos/xquat/cvel at the pre-step state: refresh them
        mujoco.mj_forward(m, d)
        mj = obs_of(d)
        ours = np.asarray(ep["obs"][t + 1], dtype=np.float64)
        qv_err.append(np.abs(mj[qv_at] - ours[qv_at]))
        lv_err.append(np.linalg.norm(mj[3:6] - ours[3:6]))
        v_ours.append((xs[t + 1] - xs[t]) / 0.02)
        v_mj.append((d.xpos[1][0] - xs[t]) / 0.02)
    qv = np.concatenate(qv_err)

    def rms_where(sel):
        e = [x for x, k in zip(qv_err, sel) if k]
        return float(np.sqrt(np.mean(np.concatenate(e) ** 2))) if e else None
    few = [c <= 2 for c in floor_contacts]
    return {
        "robot": ep["robot"],
        "variant": variant,
        "steps": len(qv_err),
        "reconstruction_max_pos_err": float(np.max(pos_err)),
        "hinge_vel_err_rms": float(np.sqrt(np.mean(qv ** 2))),
        "hinge_vel_err_p90": float(np.percentile(qv, 90)),
        "torso_vel_err_rms": float(np.sqrt(np.mean(np.square(lv_err)))),
        "speed_ours": float(np.mean(v_ours)),
        "speed_mujoco": float(np.mean(v_mj)),
        "hinge_speed_rms": float(np.sqrt(np.mean(np.concatenate(speed) ** 2))),
        "steps_limit_active": int(sum(limit_active)),
        "steps_near_limit": int(sum(near_limit)),
        "hinge_vel_err_rms_le2_floor_contacts": rms_where(few),
        "hinge_vel_err_rms_gt2_floor_contacts": rms_where([not f for f in few]),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trace")
    ap.add_argument("--every", type=int, default=5)
    ap.add_argument("--variants", default="metamorph,parent-contacts")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--mj-set", action="append", default=[], metavar="KEY=VALUE",
                    help="change one MuJoCo factor (scripts/mj_common.py lists them)")
    a = ap.parse_args()
    try:
        use_settings(a.mj_set)
    except ValueError as e:
        sys.exit(str(e))
    with open(a.trace) as f:
        eps = json.load(f)
    rows = [compare(ep, v, a.every) for ep in eps for v in a.variants.split(",")]
    if a.json:
        print(json.dumps(rows, indent=1))
        return
    for r in rows:
        print(f"{r['robot']:<14} {r['variant']:<13} steps {r['steps']:4d}  "
              f"hinge vel err rms {r['hinge_vel_err_rms']:7.3f} p90 {r['hinge_vel_err_p90']:7.3f} rad/s  "
              f"torso vel err rms {r['torso_vel_err_rms']:6.3f} m/s  "
              f"speed ours {r['speed_ours']:6.3f} mj {r['speed_mujoco']:6.3f} m/s  "
              f"limit active {r['steps_limit_active']}, hinge near a limit {r['steps_near_limit']}  "
              f"(reconstruction {r['reconstruction_max_pos_err']:.1e} m)")


if __name__ == "__main__":
    main()
