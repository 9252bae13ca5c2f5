//! The gaze contract: how far each iris may move inside its eye opening, and the VRM-1.0-`lookAt`-style
//! piecewise-linear range maps from a look direction to an iris offset.
//!
//! Image space: `x` right, `y` down, pixels; UV is pixels divided by the image size (`v` down). A look
//! direction is `yaw_deg` (> 0: the character looks to its own left, which is image right in a front view)
//! and `pitch_deg` (> 0: up). As in VRM 1.0 `lookAt` (`rangeMapHorizontalInner/Outer`,
//! `rangeMapVerticalDown/Up`, each `{inputMaxValue, outputScale}`), a map sends an angle magnitude `a` to
//! `min(a, inputMaxValue) / inputMaxValue * outputScale`; "outer" is the eye moving away from the nose.

use serde::Serialize;

/// One VRM-style range map: `min(|angle|, input_max_deg) / input_max_deg * output_scale`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RangeMap {
    /// Angle (degrees) at which the output saturates.
    pub input_max_deg: f32,
    /// Output at saturation: the iris offset magnitude in UV units.
    pub output_scale: f32,
}

impl RangeMap {
    /// The output for an angle magnitude (the sign is ignored).
    pub fn map(&self, angle_deg: f32) -> f32 {
        if self.input_max_deg.is_nan() || self.input_max_deg <= 0.0 || !angle_deg.is_finite() {
            return 0.0;
        }
        angle_deg.abs().min(self.input_max_deg) / self.input_max_deg * self.output_scale
    }
}

/// Largest whole-pixel iris offsets in each image direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Travel {
    /// Towards image left (-x).
    pub left: u32,
    /// Towards image right (+x).
    pub right: u32,
    /// Towards image top (-y).
    pub up: u32,
    /// Towards image bottom (+y).
    pub down: u32,
}

/// Suggested angle ranges (VRM lookAt input maxima), degrees.
pub const SUGGESTED_YAW_DEG: f32 = 30.0;
/// Suggested pitch range up and down, degrees.
pub const SUGGESTED_PITCH_DEG: f32 = 20.0;

/// The gaze contract of one eye.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EyeGaze {
    /// True for the eye on the image's right (the character's left eye in a front view).
    pub image_right: bool,
    /// Centroid of the eye opening, pixels.
    pub eye_centre_px: [f32; 2],
    /// Centroid of the eye opening, UV.
    pub eye_centre_uv: [f32; 2],
    /// The eye centre in the model frame (when the caller gave the pixel -> model transform).
    pub eye_centre_model: Option<[f32; 3]>,
    /// Centre of the fitted iris ellipse, pixels.
    pub iris_centre_px: [f32; 2],
    /// Semi-axes (horizontal, vertical) of the fitted iris ellipse, pixels.
    pub iris_semi_axes_px: [f32; 2],
    /// Centre of the fitted iris ellipse, UV.
    pub iris_centre_uv: [f32; 2],
    /// Semi-axes of the fitted iris ellipse, UV.
    pub iris_semi_axes_uv: [f32; 2],
    /// Largest offsets (pixels) that keep every visible iris pixel inside the eye-opening mask.
    pub travel_px: Travel,
    /// Horizontal map away from the nose.
    pub horizontal_outer: RangeMap,
    /// Horizontal map towards the nose.
    pub horizontal_inner: RangeMap,
    /// Vertical map looking up.
    pub vertical_up: RangeMap,
    /// Vertical map looking down.
    pub vertical_down: RangeMap,
}

impl EyeGaze {
    /// The iris UV offset for a look direction (see the module docs): `[du, dv]`, `dv < 0` moves the iris
    /// up. A shader samples the iris layer at `uv - offset`.
    pub fn gaze_offset(&self, yaw_deg: f32, pitch_deg: f32) -> [f32; 2] {
        // Looking to the character's left moves both irises to image right; for the image-right eye that
        // is away from the nose.
        let du = if yaw_deg >= 0.0 {
            let m = if self.image_right {
                &self.horizontal_outer
            } else {
                &self.horizontal_inner
            };
            m.map(yaw_deg)
        } else {
            let m = if self.image_right {
                &self.horizontal_inner
            } else {
                &self.horizontal_outer
            };
            -m.map(yaw_deg)
        };
        let dv = if pitch_deg >= 0.0 {
            -self.vertical_up.map(pitch_deg)
        } else {
            self.vertical_down.map(pitch_deg)
        };
        [du, dv]
    }
}

/// The gaze contract: both eyes, or why there is none.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GazeContract {
    /// Whether the eyes were found (false: `eyes` is empty and `reason` says why).
    pub available: bool,
    /// Why not, when unavailable.
    pub reason: Option<String>,
    /// Image size the pixel values refer to.
    pub image_size: [u32; 2],
    /// Suggested yaw range, +-degrees.
    pub suggested_yaw_deg: f32,
    /// Suggested pitch range, +-degrees.
    pub suggested_pitch_deg: f32,
    /// Image-left eye first.
    pub eyes: Vec<EyeGaze>,
}

impl GazeContract {
    /// `gaze_offset` of every eye (image-left first).
    pub fn gaze_offsets(&self, yaw_deg: f32, pitch_deg: f32) -> Vec<[f32; 2]> {
        self.eyes
            .iter()
            .map(|e| e.gaze_offset(yaw_deg, pitch_deg))
            .collect()
    }
}

/// Largest whole-pixel shifts (at most `limit`) of the `iris` pixels in each direction that keep every
/// shifted pixel inside the eye opening (`inside(x, y)`) and at least one pixel inside the `w x h` image,
/// so the iris layer keeps a transparent border wider than the travel. Each direction stops at the first
/// shift that fails.
pub fn travel(
    iris: &[(i64, i64)],
    inside: &dyn Fn(i64, i64) -> bool,
    w: i64,
    h: i64,
    limit: u32,
) -> Travel {
    let go = |dx: i64, dy: i64| -> u32 {
        let mut k = 0u32;
        while k < limit {
            let s = k as i64 + 1;
            let ok = iris.iter().all(|&(x, y)| {
                let (nx, ny) = (x + dx * s, y + dy * s);
                nx >= 1 && ny >= 1 && nx < w - 1 && ny < h - 1 && inside(nx, ny)
            });
            if !ok {
                break;
            }
            k += 1;
        }
        k
    };
    Travel {
        left: go(-1, 0),
        right: go(1, 0),
        up: go(0, -1),
        down: go(0, 1),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn eye(image_right: bool) -> EyeGaze {
        let m = |s| RangeMap {
            input_max_deg: 30.0,
            output_scale: s,
        };
        EyeGaze {
            image_right,
            eye_centre_px: [0.0; 2],
            eye_centre_uv: [0.0; 2],
            eye_centre_model: None,
            iris_centre_px: [0.0; 2],
            iris_semi_axes_px: [0.0; 2],
            iris_centre_uv: [0.0; 2],
            iris_semi_axes_uv: [0.0; 2],
            travel_px: Travel {
                left: 0,
                right: 0,
                up: 0,
                down: 0,
            },
            horizontal_outer: m(0.04),
            horizontal_inner: m(0.02),
            vertical_up: RangeMap {
                input_max_deg: 20.0,
                output_scale: 0.01,
            },
            vertical_down: RangeMap {
                input_max_deg: 20.0,
                output_scale: 0.03,
            },
        }
    }

    #[test]
    fn range_maps_are_piecewise_linear_and_saturate() {
        let r = eye(true);
        assert_eq!(r.gaze_offset(0.0, 0.0), [0.0, -0.0]);
        // Outer for the image-right eye looking right, inner looking left; half way is half the scale.
        assert!((r.gaze_offset(15.0, 0.0)[0] - 0.02).abs() < 1e-7);
        assert!((r.gaze_offset(-15.0, 0.0)[0] + 0.01).abs() < 1e-7);
        assert!((r.gaze_offset(90.0, 0.0)[0] - 0.04).abs() < 1e-7);
        let l = eye(false);
        assert!((l.gaze_offset(15.0, 0.0)[0] - 0.01).abs() < 1e-7);
        assert!((l.gaze_offset(-90.0, 0.0)[0] + 0.04).abs() < 1e-7);
        assert!((l.gaze_offset(0.0, 10.0)[1] + 0.005).abs() < 1e-7);
        assert!((l.gaze_offset(0.0, -40.0)[1] - 0.03).abs() < 1e-7);
    }
}
