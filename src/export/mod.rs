//! Files for engines: GLB with one named node and mesh per layer.

pub mod glb;
