//! A linear neuron `y = D(W · N(x) + b)` learning online by LMS (Widrow–Hoff), and the
//! lecture's online signal predictor built on it.
//!
//! LMS: `e = t_n − y_n`, `W += μ e N(x)ᵀ`, `b += μ e`, with `t_n` the target in normalised
//! output units. Normalised LMS divides the step by `ε + 1 + ‖N(x)‖²` (the bias input
//! counts), which makes it converge for `0 < μ < 2` whatever the input power (Haykin,
//! *Adaptive Filter Theory*, ch. 6); the decoder refuses an NLMS file with `μ ≥ 2`.
//!
//! [`OnlinePredictor`] feeds the neuron the last `TAPS` samples `x(t) … x(t − TAPS + 1)` and
//! forecasts `x(t + d)`; `d` samples later the true value arrives and the neuron learns
//! from the window it forecast from. It keeps `HISTORY` past samples and forecasts, so it
//! refuses a model whose `TAPS + d` exceeds `HISTORY`. Like the perceptron, neither type
//! learns from a sample that is not finite.

use nalgebra::{SMatrix, SVector};
use neurocan_shared::model::kinds::{KindError, LinearNeuronParams, ParamRange};
use neurocan_shared::model::{DecodeError, ModelView, NetworkKind};

use super::load::{self, InputMap, OutputMap};
use super::replay::Replay;

/// A linear neuron (or `O` of them sharing the inputs) with the LMS or NLMS rule.
#[derive(Clone, Debug, PartialEq)]
pub struct LinearNeuron<const I: usize, const O: usize> {
    w: SMatrix<f32, O, I>,
    b: SVector<f32, O>,
    params: LinearNeuronParams,
    input: InputMap<I>,
    output: OutputMap<O>,
    crc: u32,
}

impl<const I: usize, const O: usize> LinearNeuron<I, O> {
    /// Build from a `linear-neuron` file of `I` inputs and `O` outputs.
    pub fn from_model(model: &ModelView<'_>) -> Result<Self, DecodeError> {
        let header = &model.header;
        load::kind(header, NetworkKind::LinearNeuron)?;
        let params = LinearNeuronParams::from_params(&header.params)?;
        let (w, b) = load::single_layer::<I, O>(model)?;
        Ok(Self {
            w,
            b,
            params,
            input: InputMap::from_header(header)?,
            output: OutputMap::from_header(header)?,
            crc: model.crc,
        })
    }

    /// The CRC-32 of the model file this neuron was built from.
    pub fn model_crc(&self) -> u32 {
        self.crc
    }

    /// The parameters (learning rate, LMS or NLMS, horizon).
    pub fn params(&self) -> &LinearNeuronParams {
        &self.params
    }

    /// The weights `W` (`O × I`, normalised units) and the biases `b`.
    pub fn weights(&self) -> (&SMatrix<f32, O, I>, &SVector<f32, O>) {
        (&self.w, &self.b)
    }

    /// The outputs for raw inputs `x`.
    // `&W * x`: nalgebra's `W * x` takes a fixed-size `W` by value, which copies it to the
    // stack on every call on the Cortex-M4 (measured in firmware/qemu/README.md).
    #[allow(clippy::op_ref)]
    #[inline]
    pub fn predict(&self, x: &SVector<f32, I>) -> SVector<f32, O> {
        self.output
            .apply(&(&self.w * self.input.normalise(x) + self.b))
    }

    /// One LMS (or NLMS) step towards raw targets `t`; returns the outputs before the
    /// update. No update when `x` or `t` is not finite.
    // `&W * x`: nalgebra's `W * x` takes a fixed-size `W` by value, which copies it to the
    // stack on every call on the Cortex-M4 (measured in firmware/qemu/README.md).
    #[allow(clippy::op_ref)]
    pub fn learn(&mut self, x: &SVector<f32, I>, t: &SVector<f32, O>) -> SVector<f32, O> {
        let xn = self.input.normalise(x);
        let yn = &self.w * xn + self.b;
        let tn = self.output.invert(t);
        if xn.iter().chain(tn.iter()).all(|v| v.is_finite()) {
            let mu = if self.params.normalised {
                self.params.learning_rate / (self.params.regularisation + 1.0 + xn.norm_squared())
            } else {
                self.params.learning_rate
            };
            let step = (tn - yn) * mu;
            self.w += step * xn.transpose();
            self.b += step;
        }
        self.output.apply(&yn)
    }
}

/// What [`OnlinePredictor::step`] gives for one new sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Forecast {
    /// The forecast of the sample `horizon` steps ahead, once `TAPS` samples have arrived.
    pub value: Option<f32>,
    /// The forecast made `horizon` steps ago for the sample that just arrived, and its error
    /// (sample − forecast).
    pub matured: Option<(f32, f32)>,
}

/// The lecture's online predictor: a linear neuron on `x(t) … x(t − TAPS + 1)` forecasting
/// `x(t + d)`, learning each sample; `HISTORY` past samples and forecasts are kept.
#[derive(Clone, Debug, PartialEq)]
pub struct OnlinePredictor<const TAPS: usize, const HISTORY: usize> {
    neuron: LinearNeuron<TAPS, 1>,
    samples: [f32; HISTORY],
    forecasts: [f32; HISTORY],
    /// Samples received, saturating.
    received: u32,
    /// Ring index of the newest sample.
    newest: usize,
    horizon: usize,
}

impl<const TAPS: usize, const HISTORY: usize> OnlinePredictor<TAPS, HISTORY> {
    /// Build from a `linear-neuron` file with `TAPS` inputs, one output and a horizon `d`
    /// with `1 ≤ d ≤ HISTORY − TAPS`.
    pub fn from_model(model: &ModelView<'_>) -> Result<Self, DecodeError> {
        let neuron = LinearNeuron::<TAPS, 1>::from_model(model)?;
        let horizon = neuron.params.horizon as usize;
        let room = HISTORY.saturating_sub(TAPS);
        if !(1..=room).contains(&horizon) {
            return Err(KindError::Param {
                kind: NetworkKind::LinearNeuron,
                name: "horizon",
                value: (horizon as f32).into(),
                range: ParamRange::Integer {
                    min: 1,
                    max: room.min(u32::MAX as usize) as u32,
                },
            }
            .into());
        }
        Ok(Self {
            neuron,
            samples: [0.0; HISTORY],
            forecasts: [0.0; HISTORY],
            received: 0,
            newest: 0,
            horizon,
        })
    }

    /// The neuron (its weights and parameters).
    pub fn neuron(&self) -> &LinearNeuron<TAPS, 1> {
        &self.neuron
    }

    /// The forecast horizon `d` in samples.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Ring index of the value `lag` samples before the newest (`lag < HISTORY`).
    fn index(&self, lag: usize) -> usize {
        (self.newest + HISTORY - lag % HISTORY.max(1)) % HISTORY.max(1)
    }

    /// The window `x(t − lag) … x(t − lag − TAPS + 1)`.
    fn window(&self, lag: usize) -> SVector<f32, TAPS> {
        let mut w = SVector::<f32, TAPS>::zeros();
        for (k, slot) in w.iter_mut().enumerate() {
            *slot = self
                .samples
                .get(self.index(lag + k))
                .copied()
                .unwrap_or(0.0);
        }
        w
    }

    /// Take sample `x(t)`: learn from the window of `t − d` with target `x(t)`, then
    /// forecast `x(t + d)` from the window of `t`.
    pub fn step(&mut self, x: f32) -> Forecast {
        self.newest = (self.newest + 1) % HISTORY.max(1);
        if let Some(slot) = self.samples.get_mut(self.newest) {
            *slot = x;
        }
        self.received = self.received.saturating_add(1);
        let received = self.received as usize;
        let mut matured = None;
        if received >= TAPS + self.horizon {
            let past = self.window(self.horizon);
            self.neuron.learn(&past, &SVector::<f32, 1>::new(x));
            if let Some(&made) = self.forecasts.get(self.index(self.horizon)) {
                matured = Some((made, x - made));
            }
        }
        let mut value = None;
        if received >= TAPS {
            let forecast = self.neuron.predict(&self.window(0)).x;
            if let Some(slot) = self.forecasts.get_mut(self.newest) {
                *slot = forecast;
            }
            value = Some(forecast);
        }
        Forecast { value, matured }
    }
}

/// Golden record of an online run: input `x(t)`; outputs the forecast of `x(t + d)` and the
/// error of the forecast that matured at `t` (0 where there is none yet).
impl<const TAPS: usize, const HISTORY: usize> Replay for OnlinePredictor<TAPS, HISTORY> {
    const INPUTS: usize = 1;
    const OUTPUTS: usize = 2;

    fn model_crc(&self) -> u32 {
        self.neuron.crc
    }

    fn replay(&mut self, inputs: &[f32], outputs: &mut [f32]) {
        let forecast = self.step(inputs.first().copied().unwrap_or(f32::NAN));
        let values = [
            forecast.value.unwrap_or(0.0),
            forecast.matured.map_or(0.0, |(_, e)| e),
        ];
        for (slot, value) in outputs.iter_mut().zip(values) {
            *slot = value;
        }
    }
}
