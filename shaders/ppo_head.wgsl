// Metamorph's PPO loss head, fused with its gradient wrt mu and val (one
// invocation per sample), and the Gaussian log-density used by rollouts.
// The batch means are taken afterwards by reduce.wgsl's `ppo_scalars`.
//
// logp = sum_valid -1/2 ((a - mu) / std)^2 - ln std - 1/2 ln 2 pi
// pi_loss = -mean(min(ratio adv, clip(ratio, 1 +- eps) adv)), ratio = exp(logp - logp_old)
// val_loss = 1/2 mean(max((val - ret)^2, (v_clip - ret)^2)), v_clip = val_old + clip(val - val_old, +-eps_v)
// Ties of min/max split the gradient in half and clamp passes it on its
// closed interval, as PyTorch's autograd does.

struct Params {
    b: u32,
    a: u32,
    sigma: f32,
    clip_eps: f32,
    value_clip_eps: f32,
    value_coef: f32,
    _p0: u32,
    _p1: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> mu: array<f32>;
@group(0) @binding(2) var<storage, read> act: array<f32>;
@group(0) @binding(3) var<storage, read> act_mask: array<f32>;
// [B]
@group(0) @binding(4) var<storage, read_write> logp: array<f32>;
// [5 B]: val | logp_old | val_old | ret | adv
@group(0) @binding(5) var<storage, read_write> packed: array<f32>;
@group(0) @binding(6) var<storage, read_write> dmu: array<f32>;
@group(0) @binding(7) var<storage, read_write> dval: array<f32>;
// [B, 3]: min(surr1, surr2), max(vl1, vl2), logp_old - logp
@group(0) @binding(8) var<storage, read_write> terms: array<f32>;

const HALF_LN_2PI: f32 = 0.9189385332046727;

fn sample_logp(i: u32) -> f32 {
    let c = log(p.sigma) + HALF_LN_2PI;
    var s = 0.0;
    for (var j = i * p.a; j < (i + 1u) * p.a; j++) {
        if (act_mask[j] < 0.5) {
            let z = (act[j] - mu[j]) / p.sigma;
            s += -0.5 * z * z - c;
        }
    }
    return s;
}

// d min(x, y) / dx with PyTorch's tie rule
fn dmin(x: f32, y: f32) -> f32 {
    if (x < y) {
        return 1.0;
    }
    if (x > y) {
        return 0.0;
    }
    return 0.5;
}

@compute @workgroup_size(64)
fn gaussian_logp(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    if (i < p.b) {
        logp[i] = sample_logp(i);
    }
}

@compute @workgroup_size(64)
fn head(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    if (i >= p.b) {
        return;
    }
    let inv_b = 1.0 / f32(max(p.b, 1u));
    let v = packed[i];
    let lp_old = packed[p.b + i];
    let vo = packed[2u * p.b + i];
    let r = packed[3u * p.b + i];
    let adv = packed[4u * p.b + i];
    let lp = sample_logp(i);
    logp[i] = lp;

    let ratio = exp(lp - lp_old);
    let lo = 1.0 - p.clip_eps;
    let hi = 1.0 + p.clip_eps;
    let clipped = min(max(ratio, lo), hi);
    let s1 = ratio * adv;
    let s2 = clipped * adv;
    let in_clip = select(0.0, 1.0, ratio >= lo && ratio <= hi);
    let dsurr = dmin(s1, s2) * adv + dmin(s2, s1) * adv * in_clip;
    let dlogp = -inv_b * dsurr * ratio;
    let inv_var = 1.0 / (p.sigma * p.sigma);
    for (var j = i * p.a; j < (i + 1u) * p.a; j++) {
        dmu[j] = select(0.0, dlogp * (act[j] - mu[j]) * inv_var, act_mask[j] < 0.5);
    }

    let delta = v - vo;
    let v_clip = vo + min(max(delta, -p.value_clip_eps), p.value_clip_eps);
    let l1 = (v - r) * (v - r);
    let l2 = (v_clip - r) * (v_clip - r);
    let d_in = select(0.0, 1.0, delta >= -p.value_clip_eps && delta <= p.value_clip_eps);
    let dl = dmin(-l1, -l2) * 2.0 * (v - r) + dmin(-l2, -l1) * 2.0 * (v_clip - r) * d_in;
    dval[i] = p.value_coef * 0.5 * inv_b * dl;

    terms[i * 3u] = min(s1, s2);
    terms[i * 3u + 1u] = max(l1, l2);
    terms[i * 3u + 2u] = lp_old - lp;
}
