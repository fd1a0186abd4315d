// The GPU matrix product with larger tiles, for cards where 64x64 tiles of
// matmul.wgsl leave the multiply-add units waiting on shared memory:
//   C[m, n] = relu?(alpha * sum_k A(m, k) * B(k, n) + bias[n]) (+ C[m, n] when accumulating)
// with the same strided operands, parameters and epilogue as matmul.wgsl.
//
// Tiling: a workgroup of 16x16 invocations owns a 128x128 block of C; each
// invocation keeps an 8x8 register tile (two 4-row groups 64 apart x two
// vec4 columns 64 apart, so neighbouring invocations read neighbouring
// vec4s of shared memory). K advances in steps of 8 through shared tiles
// stored k-major. Each invocation loads 4 elements of each operand per
// step; which 4 depends on the operand's contiguous dimension, so that
// neighbouring invocations read neighbouring addresses in either layout.
// Every load and store is bounds-checked: any M, N, K works.

struct Params {
    m: u32,
    n: u32,
    k: u32,
    // 1: add bias, 2: relu, 4: accumulate into C
    flags: u32,
    a_sm: u32,
    a_sk: u32,
    b_sk: u32,
    b_sn: u32,
    alpha: f32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> c: array<f32>;

const TK: u32 = 8u;
// [k][32 vec4] = 128 rows (or columns) per k
var<workgroup> As: array<vec4<f32>, 256>;
var<workgroup> Bs: array<vec4<f32>, 256>;

fn load_a(m: u32, k: u32) -> f32 {
    if (m < p.m && k < p.k) {
        return a[m * p.a_sm + k * p.a_sk];
    }
    return 0.0;
}

fn load_b(k: u32, n: u32) -> f32 {
    if (k < p.k && n < p.n) {
        return b[k * p.b_sk + n * p.b_sn];
    }
    return 0.0;
}

fn store(m: u32, n: u32, v: f32) {
    if (m < p.m && n < p.n) {
        var o = p.alpha * v;
        if ((p.flags & 1u) != 0u) {
            o += bias[n];
        }
        if ((p.flags & 2u) != 0u) {
            o = max(o, 0.0);
        }
        let idx = m * p.n + n;
        if ((p.flags & 4u) != 0u) {
            o += c[idx];
        }
        c[idx] = o;
    }
}

fn store4(m: u32, n: u32, v: vec4<f32>) {
    store(m, n, v.x);
    store(m, n + 1u, v.y);
    store(m, n + 2u, v.z);
    store(m, n + 3u, v.w);
}

// Stages this invocation's 4 elements of the 128 x TK tile of an operand
// whose rows start at r0 (rows of A are m, of B are n). k-contiguous
// operands: invocation t reads row t / 2 at k 4 (t % 2) .. + 4 (two
// neighbours cover one row's 8 k); row-contiguous ones: k t / 32 at rows
// 4 (t % 32) .. + 4.
fn stage_a(t: u32, r0: u32, k0: u32) {
    if (p.a_sk == 1u) {
        let r = t / 2u;
        let kb = (t % 2u) * 4u;
        for (var j = 0u; j < 4u; j++) {
            As[(kb + j) * 32u + r / 4u][r % 4u] = load_a(r0 + r, k0 + kb + j);
        }
    } else {
        let kk = t / 32u;
        let r = (t % 32u) * 4u;
        As[kk * 32u + t % 32u] = vec4<f32>(
            load_a(r0 + r, k0 + kk),
            load_a(r0 + r + 1u, k0 + kk),
            load_a(r0 + r + 2u, k0 + kk),
            load_a(r0 + r + 3u, k0 + kk),
        );
    }
}

fn stage_b(t: u32, r0: u32, k0: u32) {
    if (p.b_sk == 1u) {
        let r = t / 2u;
        let kb = (t % 2u) * 4u;
        for (var j = 0u; j < 4u; j++) {
            Bs[(kb + j) * 32u + r / 4u][r % 4u] = load_b(k0 + kb + j, r0 + r);
        }
    } else {
        let kk = t / 32u;
        let r = (t % 32u) * 4u;
        Bs[kk * 32u + t % 32u] = vec4<f32>(
            load_b(k0 + kk, r0 + r),
            load_b(k0 + kk, r0 + r + 1u),
            load_b(k0 + kk, r0 + r + 2u),
            load_b(k0 + kk, r0 + r + 3u),
        );
    }
}

@compute @workgroup_size(16, 16, 1)
fn main(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let tx = lid.x;
    let ty = lid.y;
    let tid = ty * 16u + tx;
    let row0 = wid.y * 128u;
    let col0 = wid.x * 128u;

    var acc0 = vec4<f32>(0.0);
    var acc1 = vec4<f32>(0.0);
    var acc2 = vec4<f32>(0.0);
    var acc3 = vec4<f32>(0.0);
    var acc4 = vec4<f32>(0.0);
    var acc5 = vec4<f32>(0.0);
    var acc6 = vec4<f32>(0.0);
    var acc7 = vec4<f32>(0.0);
    var acc8 = vec4<f32>(0.0);
    var acc9 = vec4<f32>(0.0);
    var acc10 = vec4<f32>(0.0);
    var acc11 = vec4<f32>(0.0);
    var acc12 = vec4<f32>(0.0);
    var acc13 = vec4<f32>(0.0);
    var acc14 = vec4<f32>(0.0);
    var acc15 = vec4<f32>(0.0);

    for (var k0 = 0u; k0 < p.k; k0 += TK) {
        stage_a(tid, row0, k0);
        stage_b(tid, col0, k0);
        workgroupBarrier();
        for (var t = 0u; t < TK; t++) {
            let a0 = As[t * 32u + ty];
            let a1 = As[t * 32u + ty + 16u];
            let b0 = Bs[t * 32u + tx];
            let b1 = Bs[t * 32u + tx + 16u];
            acc0 += a0.x * b0;
            acc1 += a0.x * b1;
            acc2 += a0.y * b0;
            acc3 += a0.y * b1;
            acc4 += a0.z * b0;
            acc5 += a0.z * b1;
            acc6 += a0.w * b0;
            acc7 += a0.w * b1;
            acc8 += a1.x * b0;
            acc9 += a1.x * b1;
            acc10 += a1.y * b0;
            acc11 += a1.y * b1;
            acc12 += a1.z * b0;
            acc13 += a1.z * b1;
            acc14 += a1.w * b0;
            acc15 += a1.w * b1;
        }
        workgroupBarrier();
    }

    let r = row0 + ty * 4u;
    let q = col0 + tx * 4u;
    store4(r + 0u, q, acc0);
    store4(r + 0u, q + 64u, acc1);
    store4(r + 1u, q, acc2);
    store4(r + 1u, q + 64u, acc3);
    store4(r + 2u, q, acc4);
    store4(r + 2u, q + 64u, acc5);
    store4(r + 3u, q, acc6);
    store4(r + 3u, q + 64u, acc7);
    store4(r + 64u, q, acc8);
    store4(r + 64u, q + 64u, acc9);
    store4(r + 65u, q, acc10);
    store4(r + 65u, q + 64u, acc11);
    store4(r + 66u, q, acc12);
    store4(r + 66u, q + 64u, acc13);
    store4(r + 67u, q, acc14);
    store4(r + 67u, q + 64u, acc15);
}
