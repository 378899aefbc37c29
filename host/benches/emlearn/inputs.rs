//! The 64 inputs of the `Mlp` forward benches, shared by `benches/inference.rs` and the
//! emlearn export (`examples/emlearn_net.rs`) so that both sides of the comparison run on
//! the same points. They lie inside the golden models' envelope and cycle so that branches
//! in `tanhf` are not predicted perfectly.
use nalgebra::SVector;

/// 64 deterministic inputs inside the golden models' envelope.
pub fn inputs() -> Vec<SVector<f32, 5>> {
    let half_widths = [2.4f32, 0.5, 12.0, 19.0, 6.0];
    (0..64)
        .map(|k| {
            SVector::from_fn(|i, _| {
                let phase = (k * 7 + i * 13) % 64;
                half_widths[i] * (phase as f32 / 32.0 - 1.0)
            })
        })
        .collect()
}
