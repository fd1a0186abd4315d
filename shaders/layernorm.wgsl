// Layer norm over the last dimension (eps 1e-5, biased variance, affine).
// One workgroup of 64 per row; row sums are fixed-order trees in shared
// memory, so results do not depend on scheduling.

struct Params {
    rows: u32,
    d: u32,
    eps: f32,
    _p0: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> gamma: array<f32>;
// forward: beta; backward: dy
@group(0) @binding(3) var<storage, read> third: array<f32>;
@group(0) @binding(4) var<storage, read_write> mean: array<f32>;
@group(0) @binding(5) var<storage, read_write> rstd: array<f32>;
// forward: y; backward: dx
@group(0) @binding(6) var<storage, read_write> out: array<f32>;
// backward: dy * xhat, column-summed afterwards into dgamma
@group(0) @binding(7) var<storage, read_write> dyxhat: array<f32>;

var<workgroup> red0: array<f32, 64>;
var<workgroup> red1: array<f32, 64>;

fn tree2(t: u32) {
    for (var s = 32u; s > 0u; s >>= 1u) {
        workgroupBarrier();
        if (t < s) {
            red0[t] += red0[t + s];
            red1[t] += red1[t + s];
        }
    }
    workgroupBarrier();
}

@compute @workgroup_size(64)
fn forward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let row = wid.x + wid.y * nwg.x;
    // uniform control flow for the barriers: out-of-range rows compute on row 0 and skip the writes
    let live = row < p.rows;
    let r = select(0u, row, live);
    let t = lid.x;
    let base = r * p.d;
    var s = 0.0;
    for (var c = t; c < p.d; c += 64u) {
        s += x[base + c];
    }
    red0[t] = s;
    red1[t] = 0.0;
    tree2(t);
    let mu = red0[0] / f32(p.d);
    workgroupBarrier();
    var q = 0.0;
    for (var c = t; c < p.d; c += 64u) {
        let e = x[base + c] - mu;
        q += e * e;
    }
    red0[t] = q;
    red1[t] = 0.0;
    tree2(t);
    let rs = 1.0 / sqrt(red0[0] / f32(p.d) + p.eps);
    if (live) {
        for (var c = t; c < p.d; c += 64u) {
            out[base + c] = (x[base + c] - mu) * rs * gamma[c] + third[c];
        }
        if (t == 0u) {
            mean[r] = mu;
            rstd[r] = rs;
        }
    }
}

// dx = rstd * (g - mean(g) - xhat * mean(g * xhat)), g = dy * gamma
@compute @workgroup_size(64)
fn backward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let row = wid.x + wid.y * nwg.x;
    let live = row < p.rows;
    let r = select(0u, row, live);
    let t = lid.x;
    let base = r * p.d;
    let mu = mean[r];
    let rs = rstd[r];
    var sg = 0.0;
    var sgx = 0.0;
    for (var c = t; c < p.d; c += 64u) {
        let xh = (x[base + c] - mu) * rs;
        let g = third[base + c] * gamma[c];
        sg += g;
        sgx += g * xh;
    }
    red0[t] = sg;
    red1[t] = sgx;
    tree2(t);
    let mg = red0[0] / f32(p.d);
    let mgx = red1[0] / f32(p.d);
    if (live) {
        for (var c = t; c < p.d; c += 64u) {
            let xh = (x[base + c] - mu) * rs;
            let dy = third[base + c];
            out[base + c] = rs * (dy * gamma[c] - mg - xh * mgx);
            dyxhat[base + c] = dy * xh;
        }
    }
}

// The same two passes with one invocation per row and no barriers, for
// adapters that run invocations as CPU SIMD lanes (lavapipe), where a
// workgroup barrier costs far more than a row's arithmetic.
@compute @workgroup_size(64)
fn forward_rowwise(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let r = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    if (r >= p.rows) {
        return;
    }
    let base = r * p.d;
    var s = 0.0;
    for (var c = 0u; c < p.d; c++) {
        s += x[base + c];
    }
    let mu = s / f32(p.d);
    var q = 0.0;
    for (var c = 0u; c < p.d; c++) {
        let e = x[base + c] - mu;
        q += e * e;
    }
    let rs = 1.0 / sqrt(q / f32(p.d) + p.eps);
    for (var c = 0u; c < p.d; c++) {
        out[base + c] = (x[base + c] - mu) * rs * gamma[c] + third[c];
    }
    mean[r] = mu;
    rstd[r] = rs;
}

@compute @workgroup_size(64)
fn backward_rowwise(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let r = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    if (r >= p.rows) {
        return;
    }
    let base = r * p.d;
    let mu = mean[r];
    let rs = rstd[r];
    var sg = 0.0;
    var sgx = 0.0;
    for (var c = 0u; c < p.d; c++) {
        let xh = (x[base + c] - mu) * rs;
        let g = third[base + c] * gamma[c];
        sg += g;
        sgx += g * xh;
    }
    let mg = sg / f32(p.d);
    let mgx = sgx / f32(p.d);
    for (var c = 0u; c < p.d; c++) {
        let xh = (x[base + c] - mu) * rs;
        let dy = third[base + c];
        out[base + c] = rs * (dy * gamma[c] - mg - xh * mgx);
        dyxhat[base + c] = dy * xh;
    }
}
