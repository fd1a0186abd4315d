// Matrix products for adapters that run invocations as CPU SIMD lanes
// (lavapipe): no workgroup memory and no barriers; each invocation owns an
// 8x8 block of C in registers and reads its operands straight from the
// buffers as vec4, which cuts the number of per-lane loads by 4. Three
// entries, one per operand layout, each needing its contiguous dimensions
// to be multiples of 4 (the launcher falls back to matmul.wgsl otherwise):
//   nt: C = A [m, k] · B [n, k]ᵀ   (x·wᵀ)       k % 4 == 0
//   nn: C = A [m, k] · B [k, n]    (dy·w)       k % 4 == 0, n % 4 == 0
//   tn: C = A [k, m]ᵀ · B [k, n]   (dyᵀ·x)      m % 4 == 0, n % 4 == 0
// Same parameters and epilogue as matmul.wgsl.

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
@group(0) @binding(1) var<storage, read> a: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> b: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> c: array<f32>;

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

@compute @workgroup_size(8, 8, 1)
fn nt(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let m0 = wid.y * 64u + lid.y * 8u;
    let n0 = wid.x * 64u + lid.x * 8u;
    if (m0 >= p.m || n0 >= p.n) {
        return;
    }
    let k4 = p.k / 4u;
    let ra0 = min(m0 + 0u, p.m - 1u) * k4;
    let ra1 = min(m0 + 1u, p.m - 1u) * k4;
    let ra2 = min(m0 + 2u, p.m - 1u) * k4;
    let ra3 = min(m0 + 3u, p.m - 1u) * k4;
    let ra4 = min(m0 + 4u, p.m - 1u) * k4;
    let ra5 = min(m0 + 5u, p.m - 1u) * k4;
    let ra6 = min(m0 + 6u, p.m - 1u) * k4;
    let ra7 = min(m0 + 7u, p.m - 1u) * k4;
    let rb0 = min(n0 + 0u, p.n - 1u) * k4;
    let rb1 = min(n0 + 1u, p.n - 1u) * k4;
    let rb2 = min(n0 + 2u, p.n - 1u) * k4;
    let rb3 = min(n0 + 3u, p.n - 1u) * k4;
    let rb4 = min(n0 + 4u, p.n - 1u) * k4;
    let rb5 = min(n0 + 5u, p.n - 1u) * k4;
    let rb6 = min(n0 + 6u, p.n - 1u) * k4;
    let rb7 = min(n0 + 7u, p.n - 1u) * k4;
    var c00 = 0.0; var c01 = 0.0; var c02 = 0.0; var c03 = 0.0; var c04 = 0.0; var c05 = 0.0; var c06 = 0.0; var c07 = 0.0;
    var c10 = 0.0; var c11 = 0.0; var c12 = 0.0; var c13 = 0.0; var c14 = 0.0; var c15 = 0.0; var c16 = 0.0; var c17 = 0.0;
    var c20 = 0.0; var c21 = 0.0; var c22 = 0.0; var c23 = 0.0; var c24 = 0.0; var c25 = 0.0; var c26 = 0.0; var c27 = 0.0;
    var c30 = 0.0; var c31 = 0.0; var c32 = 0.0; var c33 = 0.0; var c34 = 0.0; var c35 = 0.0; var c36 = 0.0; var c37 = 0.0;
    var c40 = 0.0; var c41 = 0.0; var c42 = 0.0; var c43 = 0.0; var c44 = 0.0; var c45 = 0.0; var c46 = 0.0; var c47 = 0.0;
    var c50 = 0.0; var c51 = 0.0; var c52 = 0.0; var c53 = 0.0; var c54 = 0.0; var c55 = 0.0; var c56 = 0.0; var c57 = 0.0;
    var c60 = 0.0; var c61 = 0.0; var c62 = 0.0; var c63 = 0.0; var c64 = 0.0; var c65 = 0.0; var c66 = 0.0; var c67 = 0.0;
    var c70 = 0.0; var c71 = 0.0; var c72 = 0.0; var c73 = 0.0; var c74 = 0.0; var c75 = 0.0; var c76 = 0.0; var c77 = 0.0;
    for (var k = 0u; k < k4; k++) {
        let a0 = a[ra0 + k];
        let a1 = a[ra1 + k];
        let a2 = a[ra2 + k];
        let a3 = a[ra3 + k];
        let a4 = a[ra4 + k];
        let a5 = a[ra5 + k];
        let a6 = a[ra6 + k];
        let a7 = a[ra7 + k];
        let b0 = b[rb0 + k];
        let b1 = b[rb1 + k];
        let b2 = b[rb2 + k];
        let b3 = b[rb3 + k];
        let b4 = b[rb4 + k];
        let b5 = b[rb5 + k];
        let b6 = b[rb6 + k];
        let b7 = b[rb7 + k];
        c00 += dot(a0, b0); c01 += dot(a0, b1); c02 += dot(a0, b2); c03 += dot(a0, b3); c04 += dot(a0, b4); c05 += dot(a0, b5); c06 += dot(a0, b6); c07 += dot(a0, b7);
        c10 += dot(a1, b0); c11 += dot(a1, b1); c12 += dot(a1, b2); c13 += dot(a1, b3); c14 += dot(a1, b4); c15 += dot(a1, b5); c16 += dot(a1, b6); c17 += dot(a1, b7);
        c20 += dot(a2, b0); c21 += dot(a2, b1); c22 += dot(a2, b2); c23 += dot(a2, b3); c24 += dot(a2, b4); c25 += dot(a2, b5); c26 += dot(a2, b6); c27 += dot(a2, b7);
        c30 += dot(a3, b0); c31 += dot(a3, b1); c32 += dot(a3, b2); c33 += dot(a3, b3); c34 += dot(a3, b4); c35 += dot(a3, b5); c36 += dot(a3, b6); c37 += dot(a3, b7);
        c40 += dot(a4, b0); c41 += dot(a4, b1); c42 += dot(a4, b2); c43 += dot(a4, b3); c44 += dot(a4, b4); c45 += dot(a4, b5); c46 += dot(a4, b6); c47 += dot(a4, b7);
        c50 += dot(a5, b0); c51 += dot(a5, b1); c52 += dot(a5, b2); c53 += dot(a5, b3); c54 += dot(a5, b4); c55 += dot(a5, b5); c56 += dot(a5, b6); c57 += dot(a5, b7);
        c60 += dot(a6, b0); c61 += dot(a6, b1); c62 += dot(a6, b2); c63 += dot(a6, b3); c64 += dot(a6, b4); c65 += dot(a6, b5); c66 += dot(a6, b6); c67 += dot(a6, b7);
        c70 += dot(a7, b0); c71 += dot(a7, b1); c72 += dot(a7, b2); c73 += dot(a7, b3); c74 += dot(a7, b4); c75 += dot(a7, b5); c76 += dot(a7, b6); c77 += dot(a7, b7);
    }
    store4(m0 + 0u, n0, vec4<f32>(c00, c01, c02, c03));
    store4(m0 + 0u, n0 + 4u, vec4<f32>(c04, c05, c06, c07));
    store4(m0 + 1u, n0, vec4<f32>(c10, c11, c12, c13));
    store4(m0 + 1u, n0 + 4u, vec4<f32>(c14, c15, c16, c17));
    store4(m0 + 2u, n0, vec4<f32>(c20, c21, c22, c23));
    store4(m0 + 2u, n0 + 4u, vec4<f32>(c24, c25, c26, c27));
    store4(m0 + 3u, n0, vec4<f32>(c30, c31, c32, c33));
    store4(m0 + 3u, n0 + 4u, vec4<f32>(c34, c35, c36, c37));
    store4(m0 + 4u, n0, vec4<f32>(c40, c41, c42, c43));
    store4(m0 + 4u, n0 + 4u, vec4<f32>(c44, c45, c46, c47));
    store4(m0 + 5u, n0, vec4<f32>(c50, c51, c52, c53));
    store4(m0 + 5u, n0 + 4u, vec4<f32>(c54, c55, c56, c57));
    store4(m0 + 6u, n0, vec4<f32>(c60, c61, c62, c63));
    store4(m0 + 6u, n0 + 4u, vec4<f32>(c64, c65, c66, c67));
    store4(m0 + 7u, n0, vec4<f32>(c70, c71, c72, c73));
    store4(m0 + 7u, n0 + 4u, vec4<f32>(c74, c75, c76, c77));
}

@compute @workgroup_size(8, 8, 1)
fn nn(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let m0 = wid.y * 64u + lid.y * 8u;
    let n0 = wid.x * 64u + lid.x * 8u;
    if (m0 >= p.m || n0 >= p.n) {
        return;
    }
    let k4 = p.k / 4u;
    let n4 = p.n / 4u;
    let cb0 = min(n0 / 4u, n4 - 1u);
    let cb1 = min(n0 / 4u + 1u, n4 - 1u);
    let ra0 = min(m0 + 0u, p.m - 1u) * k4;
    let ra1 = min(m0 + 1u, p.m - 1u) * k4;
    let ra2 = min(m0 + 2u, p.m - 1u) * k4;
    let ra3 = min(m0 + 3u, p.m - 1u) * k4;
    let ra4 = min(m0 + 4u, p.m - 1u) * k4;
    let ra5 = min(m0 + 5u, p.m - 1u) * k4;
    let ra6 = min(m0 + 6u, p.m - 1u) * k4;
    let ra7 = min(m0 + 7u, p.m - 1u) * k4;
    var v00 = vec4<f32>(0.0); var v01 = vec4<f32>(0.0);
    var v10 = vec4<f32>(0.0); var v11 = vec4<f32>(0.0);
    var v20 = vec4<f32>(0.0); var v21 = vec4<f32>(0.0);
    var v30 = vec4<f32>(0.0); var v31 = vec4<f32>(0.0);
    var v40 = vec4<f32>(0.0); var v41 = vec4<f32>(0.0);
    var v50 = vec4<f32>(0.0); var v51 = vec4<f32>(0.0);
    var v60 = vec4<f32>(0.0); var v61 = vec4<f32>(0.0);
    var v70 = vec4<f32>(0.0); var v71 = vec4<f32>(0.0);
    for (var k = 0u; k < k4; k++) {
        let a0 = a[ra0 + k];
        let a1 = a[ra1 + k];
        let a2 = a[ra2 + k];
        let a3 = a[ra3 + k];
        let a4 = a[ra4 + k];
        let a5 = a[ra5 + k];
        let a6 = a[ra6 + k];
        let a7 = a[ra7 + k];
        let b00 = b[(k * 4u + 0u) * n4 + cb0];
        let b01 = b[(k * 4u + 0u) * n4 + cb1];
        let b10 = b[(k * 4u + 1u) * n4 + cb0];
        let b11 = b[(k * 4u + 1u) * n4 + cb1];
        let b20 = b[(k * 4u + 2u) * n4 + cb0];
        let b21 = b[(k * 4u + 2u) * n4 + cb1];
        let b30 = b[(k * 4u + 3u) * n4 + cb0];
        let b31 = b[(k * 4u + 3u) * n4 + cb1];
        v00 += a0.x * b00 + a0.y * b10 + a0.z * b20 + a0.w * b30;
        v01 += a0.x * b01 + a0.y * b11 + a0.z * b21 + a0.w * b31;
        v10 += a1.x * b00 + a1.y * b10 + a1.z * b20 + a1.w * b30;
        v11 += a1.x * b01 + a1.y * b11 + a1.z * b21 + a1.w * b31;
        v20 += a2.x * b00 + a2.y * b10 + a2.z * b20 + a2.w * b30;
        v21 += a2.x * b01 + a2.y * b11 + a2.z * b21 + a2.w * b31;
        v30 += a3.x * b00 + a3.y * b10 + a3.z * b20 + a3.w * b30;
        v31 += a3.x * b01 + a3.y * b11 + a3.z * b21 + a3.w * b31;
        v40 += a4.x * b00 + a4.y * b10 + a4.z * b20 + a4.w * b30;
        v41 += a4.x * b01 + a4.y * b11 + a4.z * b21 + a4.w * b31;
        v50 += a5.x * b00 + a5.y * b10 + a5.z * b20 + a5.w * b30;
        v51 += a5.x * b01 + a5.y * b11 + a5.z * b21 + a5.w * b31;
        v60 += a6.x * b00 + a6.y * b10 + a6.z * b20 + a6.w * b30;
        v61 += a6.x * b01 + a6.y * b11 + a6.z * b21 + a6.w * b31;
        v70 += a7.x * b00 + a7.y * b10 + a7.z * b20 + a7.w * b30;
        v71 += a7.x * b01 + a7.y * b11 + a7.z * b21 + a7.w * b31;
    }
    store4(m0 + 0u, n0, v00);
    store4(m0 + 0u, n0 + 4u, v01);
    store4(m0 + 1u, n0, v10);
    store4(m0 + 1u, n0 + 4u, v11);
    store4(m0 + 2u, n0, v20);
    store4(m0 + 2u, n0 + 4u, v21);
    store4(m0 + 3u, n0, v30);
    store4(m0 + 3u, n0 + 4u, v31);
    store4(m0 + 4u, n0, v40);
    store4(m0 + 4u, n0 + 4u, v41);
    store4(m0 + 5u, n0, v50);
    store4(m0 + 5u, n0 + 4u, v51);
    store4(m0 + 6u, n0, v60);
    store4(m0 + 6u, n0 + 4u, v61);
    store4(m0 + 7u, n0, v70);
    store4(m0 + 7u, n0 + 4u, v71);
}

@compute @workgroup_size(8, 8, 1)
fn tn(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let m0 = wid.y * 64u + lid.y * 8u;
    let n0 = wid.x * 64u + lid.x * 8u;
    if (m0 >= p.m || n0 >= p.n) {
        return;
    }
    let m4 = p.m / 4u;
    let n4 = p.n / 4u;
    let ca0 = min(m0 / 4u, m4 - 1u);
    let ca1 = min(m0 / 4u + 1u, m4 - 1u);
    let cb0 = min(n0 / 4u, n4 - 1u);
    let cb1 = min(n0 / 4u + 1u, n4 - 1u);
    var v00 = vec4<f32>(0.0); var v01 = vec4<f32>(0.0);
    var v10 = vec4<f32>(0.0); var v11 = vec4<f32>(0.0);
    var v20 = vec4<f32>(0.0); var v21 = vec4<f32>(0.0);
    var v30 = vec4<f32>(0.0); var v31 = vec4<f32>(0.0);
    var v40 = vec4<f32>(0.0); var v41 = vec4<f32>(0.0);
    var v50 = vec4<f32>(0.0); var v51 = vec4<f32>(0.0);
    var v60 = vec4<f32>(0.0); var v61 = vec4<f32>(0.0);
    var v70 = vec4<f32>(0.0); var v71 = vec4<f32>(0.0);
    for (var k = 0u; k < p.k; k++) {
        let a0 = a[k * m4 + ca0];
        let a1 = a[k * m4 + ca1];
        let b0 = b[k * n4 + cb0];
        let b1 = b[k * n4 + cb1];
        v00 += a0.x * b0; v01 += a0.x * b1;
        v10 += a0.y * b0; v11 += a0.y * b1;
        v20 += a0.z * b0; v21 += a0.z * b1;
        v30 += a0.w * b0; v31 += a0.w * b1;
        v40 += a1.x * b0; v41 += a1.x * b1;
        v50 += a1.y * b0; v51 += a1.y * b1;
        v60 += a1.z * b0; v61 += a1.z * b1;
        v70 += a1.w * b0; v71 += a1.w * b1;
    }
    store4(m0 + 0u, n0, v00);
    store4(m0 + 0u, n0 + 4u, v01);
    store4(m0 + 1u, n0, v10);
    store4(m0 + 1u, n0 + 4u, v11);
    store4(m0 + 2u, n0, v20);
    store4(m0 + 2u, n0 + 4u, v21);
    store4(m0 + 3u, n0, v30);
    store4(m0 + 3u, n0 + 4u, v31);
    store4(m0 + 4u, n0, v40);
    store4(m0 + 4u, n0 + 4u, v41);
    store4(m0 + 5u, n0, v50);
    store4(m0 + 5u, n0 + 4u, v51);
    store4(m0 + 6u, n0, v60);
    store4(m0 + 6u, n0 + 4u, v61);
    store4(m0 + 7u, n0, v70);
    store4(m0 + 7u, n0 + 4u, v71);
}
