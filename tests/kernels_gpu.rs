//! Every WGSL kernel against its CPU reference over odd sizes, on the GPU with validation on.

mod support;

use stdgen::gpu::Budget;
use stdgen::kernels::{cpu, scan::Scan};
use support::gpu::{with_gpu, Rng};

/// Sizes: 1, a prime, block size +-1, multi-level and a size needing a third level.
const SCAN_SIZES: &[u64] = &[1, 13, 1023, 1024, 1025, 4099, 1_048_577, 1_200_013];

#[test]
fn scan_matches_cpu_reference_exactly() {
    with_gpu(|gpu| {
        let budget = Budget::new(u64::MAX);
        let scan = Scan::new(gpu, &budget, *SCAN_SIZES.iter().max().unwrap()).unwrap();
        let mut rng = Rng(7);
        for &n in SCAN_SIZES {
            let values: Vec<u32> = (0..n).map(|_| (rng.next_u64() % 5) as u32).collect();
            let input = gpu.buffer_from("scan input", &values).unwrap();
            // Guard words after the n+1 outputs catch writes past the end.
            let out = gpu.buffer("scan output", (n + 1 + 4) * 4).unwrap();
            out.write(0, &vec![0xDEAD_BEEFu32; n as usize + 5]).unwrap();
            let mut rec = gpu.record("scan test");
            scan.record(&mut rec, &input, &out, n).unwrap();
            rec.submit().unwrap();
            let got: Vec<u32> = out.read(0, n as usize + 5).unwrap();
            let want = cpu::scan::scan(&values);
            assert_eq!(&got[..=n as usize], &want[..], "scan n={n}");
            assert!(
                got[n as usize + 1..].iter().all(|&g| g == 0xDEAD_BEEF),
                "scan n={n} wrote past its output"
            );
        }
    });
}
