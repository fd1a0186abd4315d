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

    var acc: array<vec4<f32>, 16>;
    for (var i = 0u; i < 16u; i++) {
        acc[i] = vec4<f32>(0.0);
    }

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
            acc[0] += a0.x * b0;
            acc[1] += a0.x * b1;
            acc[2] += a0.y * b0;
            acc[3] += a0.y * b1;
            acc[4] += a0.z * b0;
            acc[5] += a0.z * b1;
            acc[6] += a0.w * b0;
            acc[7] += a0.w * b1;
            acc[8] += a1.x * b0;
            acc[9] += a1.x * b1;
            acc[10] += a1.y * b0;
            acc[11] += a1.y * b1;
            acc[12] += a1.z * b0;
            acc[13] += a1.z * b1;
            acc[14] += a1.w * b0;
            acc[15] += a1.w * b1;
        }
        workgroupBarrier();
    }

    for (var r = 0u; r < 8u; r++) {
        // rows ty*4 + 0..3, then 32 + ty*4 + 0..3
        let m = row0 + (r / 4u) * 32u + ty * 4u + (r % 4u);
        if (m >= p.m) {
            continue;
        }
        for (var h = 0u; h < 2u; h++) {
            let v = acc[r * 2u + h];
            let nb = col0 + h * 32u + tx * 4u;
            for (var j = 0u; j < 4u; j++) {
                let n = nb + j;
                if (n < p.n) {
                    var o = p.alpha * v[j];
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
        }
    }
}
