//! Offline training of a synergy model (digest 003 §9 \[X\]): the envelopes of the training
//! protocol are factorised (NMF, k by VAF unless set), each frame's activations recomputed by
//! NNLS with the synergy matrix fixed (exactly as online), a short activation history stacked,
//! and the network fitted to the measured joint velocities, validated on held-out blocks.

use crate::decoder::features_at;
use crate::model::{MAX_HISTORY, SynergyModel, TrainingInfo};
use exo_learning::mlp::{self, Activation, Mlp, TrainOptions};
use exo_learning::nmf;
use exo_learning::nnls::{MAX_K, Nnls};
use exo_signal::emg::ChainConfig;
use exo_types::LOWER_LIMB_JOINTS;
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// A recorded training session: per frame the normalised envelopes and the measured joint
/// velocities.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrainingData {
    /// Frame rate, Hz.
    pub frame_rate_hz: f64,
    /// Envelope per model channel, fraction of MVC, one row per frame.
    pub envelopes: Vec<Vec<f64>>,
    /// Measured joint velocities (ankle, knee, hip), rad/s, one row per frame.
    pub velocities: Vec<[f64; LOWER_LIMB_JOINTS]>,
    /// Frames where a new recording starts (the history does not reach across); 0 implied.
    pub starts: Vec<usize>,
}

/// What a model is trained for: the EMG set-up it will see.
#[derive(Clone, Debug, PartialEq)]
pub struct Setup {
    /// EMG sample rate, Hz.
    pub sample_rate_hz: f64,
    /// The EMG chain.
    pub chain: ChainConfig,
    /// Muscle names.
    pub channel_names: Vec<String>,
    /// EMG frame channel of each model channel.
    pub channel_map: Vec<u8>,
    /// Envelope at MVC per model channel, V (the envelopes were divided by it).
    pub mvc_envelope_v: Vec<f64>,
}

/// Training settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Settings {
    /// Number of synergies; none: the smallest k with VAF ≥ `vaf_threshold`.
    pub k: Option<usize>,
    /// Largest k tried.
    pub k_max: usize,
    /// VAF threshold for choosing k.
    pub vaf_threshold: f64,
    /// Frames of activation history fed to the network.
    pub history: usize,
    /// Hidden-layer widths.
    pub hidden: Vec<usize>,
    /// Hidden activation.
    pub activation: Activation,
    /// Joints the network drives.
    pub joints: Vec<u8>,
    /// Held-out validation: every n-th block of `block_s` seconds.
    pub validation_every: usize,
    /// Validation block length, s.
    pub block_s: f64,
    /// NMF restarts.
    pub restarts: usize,
    /// Network training.
    pub mlp: TrainOptions,
    /// Seed of the network's start.
    pub seed: u64,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            k: None,
            k_max: 6,
            vaf_threshold: 0.9,
            history: 8,
            hidden: vec![32, 32],
            activation: Activation::Tanh,
            joints: vec![0, 1, 2],
            validation_every: 5,
            block_s: 1.0,
            restarts: 5,
            mlp: TrainOptions {
                learning_rate: 2e-3,
                max_epochs: 150,
                patience: 30,
                ..TrainOptions::default()
            },
            seed: 1,
        }
    }
}

/// Why training failed.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Data that cannot train a model.
    #[error("training data: {0}")]
    Data(String),
    /// The factorisation failed.
    #[error("synergy extraction: {0}")]
    Nmf(#[from] nmf::NmfError),
    /// The network failed.
    #[error("network: {0}")]
    Mlp(#[from] mlp::MlpError),
    /// The result is not a valid model.
    #[error(transparent)]
    Model(#[from] crate::model::ModelError),
}

/// Progress of a training run.
#[derive(Clone, Copy, Debug)]
pub enum Progress {
    /// NMF with k synergies, restart, iteration.
    Nmf(usize, usize, usize),
    /// Network epoch, training loss, validation loss.
    Epoch(usize, f64, f64),
}

/// Trains a model on `data` for `setup`.
pub fn train(
    data: &TrainingData,
    setup: &Setup,
    s: &Settings,
    progress: &mut dyn FnMut(Progress),
) -> Result<SynergyModel, TrainError> {
    let n = data.envelopes.len();
    let m = setup.channel_map.len();
    if n < 100 || data.velocities.len() != n {
        return Err(TrainError::Data(format!(
            "{n} frames of envelopes and {} of velocities (need ≥ 100, equal)",
            data.velocities.len()
        )));
    }
    if data.envelopes.iter().any(|r| r.len() != m) {
        return Err(TrainError::Data(format!(
            "every envelope row needs {m} channels"
        )));
    }
    if !(s.history >= 1 && s.history <= MAX_HISTORY) {
        return Err(TrainError::Data(format!(
            "history {} (1..={MAX_HISTORY})",
            s.history
        )));
    }
    if !(data.frame_rate_hz > 0.0) {
        return Err(TrainError::Data("frame_rate_hz must be > 0".into()));
    }
    // The envelopes carry nothing above their 6 Hz low-pass: factorise at most ~6000 frames,
    // evenly strided (the NNLS activations below use every frame).
    let stride = n.div_ceil(6000).max(1);
    let rows: Vec<usize> = (0..n).step_by(stride).collect();
    let a = DMatrix::from_fn(rows.len(), m, |r, c| data.envelopes[rows[r]][c].max(0.0));
    let k_max = s.k_max.min(m).clamp(1, MAX_K);
    let base = nmf::Options {
        restarts: s.restarts,
        seed: s.seed,
        ..nmf::Options::new(1)
    };
    let (fit, curve) = match s.k {
        Some(k) => {
            let f = nmf::factorise(&a, &nmf::Options { k, ..base }, &mut |r, i| {
                progress(Progress::Nmf(k, r, i))
            })?;
            let c = vec![(k, f.vaf)];
            (f, c)
        }
        None => {
            let curve = nmf::vaf_curve(&a, k_max, &base, &mut |k, r, i| {
                progress(Progress::Nmf(k, r, i))
            })?;
            let k = nmf::choose_k(&curve, s.vaf_threshold).unwrap_or(1);
            let c = curve.iter().map(|p| (p.k, p.fit.vaf)).collect();
            let f = curve
                .into_iter()
                .find(|p| p.k == k)
                .map(|p| p.fit)
                .ok_or_else(|| TrainError::Data("no factorisation".into()))?;
            (f, c)
        }
    };
    let k = fit.w.nrows();
    let synergies: Vec<Vec<f64>> = (0..k)
        .map(|r| fit.w.row(r).iter().copied().collect())
        .collect();
    let rows: Vec<&[f64]> = synergies.iter().map(|r| r.as_slice()).collect();
    let solver = Nnls::new(&rows).map_err(|e| TrainError::Data(e.to_string()))?;
    let mut acts = vec![[0.0; MAX_K]; n];
    for (row, act) in data.envelopes.iter().zip(acts.iter_mut()) {
        let e: Vec<f64> = row.iter().map(|v| v.max(0.0)).collect();
        solver.solve(&e, &mut act[..k]);
    }
    // Features with history; the start of each recording bounds the history.
    let f = k * s.history;
    let mut starts = data.starts.clone();
    starts.push(0);
    starts.sort_unstable();
    let mut x = vec![0.0; n * f];
    for t in 0..n {
        let start = starts
            .iter()
            .rev()
            .find(|st| **st <= t)
            .copied()
            .unwrap_or(0);
        features_at(&acts, start, t, k, s.history, &mut x[t * f..(t + 1) * f]);
    }
    let o = s.joints.len();
    if o == 0
        || s.joints
            .iter()
            .any(|j| usize::from(*j) >= LOWER_LIMB_JOINTS)
    {
        return Err(TrainError::Data("joints must name 1..=3 of 0, 1, 2".into()));
    }
    let labels: Vec<f64> = data
        .velocities
        .iter()
        .flat_map(|v| s.joints.iter().map(move |j| v[usize::from(*j)]))
        .collect();
    if !x.iter().chain(&labels).all(|v| v.is_finite()) {
        return Err(TrainError::Data("a non-finite envelope or velocity".into()));
    }
    let stat = |w: usize, v: &[f64], i: usize| -> (f64, f64, f64, f64) {
        let col = v.iter().skip(i).step_by(w);
        let cnt = (v.len() / w) as f64;
        let mean = col.clone().sum::<f64>() / cnt;
        let var = col.clone().map(|a| (a - mean).powi(2)).sum::<f64>() / cnt;
        let (lo, hi) = col.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), a| {
            (l.min(*a), h.max(*a))
        });
        (mean, var.sqrt(), lo, hi)
    };
    let fstats: Vec<_> = (0..f).map(|i| stat(f, &x, i)).collect();
    let feature_mean: Vec<f64> = fstats.iter().map(|s| s.0).collect();
    let feature_std: Vec<f64> = fstats
        .iter()
        .map(|s| if s.1 > 1e-9 { s.1 } else { 1.0 })
        .collect();
    // Outputs scaled by each joint's largest |velocity|, so the rare fast peaks sit at ±1
    // instead of many standard deviations out (where a tanh network is slow to reach).
    let target_scale: Vec<f64> = (0..o)
        .map(|i| {
            let (_, _, lo, hi) = stat(o, &labels, i);
            lo.abs().max(hi.abs()).max(1e-3)
        })
        .collect();
    let xs: Vec<f64> = x
        .iter()
        .enumerate()
        .map(|(i, v)| (v - feature_mean[i % f]) / feature_std[i % f])
        .collect();
    let ys: Vec<f64> = labels
        .iter()
        .enumerate()
        .map(|(i, v)| v / target_scale[i % o])
        .collect();
    // Held-out validation: every n-th block of block_s.
    let block = ((s.block_s * data.frame_rate_hz).round() as usize).max(1);
    let every = s.validation_every.max(2);
    let (mut xt, mut yt, mut xv, mut yv) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for t in 0..n {
        let (dx, dy) = if (t / block) % every == every - 1 {
            (&mut xv, &mut yv)
        } else {
            (&mut xt, &mut yt)
        };
        dx.extend_from_slice(&xs[t * f..(t + 1) * f]);
        dy.extend_from_slice(&ys[t * o..(t + 1) * o]);
    }
    let mut sizes = vec![f];
    sizes.extend(&s.hidden);
    sizes.push(o);
    let mut net = Mlp::new(&sizes, s.activation, s.seed)?;
    let report = mlp::train(
        &mut net,
        &xt,
        &yt,
        (!xv.is_empty()).then_some((xv.as_slice(), yv.as_slice())),
        &s.mlp,
        &mut |e, tl, vl| progress(Progress::Epoch(e, tl, vl)),
    )?;
    // Validation RMSE per joint, rad/s.
    let mut sq = vec![0.0; o];
    let mut scratch = net.scratch();
    let nv = xv.len() / f;
    for r in 0..nv {
        let p = net.forward(&xv[r * f..(r + 1) * f], &mut scratch);
        for j in 0..o {
            sq[j] += ((p[j] - yv[r * o + j]) * target_scale[j]).powi(2);
        }
    }
    let model = SynergyModel {
        sample_rate_hz: setup.sample_rate_hz,
        frame_rate_hz: data.frame_rate_hz,
        chain: setup.chain.clone(),
        channel_names: setup.channel_names.clone(),
        channel_map: setup.channel_map.clone(),
        mvc_envelope_v: setup.mvc_envelope_v.clone(),
        synergies,
        history: s.history,
        joints: s.joints.clone(),
        feature_mean,
        feature_std,
        feature_min: fstats.iter().map(|s| s.2).collect(),
        feature_max: fstats.iter().map(|s| s.3).collect(),
        target_scale_radps: target_scale,
        network: net,
        training: TrainingInfo {
            frames: n,
            vaf: fit.vaf,
            vaf_curve: curve,
            epochs: report.epochs,
            validation_rmse_radps: sq.iter().map(|v| (v / nv.max(1) as f64).sqrt()).collect(),
        },
    };
    model.validate()?;
    Ok(model)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::decoder::Decoder;
    use exo_learning::rng::SplitMix64;

    /// Envelopes from two known synergies driven by a smooth velocity: the model must recover
    /// the velocity from them, online, frame by frame.
    #[test]
    fn a_model_trained_on_synergy_driven_envelopes_predicts_the_velocity_online() {
        let w = [[0.9, 0.4, 0.0, 0.1], [0.0, 0.2, 0.8, 0.5]];
        let mut rng = SplitMix64::new(5);
        let fr = 120.0;
        let mut data = TrainingData {
            frame_rate_hz: fr,
            ..TrainingData::default()
        };
        let sample = |t: f64, rng: &mut SplitMix64| {
            let v = 0.8 * (0.7 * t).sin() * (0.31 * t).cos();
            let c = [0.3 * v.max(0.0) + 0.05, 0.3 * (-v).max(0.0) + 0.05];
            let env: Vec<f64> = (0..4)
                .map(|m| (c[0] * w[0][m] + c[1] * w[1][m]) * (1.0 + 0.03 * rng.normal()))
                .collect();
            (env, v)
        };
        for i in 0..6000 {
            let (env, v) = sample(i as f64 / fr, &mut rng);
            data.envelopes.push(env);
            data.velocities.push([0.0, v, 0.0]);
        }
        let setup = Setup {
            sample_rate_hz: 1000.0,
            chain: ChainConfig::default(),
            channel_names: (0..4).map(|c| format!("m{c}")).collect(),
            channel_map: vec![0, 1, 2, 3],
            mvc_envelope_v: vec![1e-3; 4],
        };
        let settings = Settings {
            joints: vec![1],
            history: 2,
            hidden: vec![12],
            ..Settings::default()
        };
        let model = train(&data, &setup, &settings, &mut |_| {}).unwrap();
        assert_eq!(model.k(), 2, "VAF curve {:?}", model.training.vaf_curve);
        assert!(model.training.vaf > 0.99);
        assert!(
            model.training.validation_rmse_radps[0] < 0.05,
            "{:?}",
            model.training
        );
        // Online on fresh data: envelopes in volts through the decoder.
        let mut d = Decoder::new(model, 0.1).unwrap();
        let mut se = 0.0;
        let n = 600;
        for i in 0..n {
            let (env, v) = sample(100.0 + i as f64 / fr, &mut rng);
            let volts: Vec<f64> = env.iter().map(|e| e * 1e-3).collect();
            let out = d.step(&volts);
            se += (out.velocity_radps[1].unwrap() - v).powi(2);
        }
        let rmse = (se / n as f64).sqrt();
        assert!(rmse < 0.06, "online RMSE {rmse} rad/s");
    }

    #[test]
    fn too_little_or_inconsistent_data_is_refused() {
        let setup = Setup {
            sample_rate_hz: 1000.0,
            chain: ChainConfig::default(),
            channel_names: vec!["a".into()],
            channel_map: vec![0],
            mvc_envelope_v: vec![1e-3],
        };
        let data = TrainingData {
            frame_rate_hz: 120.0,
            envelopes: vec![vec![0.1]; 50],
            velocities: vec![[0.0; 3]; 50],
            starts: vec![],
        };
        let e = train(&data, &setup, &Settings::default(), &mut |_| {}).unwrap_err();
        assert!(e.to_string().contains("need ≥ 100"), "{e}");
    }
}
