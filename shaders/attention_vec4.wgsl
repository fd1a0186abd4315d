// attention.wgsl with every head row read and written as vec4 (head width
// dh a multiple of 4): the same sums in the same order per component, a
// quarter of the loads, and the context accumulated four columns at a time.

struct Params {
    nb: u32,
    s: u32,
    // model width and head width in vec4 units
    d4: u32,
    heads: u32,
    dh4: u32,
    scale: f32,
    _p0: u32,
    _p1: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> qkv: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> mask: array<f32>;
@group(0) @binding(3) var<storage, read_write> probs: array<f32>;
@group(0) @binding(4) var<storage, read_write> ctx: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read_write> dqkv: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> ds: array<f32>;

struct Row {
    b: u32,
    h: u32,
    i: u32,
    live: bool,
}

fn row_of(wid: vec3<u32>, nwg: vec3<u32>, lid: vec3<u32>) -> Row {
    let id = (wid.x + wid.y * nwg.x) * 64u + lid.x;
    var r: Row;
    r.live = id < p.nb * p.heads * p.s;
    r.i = id % p.s;
    r.h = (id / p.s) % p.heads;
    r.b = id / (p.s * p.heads);
    return r;
}

// first vec4 of head h's q block of token t of batch b
fn qi(b: u32, t: u32, h: u32) -> u32 {
    return (b * p.s + t) * 3u * p.d4 + h * p.dh4;
}

fn hsum(v: vec4<f32>) -> f32 {
    return (v.x + v.y) + (v.z + v.w);
}

@compute @workgroup_size(64)
fn forward(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let r = row_of(wid, nwg, lid);
    if (!r.live) {
        return;
    }
    let prow = ((r.b * p.heads + r.h) * p.s + r.i) * p.s;
    let q0 = qi(r.b, r.i, r.h);
    var mx = -3.4e38;
    var seen = false;
    for (var j = 0u; j < p.s; j++) {
        if (mask[r.b * p.s + j] > 0.5) {
            continue;
        }
        let k0 = qi(r.b, j, r.h) + p.d4;
        var acc = vec4<f32>(0.0);
        for (var c = 0u; c < p.dh4; c++) {
            acc += qkv[q0 + c] * qkv[k0 + c];
        }
        let sc = hsum(acc) * p.scale;
        probs[prow + j] = sc;
        mx = max(mx, sc);
        seen = true;
    }
    var sum = 0.0;
    for (var j = 0u; j < p.s; j++) {
        if (mask[r.b * p.s + j] > 0.5) {
            probs[prow + j] = 0.0;
        } else {
            let e = exp(probs[prow + j] - mx);
            probs[prow + j] = e;
            sum += e;
        }
    }
    let inv = select(0.0, 1.0 / sum, seen);
    for (var j = 0u; j < p.s; j++) {
        probs[prow + j] *= inv;
    }
    let c0 = (r.b * p.s + r.i) * p.d4 + r.h * p.dh4;
    for (var c = 0u; c < p.dh4; c++) {
        var acc = vec4<f32>(0.0);
        for (var j = 0u; j < p.s; j++) {
            acc += probs[prow + j] * qkv[qi(r.b, j, r.h) + 2u * p.d4 + c];
        }
        ctx[c0 + c] = acc;
    }
}

@compute @workgroup_size(64)
fn backward_q(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let r = row_of(wid, nwg, lid);
    if (!r.live) {
        return;
    }
    let prow = ((r.b * p.heads + r.h) * p.s + r.i) * p.s;
    let g0 = (r.b * p.s + r.i) * p.d4 + r.h * p.dh4;
    var rowdot = 0.0;
    for (var j = 0u; j < p.s; j++) {
        let v0 = qi(r.b, j, r.h) + 2u * p.d4;
        var acc = vec4<f32>(0.0);
        for (var c = 0u; c < p.dh4; c++) {
            acc += ctx[g0 + c] * qkv[v0 + c];
        }
        let dp = hsum(acc);
        ds[prow + j] = dp;
        rowdot += probs[prow + j] * dp;
    }
    for (var j = 0u; j < p.s; j++) {
        ds[prow + j] = probs[prow + j] * (ds[prow + j] - rowdot);
    }
    let dq0 = qi(r.b, r.i, r.h);
    for (var c = 0u; c < p.dh4; c++) {
        var acc = vec4<f32>(0.0);
        for (var j = 0u; j < p.s; j++) {
            acc += ds[prow + j] * qkv[qi(r.b, j, r.h) + p.d4 + c];
        }
        dqkv[dq0 + c] = acc * p.scale;
    }
}

@compute @workgroup_size(64)
fn backward_kv(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let r = row_of(wid, nwg, lid);
    if (!r.live) {
        return;
    }
    let j = r.i;
    let pcol = (r.b * p.heads + r.h) * p.s * p.s + j;
    let k0 = qi(r.b, j, r.h) + p.d4;
    for (var c = 0u; c < p.dh4; c++) {
        var dk = vec4<f32>(0.0);
        var dv = vec4<f32>(0.0);
        for (var i = 0u; i < p.s; i++) {
            dk += ds[pcol + i * p.s] * qkv[qi(r.b, i, r.h) + c];
            dv += probs[pcol + i * p.s] * ctx[(r.b * p.s + i) * p.d4 + r.h * p.dh4 + c];
        }
        dqkv[k0 + c] = dk * p.scale;
        dqkv[k0 + p.d4 + c] = dv;
    }
}
