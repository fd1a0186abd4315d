// Limb embedding epilogue and its backward mask (the products are matmul launches).

struct Params {
    n: u32,
    d: u32,
    // limbs per sample (rows of the position table used)
    l: u32,
    _p0: u32,
    s: f32,
    _p1: u32,
    _p2: u32,
    _p3: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
// finish: pos [P, d]; mask_grad: dy [rows, d]
@group(0) @binding(1) var<storage, read> src: array<f32>;
// [rows] (1 = padded limb)
@group(0) @binding(2) var<storage, read> mask: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

// y = (y * scale + pos[row % L]) * (1 - mask[row]), in place on x·wᵀ + b
@compute @workgroup_size(256)
fn finish(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 256u + lid.x;
    if (i < p.n) {
        let row = i / p.d;
        let c = i % p.d;
        y[i] = (y[i] * p.s + src[(row % p.l) * p.d + c]) * (1.0 - mask[row]);
    }
}

// y = dy * (1 - mask[row])
@compute @workgroup_size(256)
fn mask_grad(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 256u + lid.x;
    if (i < p.n) {
        y[i] = src[i] * (1.0 - mask[i / p.d]);
    }
}
