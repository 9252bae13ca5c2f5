//! CPU reference of `shaders/reference_character.wgsl`: the analytic, layered anime figure used as ground
//! truth (the field source is [`crate::field::reference::ReferenceCharacter`]).
//!
//! The figure stands in the model frame (z up, facing +x) in A-pose, about six heads tall, from the soles
//! (z ≈ -0.927) to the tip of the ahoge (z ≈ 0.904), inside the StdGEN box `[-0.7,0.7]² x [-1.05,1.05]`.
//! It is three solids, each built from exact SDF primitives (spheres, capsules, round cones, a surface of
//! revolution) joined with min / max / polynomial smooth-min, so every part SDF is 1-Lipschitz:
//! - body: head, neck, torso, arms, hands, legs, feet, one smoothly connected closed solid;
//! - cloth: a top that is a shell offset from the body (its inner wall follows the body at a small gap)
//!   and a flared skirt shell with an air gap to the thighs, both of thickness `cloth_t`;
//! - hair: a cap over the scalp, bangs, twin tails and thin strands (an ahoge and two side locks) of
//!   radius `thin_r`, thin enough that the StdGEN 100-grid breaks them up and a 128-grid does not.
//!
//! The semantic logits give each point to one part with priority body > cloth > hair, so the
//! semantic-equivalent layer SDF of DESIGN.md reproduces each layer's solid exactly at its zero set.
//! `shaders/shared/reference_character.wgsl` is the same code, function by function, in float32; its constants
//! are the block [`ReferenceParams::wgsl_constants`] prints, checked by a test.

use glam::{Vec2, Vec3};

use crate::kernels::{FieldSample, CLASS_BODY, CLASS_CLOTH, CLASS_FACE, CLASS_HAIR};

/// One parameter value: a scalar or a point/colour.
trait ParamValue {
    fn wgsl(&self, name: &str) -> String;
}

impl ParamValue for f32 {
    fn wgsl(&self, name: &str) -> String {
        format!("const {name}: f32 = {self:?};")
    }
}

impl ParamValue for [f32; 2] {
    fn wgsl(&self, name: &str) -> String {
        format!(
            "const {name}: vec2<f32> = vec2<f32>({:?}, {:?});",
            self[0], self[1]
        )
    }
}

impl ParamValue for [f32; 3] {
    fn wgsl(&self, name: &str) -> String {
        format!(
            "const {name}: vec3<f32> = vec3<f32>({:?}, {:?}, {:?});",
            self[0], self[1], self[2]
        )
    }
}

/// Declares [`ReferenceParams`], its `Default` and the WGSL constant block from one list, so the two
/// can never list different parameters.
macro_rules! reference_params {
    ($($(#[$doc:meta])* $name:ident: $ty:ty = $val:expr;)*) => {
        /// Shape, colour and semantic parameters of the reference character.
        ///
        /// Lengths are model-frame units (the StdGEN box is 1.4 x 1.4 x 2.1 units; read them as metres of a
        /// 1.83 m figure), points are model-frame positions (z up, facing +x; limbs are given for the
        /// left side, y > 0, and mirrored), colours are linear RGB in [0, 1]. `k_sem` is in 1/unit.
        /// The WGSL kernel hard-codes the [`Default`] values; [`ReferenceParams::wgsl_constants`] is that block.
        #[derive(Debug, Clone, Copy, PartialEq)]
        pub struct ReferenceParams {
            $($(#[$doc])* pub $name: $ty,)*
        }

        impl Default for ReferenceParams {
            fn default() -> Self {
                ReferenceParams { $($name: $val,)* }
            }
        }

        impl ReferenceParams {
            /// The WGSL `const` declarations of these parameters, one per line, names in upper case.
            pub fn wgsl_constants(&self) -> String {
                let mut s = String::new();
                $(
                    s.push_str(&ParamValue::wgsl(&self.$name, &stringify!($name).to_uppercase()));
                    s.push('\n');
                )*
                s
            }
        }
    };
}

reference_params! {
    /// Semantic sharpness: logits are `-k_sem * distance` (1/unit).
    k_sem: f32 = 200.0;
    /// Height above which skin is face skin (class 1) rather than body skin (class 2).
    split_z: f32 = 0.47;
    /// Cranium sphere centre.
    head_c: [f32; 3] = [0.0, 0.0, 0.66];
    /// Cranium radius.
    head_r: f32 = 0.135;
    /// Chin sphere centre (the head is a round cone from the chin to the cranium).
    chin_c: [f32; 3] = [0.03, 0.0, 0.55];
    /// Chin radius.
    chin_r: f32 = 0.055;
    /// Neck capsule, lower end.
    neck_a: [f32; 3] = [0.0, 0.0, 0.36];
    /// Neck capsule, upper end.
    neck_b: [f32; 3] = [0.0, 0.0, 0.52];
    /// Neck radius.
    neck_r: f32 = 0.042;
    /// Smooth-min width between head and neck.
    k_head: f32 = 0.03;
    /// Smooth-min width between neck and torso.
    k_neck: f32 = 0.04;
    /// Pelvis sphere centre (the torso is a round cone from the pelvis to the chest).
    pelvis_c: [f32; 3] = [0.0, 0.0, -0.04];
    /// Pelvis radius.
    pelvis_r: f32 = 0.115;
    /// Chest sphere centre.
    chest_c: [f32; 3] = [0.0, 0.0, 0.25];
    /// Chest radius.
    chest_r: f32 = 0.125;
    /// Left shoulder joint (the arm hangs 45 degrees down in the y-z plane).
    shoulder: [f32; 3] = [0.0, 0.155, 0.33];
    /// Upper-arm radius at the shoulder.
    shoulder_r: f32 = 0.045;
    /// Left elbow.
    elbow: [f32; 3] = [0.0, 0.3388, 0.1462];
    /// Arm radius at the elbow.
    elbow_r: f32 = 0.036;
    /// Left wrist.
    wrist: [f32; 3] = [0.0, 0.5085, -0.0235];
    /// Arm radius at the wrist.
    wrist_r: f32 = 0.027;
    /// Left hand tip.
    hand_tip: [f32; 3] = [0.0, 0.5721, -0.0871];
    /// Hand radius at the tip.
    hand_r: f32 = 0.022;
    /// Smooth-min width between arm and torso.
    k_arm: f32 = 0.05;
    /// Smooth-min width between hand and forearm.
    k_hand: f32 = 0.015;
    /// Left hip joint.
    hip: [f32; 3] = [0.0, 0.075, -0.1];
    /// Thigh radius at the hip.
    hip_r: f32 = 0.068;
    /// Left knee.
    knee: [f32; 3] = [0.0, 0.085, -0.5];
    /// Leg radius at the knee.
    knee_r: f32 = 0.046;
    /// Left ankle.
    ankle: [f32; 3] = [0.0, 0.09, -0.87];
    /// Leg radius at the ankle.
    ankle_r: f32 = 0.034;
    /// Left heel.
    heel: [f32; 3] = [-0.01, 0.09, -0.895];
    /// Heel radius.
    heel_r: f32 = 0.03;
    /// Left toe.
    toe: [f32; 3] = [0.1, 0.09, -0.905];
    /// Toe radius.
    toe_r: f32 = 0.022;
    /// Smooth-min width between legs and pelvis.
    k_leg: f32 = 0.04;
    /// Smooth-min width between foot and ankle.
    k_foot: f32 = 0.02;
    /// Cloth shell thickness (top and skirt).
    cloth_t: f32 = 0.016;
    /// Air gap between the body and the inner wall of the top.
    top_gap: f32 = 0.004;
    /// Lower cut of the top (it overlaps the skirt's waistband).
    top_z0: f32 = -0.03;
    /// Upper cut of the top (the collar).
    top_z1: f32 = 0.4;
    /// Sleeve length from the shoulder joint along the arm.
    sleeve_len: f32 = 0.09;
    /// The sleeve cut only applies beyond this |y| (keeps the sides of the top whole).
    sleeve_y: f32 = 0.16;
    /// Skirt mid-surface radius at the waistband.
    skirt_r0: f32 = 0.128;
    /// Skirt waistband height.
    skirt_z0: f32 = 0.0;
    /// Skirt mid-surface radius at the hem.
    skirt_r1: f32 = 0.29;
    /// Skirt hem height.
    skirt_z1: f32 = -0.36;
    /// Hair cap thickness over the cranium.
    hair_t: f32 = 0.03;
    /// The cap leaves the face free in front of this x ...
    face_x: f32 = 0.02;
    /// ... below this height (the brow line).
    brow_z: f32 = 0.7;
    /// Centre bang, root.
    bang_a: [f32; 3] = [0.11, 0.0, 0.77];
    /// Centre bang, tip.
    bang_b: [f32; 3] = [0.148, 0.0, 0.665];
    /// Left bang, root.
    bang2_a: [f32; 3] = [0.1, 0.065, 0.77];
    /// Left bang, tip.
    bang2_b: [f32; 3] = [0.14, 0.075, 0.67];
    /// Bang radius at the root.
    bang_ra: f32 = 0.03;
    /// Bang radius at the tip.
    bang_rb: f32 = 0.012;
    /// Left twin tail, root.
    tail_a: [f32; 3] = [-0.04, 0.13, 0.74];
    /// Left twin tail, tip.
    tail_b: [f32; 3] = [-0.06, 0.31, 0.47];
    /// Twin tail radius at the root.
    tail_ra: f32 = 0.04;
    /// Twin tail radius at the tip.
    tail_rb: f32 = 0.014;
    /// Radius of the thin strands (ahoge and side locks).
    thin_r: f32 = 0.009;
    /// Ahoge, root (inside the cap).
    ahoge_a: [f32; 3] = [0.0, 0.0, 0.815];
    /// Ahoge, bend.
    ahoge_b: [f32; 3] = [0.02, 0.0, 0.87];
    /// Ahoge, tip.
    ahoge_c: [f32; 3] = [0.06, 0.0, 0.895];
    /// Left side lock, root (inside the cap).
    lock_a: [f32; 3] = [0.1, 0.112, 0.72];
    /// Left side lock, tip. The lock passes through the centre of a 100-grid lattice cell column,
    /// (0.119, 0.133) at z = 0.59, where it is 0.0099 from every lattice line: that grid breaks it.
    lock_b: [f32; 3] = [0.1322, 0.1475, 0.5];
    /// The painted face is drawn in the front projection (the model-frame (y, z) plane, seen along -x) on
    /// face skin in front of `face_x`; 2-D points below are (|y|, z) for the left eye (mirrored) and 2-D
    /// offsets are (outward, up) from the eye centre. Eye-opening centre.
    eye_c: [f32; 2] = [0.048, 0.612];
    /// Eye-opening semi-axes (horizontal, vertical): sclera and iris show inside this ellipse.
    eye_ab: [f32; 2] = [0.03, 0.023];
    /// Iris centre, offset from the eye centre.
    iris_c: [f32; 2] = [0.0, 0.0];
    /// Iris semi-axes (its top passes under the lash line, its bottom stays inside the opening).
    iris_ab: [f32; 2] = [0.0135, 0.019];
    /// Pupil semi-axes (same centre as the iris).
    pupil_ab: [f32; 2] = [0.0055, 0.0085];
    /// Highlight centre, offset from the iris centre (towards the nose and up).
    highlight_c: [f32; 2] = [-0.005, 0.008];
    /// Highlight radius.
    highlight_r: f32 = 0.0038;
    /// The upper lash line: the band `lash_r0 <= r <= lash_r1` of the opening's normalised radius
    /// `r = |(u / a, v / b)|`, above `lash_v0 * b`.
    lash_r0: f32 = 0.72;
    /// Outer normalised radius of the lash band.
    lash_r1: f32 = 1.14;
    /// Lowest height of the lash band, in units of the opening's vertical semi-axis.
    lash_v0: f32 = 0.2;
    /// Brow, inner end (2-D, (|y|, z)).
    brow_a: [f32; 2] = [0.028, 0.656];
    /// Brow, outer end.
    brow_b: [f32; 2] = [0.072, 0.653];
    /// Brow half-thickness.
    brow_r: f32 = 0.0028;
    /// Mouth centre (colour only).
    mouth_c: [f32; 3] = [0.1, 0.0, 0.545];
    /// Mouth radius (colour only).
    mouth_r: f32 = 0.012;
    /// Body skin colour.
    skin_rgb: [f32; 3] = [0.98, 0.82, 0.72];
    /// Face skin colour.
    face_rgb: [f32; 3] = [1.0, 0.88, 0.8];
    /// Eye-white colour.
    sclera_rgb: [f32; 3] = [0.94, 0.96, 1.0];
    /// Iris colour.
    iris_rgb: [f32; 3] = [0.2, 0.4, 0.85];
    /// Pupil colour.
    pupil_rgb: [f32; 3] = [0.06, 0.08, 0.28];
    /// Highlight colour.
    highlight_rgb: [f32; 3] = [1.0, 1.0, 1.0];
    /// Lash-line colour.
    lash_rgb: [f32; 3] = [0.12, 0.06, 0.08];
    /// Brow colour.
    brow_rgb: [f32; 3] = [0.55, 0.27, 0.38];
    /// Mouth colour.
    mouth_rgb: [f32; 3] = [0.8, 0.35, 0.4];
    /// Hair colour.
    hair_rgb: [f32; 3] = [0.95, 0.55, 0.72];
    /// Top colour.
    top_rgb: [f32; 3] = [0.94, 0.94, 0.97];
    /// Skirt colour.
    skirt_rgb: [f32; 3] = [0.15, 0.2, 0.45];
}

/// What is painted at a point of the skin: the ground truth of the face layers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FacePart {
    /// Not face skin: body skin, or a point where cloth or hair wins.
    None,
    /// Bare face skin.
    Skin,
    /// Eye white.
    Sclera,
    /// Iris (outside the pupil and the highlight).
    Iris,
    /// Pupil.
    Pupil,
    /// Highlight on the iris.
    Highlight,
    /// Upper lash line.
    Lash,
    /// Brow.
    Brow,
    /// Mouth.
    Mouth,
}

/// The three part SDFs at one point (negative inside each part's solid; the solids may overlap).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartDistances {
    /// Body solid.
    pub body: f32,
    /// Cloth shell (top and skirt).
    pub cloth: f32,
    /// Hair solid (its cap reaches into the head; the body wins there).
    pub hair: f32,
}

fn v3(a: [f32; 3]) -> Vec3 {
    Vec3::from_array(a)
}

/// WGSL `sign`: zero at zero (Rust's `signum` is 1 there, which would change the round cone's branches).
fn sgn(x: f32) -> f32 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Polynomial smooth minimum of width `k`; its gradient is a convex combination of the inputs' gradients,
/// so it stays 1-Lipschitz.
fn smin(a: f32, b: f32, k: f32) -> f32 {
    let h = (k - (a - b).abs()).max(0.0) / k;
    a.min(b) - h * h * k * 0.25
}

fn sd_sphere(p: Vec3, c: Vec3, r: f32) -> f32 {
    (p - c).length() - r
}

fn sd_capsule(p: Vec3, a: Vec3, b: Vec3, r: f32) -> f32 {
    let pa = p - a;
    let ba = b - a;
    let h = (pa.dot(ba) / ba.dot(ba)).clamp(0.0, 1.0);
    (pa - ba * h).length() - r
}

/// Exact round cone (Quílez) between the spheres `(a, r1)` and `(b, r2)`.
fn sd_round_cone(p: Vec3, a: Vec3, b: Vec3, r1: f32, r2: f32) -> f32 {
    let ba = b - a;
    let l2 = ba.dot(ba);
    let rr = r1 - r2;
    let a2 = l2 - rr * rr;
    let il2 = 1.0 / l2;
    let pa = p - a;
    let y = pa.dot(ba);
    let z = y - l2;
    let xv = pa * l2 - ba * y;
    let x2 = xv.dot(xv);
    let y2 = y * y * l2;
    let z2 = z * z * l2;
    let k = sgn(rr) * rr * rr * x2;
    if sgn(z) * a2 * z2 > k {
        return (x2 + z2).sqrt() * il2 - r2;
    }
    if sgn(y) * a2 * y2 < k {
        return (x2 + y2).sqrt() * il2 - r1;
    }
    ((x2 * a2 * il2).sqrt() + y * rr) * il2 - r1
}

/// Distance in a meridian half-plane `(r, z)` to the segment `a..b`: for a surface of revolution this is
/// the exact 3D distance.
fn sd_segment2(q: Vec2, a: Vec2, b: Vec2) -> f32 {
    let pa = q - a;
    let ba = b - a;
    let h = (pa.dot(ba) / ba.dot(ba)).clamp(0.0, 1.0);
    (pa - ba * h).length()
}

/// Mirrors the left limbs onto the right: for a point with y > 0 the same-side limb is always the nearer
/// one, so folding keeps the SDF exact.
fn fold(p: Vec3) -> Vec3 {
    Vec3::new(p.x, p.y.abs(), p.z)
}

impl ReferenceParams {
    pub fn head_sdf(&self, p: Vec3) -> f32 {
        let c = self;
        sd_round_cone(p, v3(c.chin_c), v3(c.head_c), c.chin_r, c.head_r)
    }

    pub fn arm_sdf(&self, q: Vec3) -> f32 {
        let c = self;
        let upper = sd_round_cone(q, v3(c.shoulder), v3(c.elbow), c.shoulder_r, c.elbow_r);
        let lower = sd_round_cone(q, v3(c.elbow), v3(c.wrist), c.elbow_r, c.wrist_r);
        let hand = sd_round_cone(q, v3(c.wrist), v3(c.hand_tip), c.wrist_r, c.hand_r);
        smin(upper.min(lower), hand, c.k_hand)
    }

    pub fn leg_sdf(&self, q: Vec3) -> f32 {
        let c = self;
        let thigh = sd_round_cone(q, v3(c.hip), v3(c.knee), c.hip_r, c.knee_r);
        let shin = sd_round_cone(q, v3(c.knee), v3(c.ankle), c.knee_r, c.ankle_r);
        let foot = sd_round_cone(q, v3(c.heel), v3(c.toe), c.heel_r, c.toe_r);
        smin(thigh.min(shin), foot, c.k_foot)
    }

    /// SDF of the body solid.
    pub fn body_sdf(&self, p: Vec3) -> f32 {
        let c = self;
        let q = fold(p);
        let head = self.head_sdf(p);
        let neck = sd_capsule(p, v3(c.neck_a), v3(c.neck_b), c.neck_r);
        let torso = sd_round_cone(p, v3(c.pelvis_c), v3(c.chest_c), c.pelvis_r, c.chest_r);
        let mut d = smin(torso, neck, c.k_neck);
        d = smin(d, head, c.k_head);
        d = smin(d, self.arm_sdf(q), c.k_arm);
        smin(d, self.leg_sdf(q), c.k_leg)
    }

    /// SDF of the top: a shell from `top_gap` to `top_gap + cloth_t` outside the body, cut at the waist,
    /// the collar and the sleeve ends. `d_body` is [`Self::body_sdf`] at `p`.
    pub fn top_sdf(&self, p: Vec3, d_body: f32) -> f32 {
        let c = self;
        let half = 0.5 * c.cloth_t;
        let shell = (d_body - c.top_gap - half).abs() - half;
        let slab = (p.z - c.top_z1).max(c.top_z0 - p.z);
        let q = fold(p);
        let arm_dir = (v3(c.elbow) - v3(c.shoulder)).normalize();
        let s = (q - v3(c.shoulder)).dot(arm_dir);
        // Beyond the sleeve end and outside the torso's width: the bare arm.
        let bare_arm = (c.sleeve_len - s).max(c.sleeve_y - q.y);
        shell.max(slab).max(-bare_arm)
    }

    /// SDF of the skirt: a shell of thickness `cloth_t` around a cone frustum (a surface of revolution
    /// about the z axis), rounded shut at the waistband and the hem.
    pub fn skirt_sdf(&self, p: Vec3) -> f32 {
        let c = self;
        let q = Vec2::new(Vec2::new(p.x, p.y).length(), p.z);
        let d = sd_segment2(
            q,
            Vec2::new(c.skirt_r0, c.skirt_z0),
            Vec2::new(c.skirt_r1, c.skirt_z1),
        );
        d - 0.5 * c.cloth_t
    }

    /// SDF of the cloth shell (top and skirt). `d_body` is [`Self::body_sdf`] at `p`.
    pub fn cloth_sdf(&self, p: Vec3, d_body: f32) -> f32 {
        self.top_sdf(p, d_body).min(self.skirt_sdf(p))
    }

    /// SDF of the thin strands only (ahoge and side locks), all of radius `thin_r`.
    pub fn thin_sdf(&self, p: Vec3) -> f32 {
        let c = self;
        let q = fold(p);
        let ahoge = sd_capsule(p, v3(c.ahoge_a), v3(c.ahoge_b), c.thin_r).min(sd_capsule(
            p,
            v3(c.ahoge_b),
            v3(c.ahoge_c),
            c.thin_r,
        ));
        let lock = sd_capsule(q, v3(c.lock_a), v3(c.lock_b), c.thin_r);
        ahoge.min(lock)
    }

    /// SDF of the hair solid.
    pub fn hair_sdf(&self, p: Vec3) -> f32 {
        let c = self;
        let q = fold(p);
        let sphere = sd_sphere(p, v3(c.head_c), c.head_r + c.hair_t);
        // The face: in front of face_x and below the brow line.
        let face = (c.face_x - p.x).max(p.z - c.brow_z);
        let cap = sphere.max(-face);
        let bang_c = sd_round_cone(p, v3(c.bang_a), v3(c.bang_b), c.bang_ra, c.bang_rb);
        let bang_s = sd_round_cone(q, v3(c.bang2_a), v3(c.bang2_b), c.bang_ra, c.bang_rb);
        let tail = sd_round_cone(q, v3(c.tail_a), v3(c.tail_b), c.tail_ra, c.tail_rb);
        cap.min(bang_c).min(bang_s).min(tail).min(self.thin_sdf(p))
    }

    /// The three part SDFs at `p`.
    pub fn parts(&self, p: [f32; 3]) -> PartDistances {
        let p = v3(p);
        let body = self.body_sdf(p);
        PartDistances {
            body,
            cloth: self.cloth_sdf(p, body),
            hair: self.hair_sdf(p),
        }
    }

    /// The painted part of the skin at `p` (assuming `p` is skin): on face skin in front of `face_x`, the
    /// eye parts in the front projection with priority lash > highlight > pupil > iris > sclera, then the
    /// brow and the mouth; [`FacePart::Skin`] for the rest of the face and [`FacePart::None`] below the split.
    pub fn skin_part(&self, p: Vec3) -> FacePart {
        let c = self;
        if p.z <= c.split_z {
            return FacePart::None;
        }
        if p.x > c.face_x {
            let q = Vec2::new(p.y.abs(), p.z);
            let e = q - Vec2::from_array(c.eye_c);
            let ab = Vec2::from_array(c.eye_ab);
            let r = (e / ab).length();
            if e.y >= c.lash_v0 * ab.y && r >= c.lash_r0 && r <= c.lash_r1 {
                return FacePart::Lash;
            }
            if r < 1.0 {
                // Offsets are (outward, up): the 2-D point is (|y|, z), so outward is +|y|.
                let i = e - Vec2::from_array(c.iris_c);
                if (i - Vec2::from_array(c.highlight_c)).length() < c.highlight_r {
                    return FacePart::Highlight;
                }
                if (i / Vec2::from_array(c.pupil_ab)).length() < 1.0 {
                    return FacePart::Pupil;
                }
                if (i / Vec2::from_array(c.iris_ab)).length() < 1.0 {
                    return FacePart::Iris;
                }
                return FacePart::Sclera;
            }
            if sd_segment2(q, Vec2::from_array(c.brow_a), Vec2::from_array(c.brow_b)) < c.brow_r {
                return FacePart::Brow;
            }
        }
        if sd_sphere(p, v3(c.mouth_c), c.mouth_r) < 0.0 {
            return FacePart::Mouth;
        }
        FacePart::Skin
    }

    /// The colour of a painted part ([`FacePart::None`] is body skin).
    pub fn part_rgb(&self, part: FacePart) -> Vec3 {
        let c = self;
        v3(match part {
            FacePart::None => c.skin_rgb,
            FacePart::Skin => c.face_rgb,
            FacePart::Sclera => c.sclera_rgb,
            FacePart::Iris => c.iris_rgb,
            FacePart::Pupil => c.pupil_rgb,
            FacePart::Highlight => c.highlight_rgb,
            FacePart::Lash => c.lash_rgb,
            FacePart::Brow => c.brow_rgb,
            FacePart::Mouth => c.mouth_rgb,
        })
    }

    /// Colour of the skin at `p`: the painted face above the split, body skin below.
    pub fn skin_rgb(&self, p: Vec3) -> Vec3 {
        self.part_rgb(self.skin_part(p))
    }

    /// Whether skin wins the colour at `p` (the same test [`Self::eval_sample`] uses).
    pub fn skin_wins(&self, p: Vec3) -> bool {
        let d_body = self.body_sdf(p);
        let d_cloth = self.cloth_sdf(p, d_body);
        let d_hair = self.hair_sdf(p);
        let l_skin = -self.k_sem * d_body;
        let l_cloth = -self.k_sem * d_cloth.max(-d_body);
        let l_hair = -self.k_sem * d_hair.max(-d_body).max(-d_cloth);
        l_skin >= l_cloth && l_skin >= l_hair
    }

    /// The exact painted part at `p`: [`FacePart::None`] where cloth or hair wins the colour or below the
    /// face/body split; otherwise [`Self::skin_part`].
    pub fn face_part(&self, p: [f32; 3]) -> FacePart {
        let pv = v3(p);
        if !self.skin_wins(pv) {
            return FacePart::None;
        }
        self.skin_part(pv)
    }

    /// The field sample at `p`: holistic SDF, softmax semantics, the winning part's colour.
    pub fn eval_sample(&self, p: [f32; 3]) -> FieldSample {
        let c = self;
        let pv = v3(p);
        let d_body = self.body_sdf(pv);
        let top = self.top_sdf(pv, d_body);
        let skirt = self.skirt_sdf(pv);
        let d_cloth = top.min(skirt);
        let d_hair = self.hair_sdf(pv);
        let sdf = d_body.min(d_cloth).min(d_hair);

        // Priority body > cloth > hair: each part's logit is its distance clipped by the solids above it.
        let l_skin = -c.k_sem * d_body;
        let l_cloth = -c.k_sem * d_cloth.max(-d_body);
        let l_hair = -c.k_sem * d_hair.max(-d_body).max(-d_cloth);
        // Skin goes whole to one of face/body so max(p_face, p_body) is the full skin probability; the other
        // is 1000 below, which exp flushes to zero without overflow.
        let head = p[2] > c.split_z;
        let l_face = if head { l_skin } else { l_skin - 1000.0 };
        let l_bodyskin = if head { l_skin - 1000.0 } else { l_skin };
        let mut logits = [0.0f32; 4];
        logits[CLASS_HAIR] = l_hair;
        logits[CLASS_FACE] = l_face;
        logits[CLASS_BODY] = l_bodyskin;
        logits[CLASS_CLOTH] = l_cloth;
        let m = logits[0].max(logits[1]).max(logits[2]).max(logits[3]);
        let mut e = [0.0f32; 4];
        let mut sum = 0.0f32;
        for i in 0..4 {
            e[i] = (logits[i] - m).exp();
            sum += e[i];
        }
        let mut semantics = [0.0f32; 4];
        for i in 0..4 {
            semantics[i] = e[i] / sum;
        }

        let rgb = if l_skin >= l_cloth && l_skin >= l_hair {
            self.skin_rgb(pv)
        } else if l_cloth >= l_hair {
            if top <= skirt {
                v3(c.top_rgb)
            } else {
                v3(c.skirt_rgb)
            }
        } else {
            v3(c.hair_rgb)
        };

        FieldSample {
            sdf,
            semantics,
            rgb: rgb.to_array(),
            deformation: [0.0; 3],
            pad: 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Uniform points in the StdGEN box (a 64-bit LCG: the test needs spread, not quality).
    fn box_points(n: usize, seed: u64) -> Vec<[f32; 3]> {
        let mut state = seed;
        let mut next = move || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        (0..n)
            .map(|_| [next() * 1.4 - 0.7, next() * 1.4 - 0.7, next() * 2.1 - 1.05])
            .collect()
    }

    #[test]
    fn wgsl_constants_match_params() {
        let src = include_str!("../../../shaders/shared/reference_character.wgsl");
        let begin =
            "// BEGIN PARAMS (generated by ReferenceParams::wgsl_constants; a test checks it)\n";
        let block = ReferenceParams::default().wgsl_constants();
        let expected = format!("{begin}{block}// END PARAMS\n");
        assert!(
            src.contains(&expected),
            "shaders/shared/reference_character.wgsl must contain, verbatim:\n{expected}"
        );
    }

    #[test]
    fn sgn_is_zero_at_zero() {
        assert_eq!(sgn(0.0), 0.0);
        assert_eq!(sgn(-0.0), 0.0);
        assert_eq!(sgn(2.0), 1.0);
        assert_eq!(sgn(-2.0), -1.0);
    }

    #[test]
    fn primitives_are_exact_distances() {
        let a = Vec3::new(0.0, 0.0, 0.0);
        let b = Vec3::new(0.0, 0.0, 1.0);
        // Round cone: beside the axis at height h the surface is a line from radius r1 to r2 (tilted).
        assert!((sd_round_cone(Vec3::new(0.0, 0.0, -0.5), a, b, 0.3, 0.1) - 0.2).abs() < 1e-6);
        assert!((sd_round_cone(Vec3::new(0.0, 0.0, 1.5), a, b, 0.3, 0.1) - 0.4).abs() < 1e-6);
        assert!((sd_round_cone(Vec3::new(0.2, 0.0, 0.5), a, b, 0.2, 0.2) - 0.0).abs() < 1e-6);
        assert!((sd_capsule(Vec3::new(0.0, 0.5, 0.5), a, b, 0.1) - 0.4).abs() < 1e-6);
        assert!((smin(1.0, 5.0, 0.1) - 1.0).abs() < 1e-7);
        assert!((smin(1.0, 1.0, 0.1) - 0.975).abs() < 1e-6);
    }

    #[test]
    fn semantics_are_a_distribution_with_whole_skin() {
        let c = ReferenceParams::default();
        for p in box_points(20_000, 5) {
            let s = c.eval_sample(p);
            let sum: f32 = s.semantics.iter().sum();
            assert!((sum - 1.0).abs() < 1e-5, "{p:?}: {:?}", s.semantics);
            assert!(s.semantics.iter().all(|v| v.is_finite() && *v >= 0.0));
            // One skin class carries all of the skin.
            assert!(s.semantics[CLASS_FACE].min(s.semantics[CLASS_BODY]) < 1e-30);
            assert!(s.rgb.iter().all(|v| (0.0..=1.0).contains(v)));
            assert_eq!(s.deformation, [0.0; 3]);
            let d = c.parts(p);
            assert_eq!(s.sdf, d.body.min(d.cloth).min(d.hair));
        }
    }
}
