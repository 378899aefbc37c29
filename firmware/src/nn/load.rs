//! Filling fixed-size arrays from a decoded model file, for every network type of [`super`].
//!
//! The rule the network types rely on: each helper checks a count against the const
//! generic it fills and returns an error (or `None`) instead of panicking, whatever the
//! view holds, so a `from_model` built from them cannot panic even on a view whose public
//! header a caller edited after decoding.

use nalgebra::{SMatrix, SVector};
use neurocan_shared::model::{DecodeError, Field, ModelHeader, NetworkKind, WeightsView};

/// `ShapeMismatch` for `field`.
pub(crate) fn shape(field: Field, expected: usize, found: usize) -> DecodeError {
    DecodeError::ShapeMismatch {
        field,
        expected: expected as u32,
        found: found as u32,
    }
}

/// The file must be of `kind`.
pub(crate) fn kind(header: &ModelHeader<'_>, kind: NetworkKind) -> Result<(), DecodeError> {
    if header.kind != kind {
        return Err(DecodeError::WrongKind {
            expected: kind,
            found: header.kind,
        });
    }
    Ok(())
}

/// Each `(field, expected, found)` must agree; the first that does not is the error.
pub(crate) fn sizes<const N: usize>(checks: [(Field, usize, usize); N]) -> Result<(), DecodeError> {
    for (field, expected, found) in checks {
        if expected != found {
            return Err(shape(field, expected, found));
        }
    }
    Ok(())
}

/// `R × C` from `R·C` row-major weights (the file order), or `None` for another count.
/// Never panics: the transpose of a column-major `C × R` fill is the row-major `R × C`.
pub(crate) fn rows_from<const R: usize, const C: usize>(
    w: WeightsView<'_>,
) -> Option<SMatrix<f32, R, C>> {
    if w.len() != R * C {
        return None;
    }
    let mut transposed = SMatrix::<f32, C, R>::zeros();
    for (slot, value) in transposed.iter_mut().zip(w.iter()) {
        *slot = value;
    }
    Some(transposed.transpose())
}

/// A vector from exactly `N` values, or `None` for another count.
pub(crate) fn vector_from<const N: usize>(
    values: impl Iterator<Item = f32>,
) -> Option<SVector<f32, N>> {
    let mut v = SVector::<f32, N>::zeros();
    let mut count = 0;
    for value in values {
        *v.get_mut(count)? = value;
        count += 1;
    }
    (count == N).then_some(v)
}

/// `N` row vectors of length `I` from `N·I` row-major weights, or `None` for another count.
pub(crate) fn row_vectors<const N: usize, const I: usize>(
    w: WeightsView<'_>,
) -> Option<[SVector<f32, I>; N]> {
    if w.len() != N * I {
        return None;
    }
    let mut rows = [SVector::<f32, I>::zeros(); N];
    let mut values = w.iter();
    for row in rows.iter_mut() {
        for slot in row.iter_mut() {
            *slot = values.next()?;
        }
    }
    Some(rows)
}

/// The weights and biases of layer `index`, or a weight-count error naming the total.
pub(crate) fn layer<'a>(
    model: &neurocan_shared::model::ModelView<'a>,
    index: usize,
) -> Result<(WeightsView<'a>, WeightsView<'a>), DecodeError> {
    let expected = model.header.parameter_count();
    if model.weights.len() != expected {
        return Err(shape(Field::Weights, expected, model.weights.len()));
    }
    model
        .layer_weights(index)
        .ok_or(shape(Field::Weights, expected, model.weights.len()))
}

/// The weights `W` (`O × I`) and biases `b` of a one-layer file of `I` inputs and `O`
/// outputs (perceptron, linear neuron): the sizes are checked, naming both sides.
pub(crate) fn single_layer<const I: usize, const O: usize>(
    model: &neurocan_shared::model::ModelView<'_>,
) -> Result<(SMatrix<f32, O, I>, SVector<f32, O>), DecodeError> {
    let header = &model.header;
    sizes([
        (Field::Layers, 1, header.layers.len()),
        (Field::Inputs, I, header.inputs()),
        (Field::Outputs, O, header.outputs()),
    ])?;
    let (w, b) = layer(model, 0)?;
    let mismatch = shape(Field::Weights, O * I + O, w.len() + b.len());
    Ok((
        rows_from(w).ok_or(mismatch)?,
        vector_from(b.iter()).ok_or(mismatch)?,
    ))
}

/// Input normalisation `x_n = (x − offset) · scale` and the training envelope.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InputMap<const I: usize> {
    offset: SVector<f32, I>,
    scale: SVector<f32, I>,
    envelope_min: SVector<f32, I>,
    envelope_max: SVector<f32, I>,
}

impl<const I: usize> InputMap<I> {
    /// From the header's lists, which must have `I` entries each.
    pub(crate) fn from_header(header: &ModelHeader<'_>) -> Result<Self, DecodeError> {
        sizes([
            (Field::InputNorm, I, header.input_norm.len()),
            (Field::Envelope, I, header.envelope.len()),
        ])?;
        let norm = &header.input_norm;
        let envelope = &header.envelope;
        let built = (|| {
            Some(Self {
                offset: vector_from(norm.iter().map(|a| a.offset))?,
                scale: vector_from(norm.iter().map(|a| a.scale))?,
                envelope_min: vector_from(envelope.iter().map(|r| r.min))?,
                envelope_max: vector_from(envelope.iter().map(|r| r.max))?,
            })
        })();
        built.ok_or(shape(Field::InputNorm, I, norm.len()))
    }

    /// `(x − offset) · scale`, element by element.
    #[inline]
    pub fn normalise(&self, x: &SVector<f32, I>) -> SVector<f32, I> {
        (x - self.offset).component_mul(&self.scale)
    }

    /// The first input outside the training envelope, if any (NaN counts as outside).
    pub fn envelope_violation(&self, x: &SVector<f32, I>) -> Option<usize> {
        x.iter()
            .zip(self.envelope_min.iter().zip(self.envelope_max.iter()))
            .position(|(v, (lo, hi))| !(*v >= *lo && *v <= *hi))
    }
}

/// Output de-normalisation `y = y_n · scale + offset`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OutputMap<const O: usize> {
    offset: SVector<f32, O>,
    scale: SVector<f32, O>,
}

impl<const O: usize> OutputMap<O> {
    /// From the header's list, which must have `O` entries.
    pub(crate) fn from_header(header: &ModelHeader<'_>) -> Result<Self, DecodeError> {
        let denorm = &header.output_denorm;
        let mismatch = shape(Field::OutputDenorm, O, denorm.len());
        Ok(Self {
            offset: vector_from(denorm.iter().map(|a| a.offset)).ok_or(mismatch)?,
            scale: vector_from(denorm.iter().map(|a| a.scale)).ok_or(mismatch)?,
        })
    }

    /// `y_n · scale + offset`.
    #[inline]
    pub fn apply(&self, yn: &SVector<f32, O>) -> SVector<f32, O> {
        yn.component_mul(&self.scale) + self.offset
    }

    /// `(y − offset) / scale`: a raw target in the network's normalised output units (the
    /// decoder guarantees non-zero scales).
    #[inline]
    pub fn invert(&self, y: &SVector<f32, O>) -> SVector<f32, O> {
        (y - self.offset).component_div(&self.scale)
    }
}
