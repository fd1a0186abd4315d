//! Launcher of the matrix-product shaders (matmul.wgsl, matmul_tile128.wgsl,
//! matmul_vec4.wgsl, matmul_subgroup.wgsl; `kernel` picks one per product):
//! `C = relu?(alpha·op(A)·op(B) + bias) (+ C)`,
//! with row chunking (bindings over the adapter's max binding size) and
//! split-K for the reductions over the batch (dW = dYᵀ·X), whose partial
//! products are summed in a fixed order by `reduce::colsum`.

use super::reduce;
use crate::device::runtime::{Access::*, Kernel, Runtime, Slice};
use crate::device::tensor::GpuTensor;

pub const MATMUL: Kernel = Kernel {
    name: "matmul",
    src: include_str!("../../shaders/matmul.wgsl"),
    entry: "main",
    bindings: &[Read, Read, Read, ReadWrite],
};

const VEC4_SRC: &str = include_str!("../../shaders/matmul_vec4.wgsl");
const VEC4_BINDINGS: &[crate::device::runtime::Access] = &[Read, Read, Read, ReadWrite];
pub const MATMUL_NT4: Kernel = Kernel {
    name: "matmul_vec4",
    src: VEC4_SRC,
    entry: "nt",
    bindings: VEC4_BINDINGS,
};
pub const MATMUL_NN4: Kernel = Kernel {
    name: "matmul_vec4",
    src: VEC4_SRC,
    entry: "nn",
    bindings: VEC4_BINDINGS,
};
pub const MATMUL_TN4: Kernel = Kernel {
    name: "matmul_vec4",
    src: VEC4_SRC,
    entry: "tn",
    bindings: VEC4_BINDINGS,
};

pub const MATMUL_TILE128: Kernel = Kernel {
    name: "matmul_tile128",
    src: include_str!("../../shaders/matmul_tile128.wgsl"),
    entry: "main",
    bindings: &[Read, Read, Read, ReadWrite],
};

const SUBGROUP_SRC: &str = include_str!("../../shaders/matmul_subgroup.wgsl");
pub const MATMUL_NT_SG: Kernel = Kernel {
    name: "matmul_subgroup",
    src: SUBGROUP_SRC,
    entry: "nt",
    bindings: VEC4_BINDINGS,
};
pub const MATMUL_NN_SG: Kernel = Kernel {
    name: "matmul_subgroup",
    src: SUBGROUP_SRC,
    entry: "nn",
    bindings: VEC4_BINDINGS,
};
pub const MATMUL_TN_SG: Kernel = Kernel {
    name: "matmul_subgroup",
    src: SUBGROUP_SRC,
    entry: "tn",
    bindings: VEC4_BINDINGS,
};

/// Output tile (rows, columns) of one workgroup of each family; the
/// subgroup one is scripts/gen_matmul_subgroup.py's GROUP_ROWS x GROUP_COLS.
const TILE: usize = 64;
const TILE128: usize = 128;
const SG_TILE: (usize, usize) = (128, 64);

/// The kernel for this layout and these sizes, and its output tile. CPU
/// adapters (lavapipe) get register tiles that read vec4s when the
/// contiguous dimensions allow it: with subgroups of 8, the version whose
/// lanes share rows of A through broadcasts (matmul_subgroup.wgsl), else
/// matmul_vec4.wgsl. Everything else takes shared-memory tiles: matmul.wgsl's
/// 64x64, or on GPUs matmul_tile128.wgsl's 128x128 when chosen.
fn kernel(rt: &Runtime, g: &Gemm) -> (&'static Kernel, (usize, usize)) {
    let vec4 = rt.cpu_style()
        && match (g.a_t, g.b_t) {
            (false, true) => g.k % 4 == 0,
            (false, false) => g.k % 4 == 0 && g.n % 4 == 0,
            (true, false) => g.m % 4 == 0 && g.n % 4 == 0,
            (true, true) => false,
        };
    if !vec4 {
        if !rt.cpu_style() && rt.gpu_tile128() {
            return (&MATMUL_TILE128, (TILE128, TILE128));
        }
        return (&MATMUL, (TILE, TILE));
    }
    // Lanes split the columns 8 ways; with fewer than 32 columns most lanes
    // would load and multiply clamped copies, while the vec4 kernel's
    // idle invocations return at once.
    let sg = rt.subgroup_kernels() && g.n >= 32;
    let k = match (g.a_t, g.b_t, sg) {
        (false, true, true) => &MATMUL_NT_SG,
        (false, false, true) => &MATMUL_NN_SG,
        (true, false, true) => &MATMUL_TN_SG,
        (false, true, false) => &MATMUL_NT4,
        (false, false, false) => &MATMUL_NN4,
        _ => &MATMUL_TN4,
    };
    (k, if sg { SG_TILE } else { (TILE, TILE) })
}

/// One product. `a` is stored `[m, k]`, or `[k, m]` when `a_t`; `b` is
/// stored `[k, n]`, or `[n, k]` when `b_t`; `c` is `[m, n]`.
pub struct Gemm<'a> {
    pub a: &'a GpuTensor,
    pub a_t: bool,
    pub b: &'a GpuTensor,
    pub b_t: bool,
    pub m: usize,
    pub n: usize,
    pub k: usize,
    pub bias: Option<&'a GpuTensor>,
    pub relu: bool,
    pub alpha: f32,
    pub accumulate: bool,
}

impl<'a> Gemm<'a> {
    pub fn new(
        a: &'a GpuTensor,
        a_t: bool,
        b: &'a GpuTensor,
        b_t: bool,
        m: usize,
        n: usize,
        k: usize,
    ) -> Self {
        assert_eq!(a.numel(), m * k, "matmul: A is {:?}, want {m}x{k}", a.shape);
        assert_eq!(b.numel(), k * n, "matmul: B is {:?}, want {k}x{n}", b.shape);
        Gemm {
            a,
            a_t,
            b,
            b_t,
            m,
            n,
            k,
            bias: None,
            relu: false,
            alpha: 1.0,
            accumulate: false,
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn launch(
    rt: &Runtime,
    dummy: &GpuTensor,
    g: &Gemm,
    a: Slice,
    b: Slice,
    c: Slice,
    m: usize,
    k: usize,
    accumulate: bool,
) {
    let (a_sm, a_sk) = if g.a_t { (1, g.m) } else { (k, 1) };
    let (b_sk, b_sn) = if g.b_t { (1, k) } else { (g.n, 1) };
    let flags = g.bias.is_some() as u32 | (g.relu as u32) << 1 | (accumulate as u32) << 2;
    let bias = Slice::whole(g.bias.unwrap_or(dummy));
    let params = [
        m as u32,
        g.n as u32,
        k as u32,
        flags,
        a_sm as u32,
        a_sk as u32,
        b_sk as u32,
        b_sn as u32,
        g.alpha.to_bits(),
        0,
        0,
        0,
    ];
    let (kernel, (tile_m, tile_n)) = kernel(rt, g);
    rt.dispatch(
        kernel,
        &params,
        &[a, b, bias, c],
        [g.n.div_ceil(tile_n) as u32, m.div_ceil(tile_m) as u32, 1],
    );
}

/// Records the product into `c` (which must be `[m, n]`).
pub fn gemm_into(rt: &Runtime, dummy: &GpuTensor, g: &Gemm, c: &GpuTensor) {
    assert_eq!(c.numel(), g.m * g.n, "matmul: C shape");
    if g.m == 0 || g.n == 0 {
        return;
    }
    if !g.a_t {
        // Rows of A and C are independent: chunk them.
        for (s, cnt) in rt.row_chunks(g.m, &[g.k * 4, g.n * 4], 1) {
            launch(
                rt,
                dummy,
                g,
                Slice::rows(g.a, g.k, s, cnt),
                Slice::whole(g.b),
                Slice::rows(c, g.n, s, cnt),
                cnt,
                g.k,
                g.accumulate,
            );
        }
        return;
    }
    assert!(
        !g.b_t,
        "matmul: transposed A with transposed B is not supported"
    );
    assert!(
        g.bias.is_none() && !g.relu,
        "matmul: no epilogue on a reduction over K"
    );
    // Reduction over K rows (A [k, m], B [k, n]): split K into pieces so the
    // grid fills the device, each piece into its own partial product.
    let tiles = g.m.div_ceil(TILE) * g.n.div_ceil(TILE);
    let want = (512 / tiles.max(1)).clamp(1, g.k.div_ceil(256).max(1));
    let per = g.k.div_ceil(want).div_ceil(64) * 64;
    let mut pieces: Vec<(usize, usize)> = Vec::new();
    for (s, cnt) in rt.row_chunks(g.k, &[g.m * 4, g.n * 4], 64) {
        let mut o = 0;
        while o < cnt {
            let len = per.min(cnt - o);
            pieces.push((s + o, len));
            o += len;
        }
    }
    if pieces.len() <= 1 {
        launch(
            rt,
            dummy,
            g,
            Slice::whole(g.a),
            Slice::whole(g.b),
            Slice::whole(c),
            g.m,
            g.k,
            g.accumulate,
        );
        return;
    }
    let mn = g.m * g.n;
    // Partial rows padded to 64 floats: every piece's binding offset stays 256-byte aligned.
    let ld = mn.div_ceil(64) * 64;
    let partial = rt.alloc(&[pieces.len(), ld]);
    for (i, &(s, cnt)) in pieces.iter().enumerate() {
        launch(
            rt,
            dummy,
            g,
            Slice::rows(g.a, g.m, s, cnt),
            Slice::rows(g.b, g.n, s, cnt),
            Slice {
                buf: partial.buffer(),
                offset: (i * ld * 4) as u64,
                size: (mn * 4) as u64,
            },
            g.m,
            cnt,
            false,
        );
    }
    reduce::colsum_into(rt, &partial, pieces.len(), mn, ld, 0, c, 1.0, g.accumulate);
}

pub fn gemm(rt: &Runtime, dummy: &GpuTensor, g: &Gemm, shape: &[usize]) -> GpuTensor {
    let c = rt.alloc(shape);
    gemm_into(rt, dummy, g, &c);
    c
}
