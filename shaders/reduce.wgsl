// Deterministic reductions (no atomics): every sum runs in a fixed order.

struct Params {
    rows: u32,
    cols: u32,
    // row stride of x in elements, and the first column read
    ld: u32,
    col_off: u32,
    // rows per block: each invocation sums one block of one column, in row order
    rpb: u32,
    // output row of this launch's first block (partials of row chunks)
    block_base: u32,
    // 1: accumulate into y
    flags: u32,
    alpha: f32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

// y[(block_base + blk) * cols + c] (+)= alpha * sum_{r in block} x[r * ld + col_off + c]
@compute @workgroup_size(256)
fn colsum(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let id = (wid.x + wid.y * nwg.x) * 256u + lid.x;
    let nblk = (p.rows + p.rpb - 1u) / p.rpb;
    if (id >= nblk * p.cols) {
        return;
    }
    let blk = id / p.cols;
    let c = id % p.cols;
    let r0 = blk * p.rpb;
    let r1 = min(r0 + p.rpb, p.rows);
    var acc = 0.0;
    for (var r = r0; r < r1; r++) {
        acc += x[r * p.ld + p.col_off + c];
    }
    var o = p.alpha * acc;
    let idx = (p.block_base + blk) * p.cols + c;
    if ((p.flags & 1u) != 0u) {
        o += y[idx];
    }
    y[idx] = o;
}

const EPT: u32 = 16u;
var<workgroup> part: array<f32, 256>;

fn tree(t: u32) {
    for (var s = 128u; s > 0u; s >>= 1u) {
        workgroupBarrier();
        if (t < s) {
            part[t] += part[t + s];
        }
    }
    workgroupBarrier();
}

// y[col_off + blk] = sum of squares of x[blk * 4096 .. +4096] (rows = element count)
@compute @workgroup_size(256)
fn sumsq_partial(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let blk = wid.x + wid.y * nwg.x;
    let t = lid.x;
    var acc = 0.0;
    for (var j = 0u; j < EPT; j++) {
        let i = blk * 256u * EPT + j * 256u + t;
        if (i < p.rows) {
            let v = x[i];
            acc += v * v;
        }
    }
    part[t] = acc;
    tree(t);
    if (t == 0u && blk * 256u * EPT < p.rows) {
        y[p.col_off + blk] = part[0];
    }
}

// y[0] = sqrt(sum of x[0 .. rows]) in one workgroup
@compute @workgroup_size(256)
fn sum_sqrt(@builtin(local_invocation_id) lid: vec3<u32>) {
    let t = lid.x;
    var acc = 0.0;
    for (var i = t; i < p.rows; i += 256u) {
        acc += x[i];
    }
    part[t] = acc;
    tree(t);
    if (t == 0u) {
        y[0] = sqrt(part[0]);
    }
}

var<workgroup> part3: array<vec3<f32>, 256>;

// PPO scalars from per-sample terms x [rows, 3] (see ppo_head.wgsl):
// y = [loss, pi_loss, val_loss, approx_kl]; alpha = value_coef.
@compute @workgroup_size(256)
fn ppo_scalars(@builtin(local_invocation_id) lid: vec3<u32>) {
    let t = lid.x;
    var acc = vec3<f32>(0.0);
    for (var i = t; i < p.rows; i += 256u) {
        acc += vec3<f32>(x[i * 3u], x[i * 3u + 1u], x[i * 3u + 2u]);
    }
    part3[t] = acc;
    for (var s = 128u; s > 0u; s >>= 1u) {
        workgroupBarrier();
        if (t < s) {
            part3[t] += part3[t + s];
        }
    }
    workgroupBarrier();
    if (t == 0u) {
        let nb = f32(max(p.rows, 1u));
        let pi_loss = -part3[0].x / nb;
        let val_loss = 0.5 * part3[0].y / nb;
        y[0] = p.alpha * val_loss + pi_loss;
        y[1] = pi_loss;
        y[2] = val_loss;
        y[3] = part3[0].z / nb;
    }
}
