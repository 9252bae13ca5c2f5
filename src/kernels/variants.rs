//! The kernels build.rs expands from templates (`shaders/templates/<template>.wgsl`) and their parameters: the
//! broadcast family (matmul, conv2d, attention), whose subgroup lanes must be constant expressions, hence
//! unrolled code, and one variant per weight element type (`W16`: f32 or f16 weights) of every matmul and
//! conv2d kernel.
//!
//! build.rs includes this file (`#[path]`) to expand the templates, and the host code takes its tile sizes
//! from the same constants, so a kernel and the dispatch that covers it cannot drift. Plain constants and
//! `const fn`s only: build.rs compiles the file on its own, without the crate or any dependency.

/// A broadcast matmul kernel (or conv2d, an implicit GEMM: rows are output pixels, columns output channels):
/// `threads` threads compute `rows` rows x `threads * COLS_PER_THREAD` columns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MatmulBroadcast {
    /// Kernel name (the generated module, and the Vulkan debug label `<name>.main`).
    pub name: &'static str,
    /// Rows of y per workgroup (`ROWS` in the template).
    pub rows: u32,
    /// Threads per workgroup, a multiple of the 8 broadcast lanes (`THREADS` in the template).
    pub threads: u32,
    /// 1: the weights are f16 pairs packed in u32, 0: f32 (`W16` in the template).
    pub w16: u32,
}

impl MatmulBroadcast {
    /// Columns per thread: fixed by the template, which keeps them in `vec4` registers.
    pub const COLS_PER_THREAD: u32 = 4;

    /// Columns of y per workgroup.
    pub const fn cols(&self) -> u32 {
        self.threads * Self::COLS_PER_THREAD
    }
}

/// 64 x 256 tiles, for layers of 192 columns or more.
pub const MATMUL_BROADCAST: MatmulBroadcast = MatmulBroadcast {
    name: "matmul_broadcast",
    rows: 64,
    threads: 64,
    w16: 0,
};

/// 64 x 64 tiles, for the decoder's 64-wide layers.
pub const MATMUL_BROADCAST_NARROW: MatmulBroadcast = MatmulBroadcast {
    name: "matmul_broadcast_narrow",
    rows: 64,
    threads: 16,
    w16: 0,
};

/// [`MATMUL_BROADCAST`] reading f16 weights.
pub const MATMUL_BROADCAST_F16: MatmulBroadcast = MatmulBroadcast {
    name: "matmul_broadcast_f16",
    w16: 1,
    ..MATMUL_BROADCAST
};

/// [`MATMUL_BROADCAST_NARROW`] reading f16 weights.
pub const MATMUL_BROADCAST_NARROW_F16: MatmulBroadcast = MatmulBroadcast {
    name: "matmul_broadcast_narrow_f16",
    w16: 1,
    ..MATMUL_BROADCAST_NARROW
};

/// conv2d's implicit GEMM in the broadcast scheme, 128 pixels x 128 output channels, for layers of 96
/// channels or more. Measured on lavapipe (BENCHMARKS.md, 2026-12-22) against 64x256, 32x256 and 64x128
/// tiles: as fast or faster at 1280 and 512 channels, and 1.5x faster at 320, where 256-wide tiles leave
/// 3/8 of their channels idle.
pub const CONV2D_BROADCAST: MatmulBroadcast = MatmulBroadcast {
    name: "conv2d_broadcast",
    rows: 128,
    threads: 32,
    w16: 0,
};

/// 128 pixels x 32 output channels, for the narrower layers (the tiny UNets' 32 and 64 channels, conv_out's
/// 4 or 8). Measured against 64x64, 32x64, 64x32 and 128x64 tiles: as fast at 64 channels, 2x the 64-wide
/// tiles at 4.
pub const CONV2D_BROADCAST_NARROW: MatmulBroadcast = MatmulBroadcast {
    name: "conv2d_broadcast_narrow",
    rows: 128,
    threads: 8,
    w16: 0,
};

/// [`CONV2D_BROADCAST`] reading f16 weights.
pub const CONV2D_BROADCAST_F16: MatmulBroadcast = MatmulBroadcast {
    name: "conv2d_broadcast_f16",
    w16: 1,
    ..CONV2D_BROADCAST
};

/// [`CONV2D_BROADCAST_NARROW`] reading f16 weights.
pub const CONV2D_BROADCAST_NARROW_F16: MatmulBroadcast = MatmulBroadcast {
    name: "conv2d_broadcast_narrow_f16",
    w16: 1,
    ..CONV2D_BROADCAST_NARROW
};

/// A broadcast attention kernel: `threads` threads with `queries_per_thread` queries each.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AttentionBroadcast {
    /// Kernel name (the generated module, and the Vulkan debug label `<name>.main`).
    pub name: &'static str,
    /// Threads per workgroup (`THREADS` in the template).
    pub threads: u32,
    /// Queries each thread keeps in registers (`QUERIES` in the template).
    pub queries_per_thread: u32,
}

impl AttentionBroadcast {
    /// Queries per workgroup.
    pub const fn queries(&self) -> u32 {
        self.threads * self.queries_per_thread
    }
}

/// 64 threads with 4 queries each.
pub const ATTENTION_BROADCAST: AttentionBroadcast = AttentionBroadcast {
    name: "attention_broadcast",
    threads: 64,
    queries_per_thread: 4,
};

// Each 8 steps of k (matmul) or 8 keys (attention) come from lanes 0-7 of a subgroup, so a workgroup is
// whole groups of 8 lanes.
const _: () = assert!(
    MATMUL_BROADCAST.threads % 8 == 0
        && MATMUL_BROADCAST_NARROW.threads % 8 == 0
        && MATMUL_BROADCAST_F16.threads % 8 == 0
        && MATMUL_BROADCAST_NARROW_F16.threads % 8 == 0
        && CONV2D_BROADCAST.threads % 8 == 0
        && CONV2D_BROADCAST_NARROW.threads % 8 == 0
        && CONV2D_BROADCAST_F16.threads % 8 == 0
        && CONV2D_BROADCAST_NARROW_F16.threads % 8 == 0
        && ATTENTION_BROADCAST.threads % 8 == 0
);

/// One kernel to expand: its name, its template and the values of the template's parameters.
#[derive(Debug, Clone, Copy)]
pub struct Variant {
    /// Kernel name; build.rs writes `<name>.wgsl` to `OUT_DIR` and a generated module of that name.
    pub name: &'static str,
    /// Template file stem under `shaders/templates/`.
    pub template: &'static str,
    /// `(parameter, value)` pairs, named as the template writes them (`${ROWS}`).
    pub params: &'static [(&'static str, u32)],
}

/// The template parameters of a broadcast matmul or conv2d variant.
const fn broadcast_params(v: MatmulBroadcast) -> [(&'static str, u32); 3] {
    [("ROWS", v.rows), ("THREADS", v.threads), ("W16", v.w16)]
}

/// Every kernel build.rs expands (the permutation list).
pub const VARIANTS: &[Variant] = &[
    Variant {
        name: "matmul",
        template: "matmul",
        params: &[("W16", 0)],
    },
    Variant {
        name: "matmul_f16",
        template: "matmul",
        params: &[("W16", 1)],
    },
    Variant {
        name: "conv2d",
        template: "conv2d",
        params: &[("W16", 0)],
    },
    Variant {
        name: "conv2d_f16",
        template: "conv2d",
        params: &[("W16", 1)],
    },
    Variant {
        name: MATMUL_BROADCAST.name,
        template: "matmul_broadcast",
        params: &broadcast_params(MATMUL_BROADCAST),
    },
    Variant {
        name: MATMUL_BROADCAST_NARROW.name,
        template: "matmul_broadcast",
        params: &broadcast_params(MATMUL_BROADCAST_NARROW),
    },
    Variant {
        name: MATMUL_BROADCAST_F16.name,
        template: "matmul_broadcast",
        params: &broadcast_params(MATMUL_BROADCAST_F16),
    },
    Variant {
        name: MATMUL_BROADCAST_NARROW_F16.name,
        template: "matmul_broadcast",
        params: &broadcast_params(MATMUL_BROADCAST_NARROW_F16),
    },
    Variant {
        name: CONV2D_BROADCAST.name,
        template: "conv2d_broadcast",
        params: &broadcast_params(CONV2D_BROADCAST),
    },
    Variant {
        name: CONV2D_BROADCAST_NARROW.name,
        template: "conv2d_broadcast",
        params: &broadcast_params(CONV2D_BROADCAST_NARROW),
    },
    Variant {
        name: CONV2D_BROADCAST_F16.name,
        template: "conv2d_broadcast",
        params: &broadcast_params(CONV2D_BROADCAST_F16),
    },
    Variant {
        name: CONV2D_BROADCAST_NARROW_F16.name,
        template: "conv2d_broadcast",
        params: &broadcast_params(CONV2D_BROADCAST_NARROW_F16),
    },
    Variant {
        name: ATTENTION_BROADCAST.name,
        template: "attention_broadcast",
        params: &[
            ("THREADS", ATTENTION_BROADCAST.threads),
            ("QUERIES", ATTENTION_BROADCAST.queries_per_thread),
        ],
    },
];
