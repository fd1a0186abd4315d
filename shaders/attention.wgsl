// Multi-head self-attention core (PyTorch nn.MultiheadAttention semantics)
// over qkv [B, S, 3d] (q | k | v, each split into `heads` blocks of dh).
// One invocation per (batch, head, query row) or (batch, head, key row):
// every sum over tokens runs in token order, so results are deterministic.

struct Params {
    // batches in this launch, sequence length, model width, heads, head width
    nb: u32,
    s: u32,
    d: u32,
    heads: u32,
    dh: u32,
    scale: f32,
    _p0: u32,
    _p1: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> qkv: array<f32>;
@group(0) @binding(2) var<storage, read> mask: array<f32>;
// [B, heads, S, S]
@group(0) @binding(3) var<storage, read_write> probs: array<f32>;
// forward: ctx [B, S, d]; backward: dctx
@group(0) @binding(4) var<storage, read_write> ctx: array<f32>;
// backward: dqkv [B, S, 3d]
@group(0) @binding(5) var<storage, read_write> dqkv: array<f32>;
// backward: dscores [B, heads, S, S]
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

// q, k, v element c of token t of batch b, head h
fn qi(b: u32, t: u32, h: u32) -> u32 {
    return (b * p.s + t) * 3u * p.d + h * p.dh;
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
        let k0 = qi(r.b, j, r.h) + p.d;
        var dot = 0.0;
        for (var c = 0u; c < p.dh; c++) {
            dot += qkv[q0 + c] * qkv[k0 + c];
        }
        let sc = dot * p.scale;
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
    let c0 = (r.b * p.s + r.i) * p.d + r.h * p.dh;
    for (var c = 0u; c < p.dh; c++) {
        var acc = 0.0;
        for (var j = 0u; j < p.s; j++) {
            acc += probs[prow + j] * qkv[qi(r.b, j, r.h) + 2u * p.d + c];
        }
        ctx[c0 + c] = acc;
    }
}

// Per query row i: dP_ij = dctx_i · v_j, dS_ij = P_ij (dP_ij - sum_j P_ij dP_ij),
// dq_i = scale * sum_j dS_ij k_j.
@compute @workgroup_size(64)
fn backward_q(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let r = row_of(wid, nwg, lid);
    if (!r.live) {
        return;
    }
    let prow = ((r.b * p.heads + r.h) * p.s + r.i) * p.s;
    let g0 = (r.b * p.s + r.i) * p.d + r.h * p.dh;
    var rowdot = 0.0;
    for (var j = 0u; j < p.s; j++) {
        let v0 = qi(r.b, j, r.h) + 2u * p.d;
        var dp = 0.0;
        for (var c = 0u; c < p.dh; c++) {
            dp += ctx[g0 + c] * qkv[v0 + c];
        }
        ds[prow + j] = dp;
        rowdot += probs[prow + j] * dp;
    }
    for (var j = 0u; j < p.s; j++) {
        ds[prow + j] = probs[prow + j] * (ds[prow + j] - rowdot);
    }
    let dq0 = qi(r.b, r.i, r.h);
    for (var c = 0u; c < p.dh; c++) {
        var acc = 0.0;
        for (var j = 0u; j < p.s; j++) {
            acc += ds[prow + j] * qkv[qi(r.b, j, r.h) + p.d + c];
        }
        dqkv[dq0 + c] = acc * p.scale;
    }
}

// Per key row j: dk_j = scale * sum_i dS_ij q_i, dv_j = sum_i P_ij dctx_i.
@compute @workgroup_size(64)
fn backward_kv(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let r = row_of(wid, nwg, lid);
    if (!r.live) {
        return;
    }
    let j = r.i;
    let pcol = (r.b * p.heads + r.h) * p.s * p.s + j;
    let k0 = qi(r.b, j, r.h) + p.d;
    for (var c = 0u; c < p.dh; c++) {
        var dk = 0.0;
        var dv = 0.0;
        for (var i = 0u; i < p.s; i++) {
            dk += ds[pcol + i * p.s] * qkv[qi(r.b, i, r.h) + c];
            dv += probs[pcol + i * p.s] * ctx[(r.b * p.s + i) * p.d + r.h * p.dh + c];
        }
        dqkv[k0 + c] = dk * p.scale;
        dqkv[k0 + p.d + c] = dv;
    }
}
