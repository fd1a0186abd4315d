// General strided matrix product with an epilogue:
//   C[m, n] = relu?(alpha * sum_k A(m, k) * B(k, n) + bias[n]) (+ C[m, n] when accumulating)
// A(m, k) = A[m * a_sm + k * a_sk], B(k, n) = B[k * b_sk + n * b_sn], so one
// kernel covers x·wᵀ (NT), dy·w (NN) and dyᵀ·x (TN) without transposes.
//
// Tiling: a workgroup of 8x8 invocations owns a 64x64 block of C; each
// invocation keeps an 8x8 register tile (two 4-row groups x two vec4
// columns, 32 apart, so shared-memory reads of neighbouring invocations are
// contiguous). K advances in steps of 16 through workgroup-shared tiles,
// stored k-major as vec4 so the inner loop is 4 vec4 loads per 64 FMAs.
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

const TK: u32 = 16u;
// [k][16 vec4] = 64 rows (or columns) per k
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

// Explicit accumulators and stores (no dynamically indexed private arrays,
// which some compilers keep in memory).
fn store4(m: u32, n: u32, v: vec4<f32>) {
    store(m, n, v.x);
    store(m, n + 1u, v.y);
    store(m, n + 2u, v.z);
    store(m, n + 3u, v.w);
}

@compute @workgroup_size(8, 8, 1)
fn main(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let tx = lid.x;
    let ty = lid.y;
    let tid = ty * 8u + tx;
    let row0 = wid.y * 64u;
    let col0 = wid.x * 64u;
    // loader roles: k = tid % 16, a 4-wide group g = tid / 16 (0..3) + 4 * i
    let lk = tid % 16u;
    let lg = tid / 16u;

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
        let kk = k0 + lk;
        for (var i = 0u; i < 4u; i++) {
            let g = lg + 4u * i;
            let m = row0 + g * 4u;
            As[lk * 16u + g] = vec4<f32>(load_a(m, kk), load_a(m + 1u, kk), load_a(m + 2u, kk), load_a(m + 3u, kk));
            let n = col0 + g * 4u;
            Bs[lk * 16u + g] = vec4<f32>(load_b(kk, n), load_b(kk, n + 1u), load_b(kk, n + 2u), load_b(kk, n + 3u));
        }
        workgroupBarrier();
        for (var t = 0u; t < TK; t++) {
            let a0 = As[t * 16u + ty];
            let a1 = As[t * 16u + ty + 8u];
            let b0 = Bs[t * 16u + tx];
            let b1 = Bs[t * 16u + tx + 8u];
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

    store4(row0 + 0u + ty * 4u + 0u, col0 + tx * 4u, acc0);
    store4(row0 + 0u + ty * 4u + 0u, col0 + 32u + tx * 4u, acc1);
    store4(row0 + 0u + ty * 4u + 1u, col0 + tx * 4u, acc2);
    store4(row0 + 0u + ty * 4u + 1u, col0 + 32u + tx * 4u, acc3);
    store4(row0 + 0u + ty * 4u + 2u, col0 + tx * 4u, acc4);
    store4(row0 + 0u + ty * 4u + 2u, col0 + 32u + tx * 4u, acc5);
    store4(row0 + 0u + ty * 4u + 3u, col0 + tx * 4u, acc6);
    store4(row0 + 0u + ty * 4u + 3u, col0 + 32u + tx * 4u, acc7);
    store4(row0 + 32u + ty * 4u + 0u, col0 + tx * 4u, acc8);
    store4(row0 + 32u + ty * 4u + 0u, col0 + 32u + tx * 4u, acc9);
    store4(row0 + 32u + ty * 4u + 1u, col0 + tx * 4u, acc10);
    store4(row0 + 32u + ty * 4u + 1u, col0 + 32u + tx * 4u, acc11);
    store4(row0 + 32u + ty * 4u + 2u, col0 + tx * 4u, acc12);
    store4(row0 + 32u + ty * 4u + 2u, col0 + 32u + tx * 4u, acc13);
    store4(row0 + 32u + ty * 4u + 3u, col0 + tx * 4u, acc14);
    store4(row0 + 32u + ty * 4u + 3u, col0 + 32u + tx * 4u, acc15);
}
