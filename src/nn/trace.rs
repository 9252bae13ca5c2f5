//! Named intermediates of a forward pass or a decoder run, under the reference run's names
//! (`golden/slrm_tiny/case.safetensors`), so any step can be compared with the original code's.

use std::collections::BTreeMap;

/// One recorded intermediate: its shape (as in the golden file, leading batch dimensions included) and
/// values in row-major order.
#[derive(Debug, Clone, PartialEq)]
pub struct TraceTensor {
    /// Shape, outermost first.
    pub shape: Vec<usize>,
    /// Values, row-major.
    pub data: Vec<f32>,
}

/// Named intermediates of a forward pass or a decoder run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trace {
    tensors: BTreeMap<String, TraceTensor>,
}

impl Trace {
    /// The tensor recorded as `name`.
    pub fn get(&self, name: &str) -> Option<&TraceTensor> {
        self.tensors.get(name)
    }

    /// Removes and returns the tensor recorded as `name` (avoids a copy of the planes).
    pub fn take(&mut self, name: &str) -> Option<TraceTensor> {
        self.tensors.remove(name)
    }

    /// Names of every recorded tensor, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.tensors.keys().map(String::as_str)
    }

    /// Number of recorded tensors.
    pub fn len(&self) -> usize {
        self.tensors.len()
    }

    /// Whether nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.tensors.is_empty()
    }

    pub(crate) fn record(&mut self, name: impl Into<String>, shape: &[usize], data: &[f32]) {
        debug_assert_eq!(shape.iter().product::<usize>(), data.len());
        self.tensors.insert(
            name.into(),
            TraceTensor {
                shape: shape.to_vec(),
                data: data.to_vec(),
            },
        );
    }
}
