//! The face's layers from a front image: pure CPU image processing on plain RGBA8 buffers.
//!
//! The classical decomposition ([`decompose`]): the face region is the largest face-skin region of the
//! class map (class 1) with its holes filled; the marks on it are the pixels whose colour is more than
//! [`decompose::SKIN_DELTA_E`] (CIE76) from the skin colour, or whiter than the skin; the eyes are the pair
//! of marks symmetric about the face's centre column, in its upper part, at one height and of like size,
//! that both hold an eye-white cluster. Each eye is clustered (k-means, k = 3, in CIE L*a*b*) into dark
//! (the lash line, joined to the eye's top quarter; the rest is pupil), middle (iris) and light (sclera and
//! highlights); the iris (with pupil and enclosed highlights) gets a least-squares axis-aligned ellipse fit
//! on its edge with the eye white (the edge under the lash line is left out). Inpainting is flat: the eye
//! opening takes the sclera's median colour in `base_skin`, lash lines and brows the skin's median colour;
//! the iris layer fills the fitted ellipse's hidden part with the iris' median colour. The gaze contract
//! ([`gaze`]) gives each eye's iris travel and VRM-style range maps.
//!
//! The learned-model slot ([`external`]): three layers from any model, validated, give the same
//! [`FaceLayers`] through the same ellipse fit and gaze code.

pub mod color;
pub mod decompose;
pub mod external;
pub mod files;
pub mod gaze;
pub mod regions;

pub use decompose::{decompose, Ellipse, FaceInput, FaceLayers, FaceOutcome, Unavailable};
pub use external::{from_layers, ExternalLayers};
pub use gaze::{EyeGaze, GazeContract, RangeMap, Travel};
