// Prefix tokens: m learnable tokens shared by the batch, before the L tokens.

struct Params {
    n: u32,
    m: u32,
    l: u32,
    d: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
// concat: p [m, d]; backward: dy [B, m + L, d]
@group(0) @binding(1) var<storage, read> src0: array<f32>;
// concat: x [B, L, d]
@group(0) @binding(2) var<storage, read> src1: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(256)
fn concat(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 256u + lid.x;
    if (i < p.n) {
        let c = i % p.d;
        let t = (i / p.d) % (p.m + p.l);
        let b = i / (p.d * (p.m + p.l));
        if (t < p.m) {
            y[i] = src0[t * p.d + c];
        } else {
            y[i] = src1[(b * p.l + t - p.m) * p.d + c];
        }
    }
}

// dx [B, L, d] = dy[:, m:, :]
@compute @workgroup_size(256)
fn backward_dx(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 256u + lid.x;
    if (i < p.n) {
        let c = i % p.d;
        let t = (i / p.d) % p.l;
        let b = i / (p.d * p.l);
        y[i] = src0[(b * (p.m + p.l) + p.m + t) * p.d + c];
    }
}
