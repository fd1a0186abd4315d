// Elementwise and layout kernels. Every entry uses a prefix of the bindings
// below; `n` is the number of invocations that do work (grids are folded
// into y past 65535 workgroups: id = wid.x + wid.y * nwg.x).

struct Params {
    n: u32,
    d0: u32,
    d1: u32,
    d2: u32,
    s: f32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x0: array<f32>;
@group(0) @binding(2) var<storage, read> x1: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

fn gid(wid: vec3<u32>, nwg: vec3<u32>, lid: vec3<u32>) -> u32 {
    return (wid.x + wid.y * nwg.x) * 256u + lid.x;
}

// y = x0 + x1
@compute @workgroup_size(256)
fn add(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = gid(wid, nwg, lid);
    if (i < p.n) {
        y[i] = x0[i] + x1[i];
    }
}

// y = x0 * s
@compute @workgroup_size(256)
fn scale(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = gid(wid, nwg, lid);
    if (i < p.n) {
        y[i] = x0[i] * p.s;
    }
}

// y = x0 * (1 - x1[row]) with rows of d0 values (zeroes padded tokens)
@compute @workgroup_size(256)
fn mask_rows(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = gid(wid, nwg, lid);
    if (i < p.n) {
        y[i] = x0[i] * (1.0 - x1[i / p.d0]);
    }
}

// y = x0 * x1[i % d0]: rows of d0 values times the same channel gains
@compute @workgroup_size(256)
fn mul_channels(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = gid(wid, nwg, lid);
    if (i < p.n) {
        y[i] = x0[i] * x1[i % p.d0];
    }
}

// y = x0 * x1
@compute @workgroup_size(256)
fn mul(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = gid(wid, nwg, lid);
    if (i < p.n) {
        y[i] = x0[i] * x1[i];
    }
}

// y = max(x0, 0)
@compute @workgroup_size(256)
fn relu(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = gid(wid, nwg, lid);
    if (i < p.n) {
        y[i] = max(x0[i], 0.0);
    }
}

// y = x0 where x1 > 0 else 0 (ReLU backward: x0 = dy, x1 = the forward output)
@compute @workgroup_size(256)
fn relu_backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = gid(wid, nwg, lid);
    if (i < p.n) {
        y[i] = select(0.0, x0[i], x1[i] > 0.0);
    }
}

// y [rows, d + h] = tok [rows, d] joined with feat [rows / S, h]; d0 = S, d1 = d, d2 = h
@compute @workgroup_size(256)
fn concat_broadcast(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = gid(wid, nwg, lid);
    if (i < p.n) {
        let w = p.d1 + p.d2;
        let c = i % w;
        let t = i / w;
        if (c < p.d1) {
            y[i] = x0[t * p.d1 + c];
        } else {
            y[i] = x1[(t / p.d0) * p.d2 + c - p.d1];
        }
    }
}

// dtok [rows, d] = dy [rows, d + h][:, 0:d]; d1 = d, d2 = h
@compute @workgroup_size(256)
fn concat_broadcast_dtok(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = gid(wid, nwg, lid);
    if (i < p.n) {
        let t = i / p.d1;
        let c = i % p.d1;
        y[i] = x0[t * (p.d1 + p.d2) + c];
    }
}

// dfeat [B, h] = sum over the S tokens of dy[:, :, d:], in token order; d0 = S, d1 = d, d2 = h
@compute @workgroup_size(256)
fn concat_broadcast_dfeat(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = gid(wid, nwg, lid);
    if (i < p.n) {
        let bb = i / p.d2;
        let c = i % p.d2;
        let w = p.d1 + p.d2;
        var acc = 0.0;
        for (var s = 0u; s < p.d0; s++) {
            acc += x0[(bb * p.d0 + s) * w + p.d1 + c];
        }
        y[i] = acc;
    }
}

// y [B, C] = sum_s x [B, S, C] * (1 - mask [B, S]) / sum_s (1 - mask); d0 = S, d1 = C
@compute @workgroup_size(256)
fn masked_token_mean(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = gid(wid, nwg, lid);
    if (i < p.n) {
        let bb = i / p.d1;
        let c = i % p.d1;
        var acc = 0.0;
        var cnt = 0.0;
        for (var s = 0u; s < p.d0; s++) {
            let keep = 1.0 - x1[bb * p.d0 + s];
            acc += x0[(bb * p.d0 + s) * p.d1 + c] * keep;
            cnt += keep;
        }
        y[i] = acc / max(cnt, 1.0);
    }
}

// dx [B, S, C] = dy [B, C] * (1 - mask) / count; d0 = S, d1 = C
@compute @workgroup_size(256)
fn masked_token_mean_backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = gid(wid, nwg, lid);
    if (i < p.n) {
        let c = i % p.d1;
        let t = i / p.d1;
        let bb = t / p.d0;
        var cnt = 0.0;
        for (var s = 0u; s < p.d0; s++) {
            cnt += 1.0 - x1[bb * p.d0 + s];
        }
        y[i] = x0[bb * p.d1 + c] * (1.0 - x1[t]) / max(cnt, 1.0);
    }
}
