//! The trained synergy model and its file.
//!
//! A model holds everything the online stage needs to reproduce the features it was trained
//! on: the EMG chain's settings, the channel map, the MVC normalisation, the synergy matrix,
//! the activation history length, the feature standardisation and training range, and the
//! network's weights.
//!
//! **File**: one header line `exo-synergy-model <version> crc32=<8 hex digits>`, then the model
//! as JSON. The CRC-32 (IEEE 802.3, as zlib's `crc32`) covers every byte after the header's
//! newline, so a truncated, edited or corrupted file is refused before it is parsed. A file of
//! another version, a model whose shapes disagree, or one trained for another EMG set-up than
//! the stage's is refused with the reason.

use exo_learning::mlp::Mlp;
use exo_learning::nnls::{MAX_K, MAX_M};
use exo_signal::emg::ChainConfig;
use exo_types::{LOWER_LIMB_JOINTS, MAX_EMG_CHANNELS};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The first word of a model file.
pub const FORMAT: &str = "exo-synergy-model";
/// The version this build reads and writes.
pub const VERSION: u32 = 1;
/// Longest activation history, frames.
pub const MAX_HISTORY: usize = 16;

/// How the model was made (reported, not used online).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingInfo {
    /// Frames used (training and validation).
    pub frames: usize,
    /// VAF of the synergy matrix on the training envelopes.
    pub vaf: f64,
    /// VAF per k tried, `(k, vaf)`.
    pub vaf_curve: Vec<(usize, f64)>,
    /// Epochs the network trained.
    pub epochs: usize,
    /// RMS error on the validation split per output, rad/s.
    pub validation_rmse_radps: Vec<f64>,
}

/// A trained model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SynergyModel {
    /// EMG sample rate, Hz.
    pub sample_rate_hz: f64,
    /// Frame (output) rate the history is counted in, Hz.
    pub frame_rate_hz: f64,
    /// The EMG chain the envelopes came from.
    pub chain: ChainConfig,
    /// Name of each model channel (muscle).
    pub channel_names: Vec<String>,
    /// EMG frame channel of each model channel.
    pub channel_map: Vec<u8>,
    /// Envelope at MVC per model channel, V.
    pub mvc_envelope_v: Vec<f64>,
    /// Synergies, k rows over the model channels (unit norm).
    pub synergies: Vec<Vec<f64>>,
    /// Frames of activations fed to the network (the current one included).
    pub history: usize,
    /// Joint of each network output (0 ankle, 1 knee, 2 hip).
    pub joints: Vec<u8>,
    /// Feature means (standardisation).
    pub feature_mean: Vec<f64>,
    /// Feature standard deviations (standardisation).
    pub feature_std: Vec<f64>,
    /// Smallest value of each feature in training.
    pub feature_min: Vec<f64>,
    /// Largest value of each feature in training.
    pub feature_max: Vec<f64>,
    /// Output scale: the network predicts velocity / scale, rad/s per unit.
    pub target_scale_radps: Vec<f64>,
    /// The network.
    pub network: Mlp,
    /// How it was made.
    pub training: TrainingInfo,
}

/// Why a model was refused.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The error.
        source: std::io::Error,
    },
    /// Not a model file.
    #[error("not an {FORMAT} file (header {0:?})")]
    Header(String),
    /// Another version.
    #[error("model file version {found}; this build reads version {VERSION}")]
    Version {
        /// The file's version.
        found: String,
    },
    /// The checksum does not match: the file is corrupt or was edited.
    #[error(
        "checksum mismatch: header says {expected:08x}, content is {found:08x} (corrupt or edited file)"
    )]
    Checksum {
        /// From the header.
        expected: u32,
        /// Of the content.
        found: u32,
    },
    /// The JSON does not parse as a model.
    #[error("model content: {0}")]
    Json(String),
    /// Shapes or values that cannot be a model.
    #[error("invalid model: {0}")]
    Invalid(String),
    /// A model for another set-up than the stage's.
    #[error("model does not fit this configuration: {0}")]
    Mismatch(String),
}

/// CRC-32 (IEEE 802.3, reflected, polynomial 0xEDB88320), as zlib's `crc32`.
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for b in bytes {
        crc ^= u32::from(*b);
        for _ in 0..8 {
            let mask = (crc & 1).wrapping_neg();
            crc = (crc >> 1) ^ (0xEDB8_8320 & mask);
        }
    }
    !crc
}

fn invalid(msg: impl Into<String>) -> ModelError {
    ModelError::Invalid(msg.into())
}

impl SynergyModel {
    /// Synergies.
    pub fn k(&self) -> usize {
        self.synergies.len()
    }

    /// Model channels.
    pub fn m(&self) -> usize {
        self.channel_map.len()
    }

    /// Network input width.
    pub fn features(&self) -> usize {
        self.k() * self.history
    }

    /// An untrained model of a given shape, for benchmarks and tests of the online path (whose
    /// cost does not depend on the values): 1 kHz EMG, 120 Hz frames, the default chain, model
    /// channel c read from frame channel c with an MVC envelope of 1 mV, identity
    /// standardisation, training range [0, 1] per feature, unit output scale, and a tanh network
    /// `k·history → hidden… → joints` with seeded Glorot weights.
    pub fn untrained(
        synergies: Vec<Vec<f64>>,
        history: usize,
        hidden: &[usize],
        joints: Vec<u8>,
        seed: u64,
    ) -> Result<Self, ModelError> {
        let m = synergies.first().map_or(0, |r| r.len());
        let f = synergies.len() * history;
        let mut sizes = vec![f];
        sizes.extend_from_slice(hidden);
        sizes.push(joints.len());
        let network = Mlp::new(&sizes, exo_learning::mlp::Activation::Tanh, seed)
            .map_err(|e| invalid(e.to_string()))?;
        let model = Self {
            sample_rate_hz: 1000.0,
            frame_rate_hz: 120.0,
            chain: ChainConfig::default(),
            channel_names: (0..m).map(|c| format!("m{c}")).collect(),
            channel_map: (0..m as u8).collect(),
            mvc_envelope_v: vec![1e-3; m],
            synergies,
            history,
            target_scale_radps: vec![1.0; joints.len()],
            joints,
            feature_mean: vec![0.0; f],
            feature_std: vec![1.0; f],
            feature_min: vec![0.0; f],
            feature_max: vec![1.0; f],
            network,
            training: TrainingInfo::default(),
        };
        model.validate()?;
        Ok(model)
    }

    /// Checks shapes and values.
    pub fn validate(&self) -> Result<(), ModelError> {
        let (k, m) = (self.k(), self.m());
        if !(self.sample_rate_hz > 0.0 && self.frame_rate_hz > 0.0) {
            return Err(invalid("rates must be > 0"));
        }
        self.chain
            .validate(self.sample_rate_hz)
            .map_err(|e| invalid(e.to_string()))?;
        if m == 0 || m > MAX_M.min(MAX_EMG_CHANNELS) {
            return Err(invalid(format!("{m} channels (1..={MAX_M})")));
        }
        if self.channel_names.len() != m || self.mvc_envelope_v.len() != m {
            return Err(invalid(
                "channel_names and mvc_envelope_v need one entry per channel",
            ));
        }
        let mut seen = 0u32;
        for c in &self.channel_map {
            if usize::from(*c) >= MAX_EMG_CHANNELS || seen & (1 << c) != 0 {
                return Err(invalid(format!(
                    "channel_map {:?}: entries must be distinct and < 16",
                    self.channel_map
                )));
            }
            seen |= 1 << c;
        }
        if !self
            .mvc_envelope_v
            .iter()
            .all(|v| v.is_finite() && *v > 0.0)
        {
            return Err(invalid("mvc_envelope_v must be finite and > 0"));
        }
        if k == 0 || k > MAX_K || self.synergies.iter().any(|r| r.len() != m) {
            return Err(invalid(format!(
                "synergies must be 1..={MAX_K} rows of {m}"
            )));
        }
        if !self
            .synergies
            .iter()
            .flatten()
            .all(|v| v.is_finite() && *v >= 0.0)
            || self.synergies.iter().any(|r| r.iter().all(|v| *v == 0.0))
        {
            return Err(invalid(
                "synergies must be finite, non-negative and no row zero",
            ));
        }
        if self.history == 0 || self.history > MAX_HISTORY {
            return Err(invalid(format!(
                "history {} (1..={MAX_HISTORY})",
                self.history
            )));
        }
        let o = self.joints.len();
        if o == 0
            || o > LOWER_LIMB_JOINTS
            || self
                .joints
                .iter()
                .any(|j| usize::from(*j) >= LOWER_LIMB_JOINTS)
        {
            return Err(invalid("joints must name 1..=3 of ankle 0, knee 1, hip 2"));
        }
        let f = self.features();
        for (v, name) in [
            (&self.feature_mean, "feature_mean"),
            (&self.feature_std, "feature_std"),
            (&self.feature_min, "feature_min"),
            (&self.feature_max, "feature_max"),
        ] {
            if v.len() != f || !v.iter().all(|x| x.is_finite()) {
                return Err(invalid(format!("{name} needs {f} finite values")));
            }
        }
        if !self.feature_std.iter().all(|s| *s > 0.0)
            || self
                .feature_min
                .iter()
                .zip(&self.feature_max)
                .any(|(a, b)| a > b)
        {
            return Err(invalid(
                "feature_std must be > 0 and feature_min ≤ feature_max",
            ));
        }
        if self.target_scale_radps.len() != o
            || !self
                .target_scale_radps
                .iter()
                .all(|s| s.is_finite() && *s > 0.0)
        {
            return Err(invalid(
                "target_scale_radps needs one positive value per joint",
            ));
        }
        self.network
            .validate()
            .map_err(|e| invalid(e.to_string()))?;
        if self.network.inputs() != f || self.network.outputs() != o {
            return Err(invalid(format!(
                "network is {} → {}, the model needs {f} → {o}",
                self.network.inputs(),
                self.network.outputs()
            )));
        }
        Ok(())
    }

    /// Checks the model against the stage's EMG set-up.
    pub fn check_against(
        &self,
        sample_rate_hz: f64,
        channels: u8,
        chain: &ChainConfig,
    ) -> Result<(), ModelError> {
        if (self.sample_rate_hz - sample_rate_hz).abs() > 1e-9 {
            return Err(ModelError::Mismatch(format!(
                "trained at {} Hz EMG, the stage samples at {sample_rate_hz} Hz",
                self.sample_rate_hz
            )));
        }
        if let Some(c) = self.channel_map.iter().find(|c| **c >= channels) {
            return Err(ModelError::Mismatch(format!(
                "model reads EMG channel {c}, the stage has {channels} channels"
            )));
        }
        if &self.chain != chain {
            return Err(ModelError::Mismatch(
                "trained with other EMG chain settings ([synergy.chain]) than the stage's".into(),
            ));
        }
        Ok(())
    }

    /// The file's bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>, ModelError> {
        self.validate()?;
        let body = serde_json::to_vec_pretty(self).map_err(|e| ModelError::Json(e.to_string()))?;
        let mut out = format!("{FORMAT} {VERSION} crc32={:08x}\n", crc32(&body)).into_bytes();
        out.extend_from_slice(&body);
        Ok(out)
    }

    /// Parses and checks a file's bytes.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, ModelError> {
        let nl = bytes
            .iter()
            .position(|b| *b == b'\n')
            .unwrap_or(bytes.len());
        let header = String::from_utf8_lossy(&bytes[..nl.min(120)]).into_owned();
        let mut words = header.split_whitespace();
        if words.next() != Some(FORMAT) {
            return Err(ModelError::Header(header));
        }
        let version = words.next().unwrap_or("").to_string();
        if version != VERSION.to_string() {
            return Err(ModelError::Version { found: version });
        }
        let expected = words
            .next()
            .and_then(|w| w.strip_prefix("crc32="))
            .and_then(|h| u32::from_str_radix(h, 16).ok())
            .ok_or_else(|| ModelError::Header(header.clone()))?;
        let body = bytes.get(nl + 1..).unwrap_or(&[]);
        let found = crc32(body);
        if found != expected {
            return Err(ModelError::Checksum { expected, found });
        }
        let model: SynergyModel =
            serde_json::from_slice(body).map_err(|e| ModelError::Json(e.to_string()))?;
        model.validate()?;
        Ok(model)
    }

    /// Writes the model to `path`.
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        let bytes = self.to_bytes()?;
        std::fs::write(path, bytes).map_err(|source| ModelError::Io {
            path: path.display().to_string(),
            source,
        })
    }

    /// Reads and checks the model at `path`.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let bytes = std::fs::read(path).map_err(|source| ModelError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_bytes(&bytes)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn small_model() -> SynergyModel {
        let synergies = vec![vec![0.8, 0.6, 0.0, 0.0], vec![0.0, 0.0, 0.6, 0.8]];
        let mut m = SynergyModel::untrained(synergies, 2, &[5], vec![1, 2], 3).unwrap();
        // A standardisation that is not the identity, so that tests see it applied.
        m.feature_mean = vec![0.1; 4];
        m.feature_std = vec![0.2; 4];
        m
    }

    #[test]
    fn crc32_matches_the_standard_check_value() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
    }

    #[test]
    fn a_model_round_trips_through_its_file_bytes() {
        let m = small_model();
        let bytes = m.to_bytes().unwrap();
        assert!(bytes.starts_with(b"exo-synergy-model 1 crc32="));
        assert_eq!(SynergyModel::from_bytes(&bytes).unwrap(), m);
    }

    #[test]
    fn corrupt_truncated_foreign_and_mismatched_files_are_refused_with_the_reason() {
        let m = small_model();
        let bytes = m.to_bytes().unwrap();
        let mut flipped = bytes.clone();
        let i = bytes.len() - 10;
        flipped[i] ^= 0x04;
        assert!(matches!(
            SynergyModel::from_bytes(&flipped),
            Err(ModelError::Checksum { .. })
        ));
        assert!(matches!(
            SynergyModel::from_bytes(&bytes[..bytes.len() / 2]),
            Err(ModelError::Checksum { .. })
        ));
        assert!(matches!(
            SynergyModel::from_bytes(b"hello\n{}"),
            Err(ModelError::Header(_))
        ));
        let v2 = String::from_utf8(bytes.clone())
            .unwrap()
            .replacen(" 1 crc32", " 2 crc32", 1);
        let e = SynergyModel::from_bytes(v2.as_bytes()).unwrap_err();
        assert!(e.to_string().contains("version 2"), "{e}");
        // A consistent checksum over content that is not a valid model.
        let mut bad = m.clone();
        bad.history = 3;
        let body = serde_json::to_vec(&bad).unwrap();
        let mut file = format!("{FORMAT} {VERSION} crc32={:08x}\n", crc32(&body)).into_bytes();
        file.extend(body);
        let e = SynergyModel::from_bytes(&file).unwrap_err();
        assert!(e.to_string().contains("feature_mean"), "{e}");
        // The right file for another set-up.
        assert!(matches!(
            m.check_against(2000.0, 6, &ChainConfig::default()),
            Err(ModelError::Mismatch(_))
        ));
        assert!(matches!(
            m.check_against(1000.0, 3, &ChainConfig::default()),
            Err(ModelError::Mismatch(_))
        ));
        let other = ChainConfig {
            envelope_hz: 4.0,
            ..ChainConfig::default()
        };
        assert!(matches!(
            m.check_against(1000.0, 6, &other),
            Err(ModelError::Mismatch(_))
        ));
        m.check_against(1000.0, 6, &ChainConfig::default()).unwrap();
        let e = SynergyModel::load(Path::new("/nonexistent/model.exo")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/model.exo"), "{e}");
    }
}
