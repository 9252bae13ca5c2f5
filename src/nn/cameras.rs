//! The six fixed input cameras of StdGEN (`slrm/cameras.npy`).
//!
//! The model was trained on exactly these vectors, float16 rounding included (0.70703125 for sqrt(1/2),
//! subnormal off-diagonals, signed zeros), so they are built in verbatim rather than recomputed from
//! azimuths: a recomputed camera differs in the last bits and the camera embedding would drift with it.

/// Number of input views.
pub const N_VIEWS: usize = 6;
/// Floats per camera: 3x4 camera-to-world (row-major) + fx, fy, cx, cy.
pub const CAMERA_DIM: usize = 16;
/// Azimuth of each view in degrees (elevation 0, z up); view 0 looks at the character from +x.
pub const AZIMUTHS_DEG: [f32; N_VIEWS] = [0.0, 45.0, 90.0, 180.0, 270.0, 315.0];

/// The input cameras, one row per view in [`AZIMUTHS_DEG`] order (OpenGL camera-to-world, radius
/// 4.4765625, normalised intrinsics fx = fy = 1.8662109, cx = cy = 0.5), bit-equal to the float32 cast of
/// the float16 `cameras.npy` the reference feeds the model.
pub const INPUT_CAMERAS: [[f32; CAMERA_DIM]; N_VIEWS] = [
    // azimuth 0 deg
    [
        -0.0,
        -5.9604645e-08,
        1.0,
        4.4765625,
        1.0,
        -0.0,
        0.0,
        0.0,
        -0.0,
        1.0,
        5.9604645e-08,
        -0.0,
        1.8662109,
        1.8662109,
        0.5,
        0.5,
    ],
    // azimuth 45 deg
    [
        -0.70703125,
        1.1920929e-07,
        0.70703125,
        3.1660156,
        0.70703125,
        -1.7881393e-07,
        0.70703125,
        3.1660156,
        2.3841858e-07,
        1.0,
        5.9604645e-08,
        -0.0,
        1.8662109,
        1.8662109,
        0.5,
        0.5,
    ],
    // azimuth 90 deg
    [
        -1.0,
        -0.0,
        1.1920929e-07,
        0.0,
        1.1920929e-07,
        -1.1920929e-07,
        1.0,
        4.4765625,
        0.0,
        1.0,
        1.1920929e-07,
        0.0,
        1.8662109,
        1.8662109,
        0.5,
        0.5,
    ],
    // azimuth 180 deg
    [
        5.9604645e-08,
        5.9604645e-08,
        -1.0,
        -4.4765625,
        -1.0,
        5.9604645e-08,
        -5.9604645e-08,
        0.0,
        5.9604645e-08,
        1.0,
        -5.9604645e-08,
        0.0,
        1.8662109,
        1.8662109,
        0.5,
        0.5,
    ],
    // azimuth 270 deg
    [
        1.0,
        -0.0,
        1.1920929e-07,
        0.0,
        1.1920929e-07,
        1.1920929e-07,
        -1.0,
        -4.4765625,
        -0.0,
        1.0,
        1.1920929e-07,
        0.0,
        1.8662109,
        1.8662109,
        0.5,
        0.5,
    ],
    // azimuth 315 deg
    [
        0.70703125,
        1.1920929e-07,
        0.70703125,
        3.1660156,
        0.70703125,
        1.7881393e-07,
        -0.70703125,
        -3.1660156,
        -2.3841858e-07,
        1.0,
        5.9604645e-08,
        -0.0,
        1.8662109,
        1.8662109,
        0.5,
        0.5,
    ],
];

/// The cameras flattened to `[6 * 16]`, the layout [`crate::nn::reference::CpuModel::forward`] takes.
pub fn input_cameras_flat() -> Vec<f32> {
    INPUT_CAMERAS.iter().flatten().copied().collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cameras_are_unit_rotations_on_the_equator() {
        for (v, c) in INPUT_CAMERAS.iter().enumerate() {
            let pos = [c[3], c[7], c[11]];
            let r = (pos[0] * pos[0] + pos[1] * pos[1] + pos[2] * pos[2]).sqrt();
            assert!((r - 4.4765625).abs() < 2e-3, "view {v}: radius {r}");
            assert!(pos[2].abs() < 1e-6, "view {v}: not on the equator");
            let az = pos[1].atan2(pos[0]).to_degrees().rem_euclid(360.0);
            assert!((az - AZIMUTHS_DEG[v]).abs() < 0.1, "view {v}: azimuth {az}");
        }
    }
}
