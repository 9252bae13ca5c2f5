//! Splitting the sparse lattice across storage bindings.
//!
//! The per-vertex semantics and deformation take 16 bytes per stored vertex, four times what the other
//! per-vertex arrays take, so they are the first to outgrow one storage binding (128 MiB on lavapipe and on
//! many integrated and mobile GPUs). They stay one buffer each, but the kernels that read them
//! (`layer_sdf`, `dual_vertices`) and the one that writes them (`scatter_samples`) are dispatched over
//! chunks of active bricks, each with a binding that is only a window of the buffer: the chunk's bricks and
//! every active brick a neighbour lookup from them can reach. Neighbours of brick `b` (x-major, z fastest)
//! lie within `reach = nb_y*nb_z + nb_z + 1` brick indices of `b`, and active bricks are stored in brick
//! order, so the window of bricks `first..end` is the active bricks with indices in
//! `bricks[first] - reach ..= bricks[end-1] + reach`. Every kernel computes each output from the same inputs
//! whatever the chunking, so the mesh is bit-identical to an unsplit run.

use crate::kernels::lattice::BRICK_VERTS;
use crate::{Error, Result};

/// Bytes per stored vertex of the widest per-vertex array (semantics and deformation: `vec4<f32>`).
pub const WIDE_BYTES_PER_VERTEX: u64 = 16;

/// One dispatch range of the split lattice, in active-brick (slot) units.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Chunk {
    /// First active brick dispatched.
    pub first: u64,
    /// One past the last active brick dispatched.
    pub end: u64,
    /// First active brick of the bound window.
    pub win_first: u64,
    /// One past the last active brick of the bound window.
    pub win_end: u64,
}

impl Chunk {
    /// Bricks in the bound window.
    pub fn window_bricks(&self) -> u64 {
        self.win_end - self.win_first
    }
}

/// Brick-index distance of the farthest of a brick's 26 neighbours for `nb` bricks per axis.
pub fn neighbour_reach(nb: [u32; 3]) -> u64 {
    u64::from(nb[1]) * u64::from(nb[2]) + u64::from(nb[2]) + 1
}

/// The window of active bricks `first..end` of `bricks` (sorted brick indices): every active brick within
/// `reach` brick indices of them.
fn window(bricks: &[u32], reach: u64, first: usize, end: usize) -> (usize, usize) {
    let lo = u64::from(bricks[first]).saturating_sub(reach);
    let hi = u64::from(bricks[end - 1]) + reach;
    let win_first = bricks.partition_point(|&b| u64::from(b) < lo);
    let win_end = bricks.partition_point(|&b| u64::from(b) <= hi);
    (win_first, win_end)
}

/// Splits the active bricks `bricks` (brick indices in increasing order, on a lattice of `nb` bricks per
/// axis) into chunks whose window of 16-byte vertex data fits `max_binding` bytes: one chunk covering
/// everything when it all fits, otherwise as few as the greedy split finds. Fails, naming the sizes, when
/// even one brick's window does not fit.
pub fn plan(bricks: &[u32], nb: [u32; 3], max_binding: u64) -> Result<Vec<Chunk>> {
    let n = bricks.len();
    if let Some(w) = bricks.windows(2).find(|w| w[0] >= w[1]) {
        return Err(Error::internal(format!(
            "active bricks out of order ({} before {})",
            w[0], w[1]
        )));
    }
    let brick_bytes = BRICK_VERTS * WIDE_BYTES_PER_VERTEX;
    let max_bricks = max_binding / brick_bytes;
    if n as u64 <= max_bricks {
        return Ok(vec![Chunk {
            first: 0,
            end: n as u64,
            win_first: 0,
            win_end: n as u64,
        }]);
    }
    let reach = neighbour_reach(nb);
    let mut chunks = Vec::new();
    let mut first = 0usize;
    while first < n {
        let (wf, we) = window(bricks, reach, first, first + 1);
        if (we - wf) as u64 > max_bricks {
            return Err(Error::OverBudget(format!(
                "active brick {} and the {} active bricks its neighbours may lie in need {} bytes of vertex semantics in one binding; the device binds at most {max_binding} bytes",
                bricks[first],
                we - wf - 1,
                (we - wf) as u64 * brick_bytes
            )));
        }
        // The window only grows with `end`: extend while it fits.
        let (mut end, mut win) = (first + 1, (wf, we));
        while end < n {
            let next = window(bricks, reach, first, end + 1);
            if (next.1 - next.0) as u64 > max_bricks {
                break;
            }
            end += 1;
            win = next;
        }
        chunks.push(Chunk {
            first: first as u64,
            end: end as u64,
            win_first: win.0 as u64,
            win_end: win.1 as u64,
        });
        first = end;
    }
    Ok(chunks)
}
