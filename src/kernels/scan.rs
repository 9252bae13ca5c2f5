//! Exclusive prefix sum on the GPU (`shaders/scan.wgsl`): the building block of every stream compaction,
//! so outputs come in a deterministic order (no atomics).

use crate::gpu::{Budget, Buffer, Gpu, Recorder};
use crate::{check_params, kernel_def, Result};
use std::sync::Arc;

/// Values per block (256 threads x 4).
pub const BLOCK: u64 = 1024;

/// Push constants of both scan entry points.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
pub struct ScanParams {
    /// Number of values.
    pub n: u32,
    /// Whether `offsets` holds per-block offsets to add.
    pub has_offsets: u32,
    /// Padding.
    pub _p0: u32,
    /// Padding.
    pub _p1: u32,
}
check_params!(
    scan::block_sums,
    ScanParams {
        n,
        has_offsets,
        _p0,
        _p1
    }
);
check_params!(
    scan::scan_blocks,
    ScanParams {
        n,
        has_offsets,
        _p0,
        _p1
    }
);

/// Scratch buffers for scanning up to `capacity` values; reusable across submissions.
pub struct Scan {
    capacity: u64,
    levels: Vec<(Buffer, Buffer)>,
    dummy: Buffer,
}

impl Scan {
    /// Allocates scratch for scans of at most `capacity` values.
    pub fn new(gpu: &Gpu, budget: &Arc<Budget>, capacity: u64) -> Result<Scan> {
        let mut levels = Vec::new();
        let mut n = capacity;
        while n > BLOCK {
            let nb = n.div_ceil(BLOCK);
            let sums = gpu.buffer_in(budget, "scan block sums", nb * 4)?;
            let offs = gpu.buffer_in(budget, "scan block offsets", (nb + 1) * 4)?;
            levels.push((sums, offs));
            n = nb;
        }
        let dummy = gpu.buffer_in(budget, "scan no offsets", 16)?;
        Ok(Scan {
            capacity,
            levels,
            dummy,
        })
    }

    /// Records `out[0..n] = exclusive_scan(values[0..n])`, `out[n] = total`. `out` holds at least n+1 u32.
    pub fn record<'a>(
        &'a self,
        rec: &mut Recorder<'a>,
        values: &'a Buffer,
        out: &'a Buffer,
        n: u64,
    ) -> Result<()> {
        if n > self.capacity {
            return Err(crate::Error::internal(format!(
                "scan of {n} values exceeds capacity {}",
                self.capacity
            )));
        }
        let n32 = u32::try_from(n)
            .map_err(|_| crate::Error::OverBudget(format!("scan of {n} values exceeds u32")))?;
        self.record_level(rec, values, out, n32, 0)
    }

    fn record_level<'a>(
        &'a self,
        rec: &mut Recorder<'a>,
        values: &'a Buffer,
        out: &'a Buffer,
        n: u32,
        level: usize,
    ) -> Result<()> {
        let max = rec_max(rec);
        let groups = super::groups_for(n as u64, BLOCK, max)?;
        let p = |has_offsets| ScanParams {
            n,
            has_offsets,
            _p0: 0,
            _p1: 0,
        };
        if n as u64 <= BLOCK {
            return rec.dispatch_groups(
                &kernel_def!(scan::scan_blocks),
                &[values.all(), out.all(), self.dummy.all()],
                &p(0),
                groups,
            );
        }
        let (sums, offs) = &self.levels[level];
        let nb = (n as u64).div_ceil(BLOCK) as u32;
        rec.dispatch_groups(
            &kernel_def!(scan::block_sums),
            &[values.all(), sums.all()],
            &p(0),
            groups,
        )?;
        self.record_level(rec, sums, offs, nb, level + 1)?;
        rec.dispatch_groups(
            &kernel_def!(scan::scan_blocks),
            &[values.all(), out.all(), offs.all()],
            &p(1),
            groups,
        )
    }
}

fn rec_max(rec: &Recorder<'_>) -> [u32; 3] {
    rec.gpu().info().limits.max_compute_work_group_count
}
