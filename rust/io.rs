//! safetensors files: a reward net (`phirl_gym.reward_net`) or a whole trainer (`phirl_gym.trainer`).
//!
//! Tensor names follow a torch `nn.Sequential` state dict (`reward.0.weight`, ..., `potential.0.weight`,
//! ..., `obs_mean`, `obs_var`, and `demo_low`, `demo_high` once the net has a demonstrations' range);
//! metadata holds `format`, `format_version`, `gamma`, `hidden`, `level_weight` (absent from files
//! written before it: [`LEGACY_LEVEL_WEIGHT`]), `obs_dim`, `obs_keys` and, for a net with level anchors,
//! `level_threshold` (the anchored threshold's value when saved; it loads as fixed). Trainer files add `obs_count`,
//! the Adam moments (`disc_adam.m.<name>`, `disc_adam.v.<name>`, `shape_adam.m.<name>`,
//! `shape_adam.v.<name>`) and metadata for the config (`trainer_config`: the core fields of `TrainerConfig`
//! as a JSON object, see `TrainerConfig::to_json`), Adam steps, RNG and rounds.

use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

use ndarray::Array1;
use rand_chacha::ChaCha8Rng;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use safetensors::SafeTensorError;

use crate::error::{CoreError, Result};
use crate::file_err;
use crate::nn::RunningNorm;
use crate::reward::{LevelThreshold, NetParams, RewardNet, StateRange, LEGACY_LEVEL_WEIGHT};
use crate::trainer::{Optimizer, Trainer, TrainerConfig};

pub const FORMAT_VERSION: u32 = 1;
const NET_FORMAT: &str = "phirl_gym.reward_net";
const TRAINER_FORMAT: &str = "phirl_gym.trainer";

/// An owned tensor ready to serialise.
struct OwnedTensor {
    name: String,
    dtype: Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

fn f32_tensor(name: String, shape: Vec<usize>, data: &[f32]) -> OwnedTensor {
    let bytes = data.iter().flat_map(|v| v.to_le_bytes()).collect();
    OwnedTensor { name, dtype: Dtype::F32, shape, bytes }
}

fn params_tensors(prefix: &str, params: &NetParams) -> Vec<OwnedTensor> {
    params
        .named_tensors()
        .into_iter()
        .map(|(name, shape, data)| f32_tensor(format!("{prefix}{name}"), shape, data))
        .collect()
}

fn net_tensors(net: &RewardNet) -> Vec<OwnedTensor> {
    let mut out = params_tensors("", &net.params);
    out.push(f32_tensor(
        "obs_mean".into(),
        vec![net.obs_dim],
        net.norm.mean.as_slice().unwrap_or(&net.norm.mean.to_vec()),
    ));
    out.push(f32_tensor(
        "obs_var".into(),
        vec![net.obs_dim],
        net.norm.var.as_slice().unwrap_or(&net.norm.var.to_vec()),
    ));
    if let Some(range) = &net.demo_range {
        for (name, bound) in [("demo_low", &range.low), ("demo_high", &range.high)] {
            out.push(f32_tensor(name.into(), vec![net.obs_dim], &bound.to_vec()));
        }
    }
    out
}

fn net_metadata(net: &RewardNet, format: &str) -> HashMap<String, String> {
    let obs_keys = serde_json::to_string(&net.obs_keys).unwrap_or_else(|_| "null".into());
    let mut out = HashMap::from([
        ("format".into(), format.into()),
        ("format_version".into(), FORMAT_VERSION.to_string()),
        ("gamma".into(), net.gamma.to_string()),
        ("hidden".into(), serde_json::to_string(&net.hidden).unwrap_or_default()),
        ("level_weight".into(), net.level_weight.to_string()),
        ("obs_dim".into(), net.obs_dim.to_string()),
        ("obs_keys".into(), obs_keys),
    ]);
    if let Some(threshold) = net.level_threshold_value() {
        out.insert("level_threshold".into(), threshold.to_string());
    }
    out
}

fn serialize(tensors: &[OwnedTensor], metadata: HashMap<String, String>) -> Result<Vec<u8>> {
    let views = tensors
        .iter()
        .map(|t| Ok((t.name.clone(), TensorView::new(t.dtype, t.shape.clone(), &t.bytes)?)))
        .collect::<std::result::Result<Vec<_>, SafeTensorError>>()
        .map_err(|e| file_err!("cannot build tensors for saving: {e}"))?;
    let bytes =
        safetensors::tensor::serialize(views, Some(metadata)).map_err(|e| file_err!("cannot serialise model: {e}"))?;
    canonical_header(bytes)
}

fn sort_keys(value: serde_json::Value) -> serde_json::Value {
    match value {
        serde_json::Value::Object(map) => {
            let mut entries: Vec<_> = map.into_iter().collect();
            entries.sort_by(|a, b| a.0.cmp(&b.0));
            serde_json::Value::Object(entries.into_iter().map(|(k, v)| (k, sort_keys(v))).collect())
        }
        other => other,
    }
}

/// Rewrites the JSON header with sorted keys (safetensors writes the metadata map in hash order), so
/// saving the same state twice gives identical bytes.
fn canonical_header(bytes: Vec<u8>) -> Result<Vec<u8>> {
    let malformed = || file_err!("internal error: serialised header is malformed");
    let prefix: [u8; 8] = bytes.get(..8).ok_or_else(malformed)?.try_into().map_err(|_| malformed())?;
    let n = u64::from_le_bytes(prefix) as usize;
    let header = bytes.get(8..8 + n).ok_or_else(malformed)?;
    let value: serde_json::Value = serde_json::from_slice(header).map_err(|_| malformed())?;
    let mut sorted = sort_keys(value).to_string().into_bytes();
    sorted.resize(sorted.len().next_multiple_of(8), b' ');
    let mut out = Vec::with_capacity(8 + sorted.len() + bytes.len() - 8 - n);
    out.extend((sorted.len() as u64).to_le_bytes());
    out.extend(sorted);
    out.extend(&bytes[8 + n..]);
    Ok(out)
}

pub fn net_to_bytes(net: &RewardNet) -> Result<Vec<u8>> {
    serialize(&net_tensors(net), net_metadata(net, NET_FORMAT))
}

/// Metadata key of the Python-only config fields (`TrainerConfig.python_only()`, a JSON object): the core
/// stores them without reading them, so that a file names the backend (and device) that saved it.
pub const PYTHON_CONFIG_KEY: &str = "python_config";

pub fn trainer_to_bytes(trainer: &Trainer, python_config: &str) -> Result<Vec<u8>> {
    let net = &trainer.net;
    let mut tensors = net_tensors(net);
    tensors.push(OwnedTensor {
        name: "obs_count".into(),
        dtype: Dtype::F64,
        shape: vec![1],
        bytes: net.norm.count.to_le_bytes().to_vec(),
    });
    for (prefix, opt) in [("disc_adam", &trainer.disc_opt), ("shape_adam", &trainer.shape_opt)] {
        tensors.extend(params_tensors(&format!("{prefix}.m."), &opt.m));
        tensors.extend(params_tensors(&format!("{prefix}.v."), &opt.v));
    }
    let mut meta = net_metadata(net, TRAINER_FORMAT);
    let rng = &trainer.sampler.rng;
    meta.insert("trainer_config".into(), trainer.config.to_json()?);
    meta.insert(PYTHON_CONFIG_KEY.into(), python_config.into());
    meta.insert("disc_adam_step".into(), trainer.disc_opt.adam.step.to_string());
    meta.insert("shape_adam_step".into(), trainer.shape_opt.adam.step.to_string());
    meta.insert("n_rounds".into(), trainer.n_rounds.to_string());
    meta.insert("rng_seed".into(), rng.get_seed().iter().map(|b| format!("{b:02x}")).collect());
    meta.insert("rng_stream".into(), rng.get_stream().to_string());
    meta.insert("rng_word_pos".into(), rng.get_word_pos().to_string());
    serialize(&tensors, meta)
}

/// Writes `bytes` to a temporary file beside `path`, syncs it, then renames it over `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let io_err = |source| CoreError::Io { path: path.display().to_string(), source };
    let file_name = path.file_name().ok_or_else(|| file_err!("'{}' is not a file path", path.display()))?;
    let tmp = path.with_file_name(format!(".{}.tmp-{}", file_name.to_string_lossy(), std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(io_err)
}

pub fn read_file(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|source| CoreError::Io { path: path.display().to_string(), source })
}

/// A parsed file with error messages that name it.
struct Parsed<'a> {
    tensors: SafeTensors<'a>,
    meta: HashMap<String, String>,
    source: &'a str,
}

impl<'a> Parsed<'a> {
    fn new(bytes: &'a [u8], source: &'a str) -> Result<Self> {
        let tensors = SafeTensors::deserialize(bytes)
            .map_err(|e| file_err!("{source}: not a readable safetensors file (truncated or corrupt?): {e}"))?;
        let (_, header) =
            SafeTensors::read_metadata(bytes).map_err(|e| file_err!("{source}: unreadable header: {e}"))?;
        let meta = header.metadata().clone().unwrap_or_default();
        Ok(Parsed { tensors, meta, source })
    }

    fn meta(&self, key: &str) -> Result<&str> {
        self.meta.get(key).map(String::as_str).ok_or_else(|| file_err!("{}: metadata lacks '{key}'", self.source))
    }

    fn has_meta(&self, key: &str) -> bool {
        self.meta.contains_key(key)
    }

    fn parse<T: std::str::FromStr>(&self, key: &str) -> Result<T> {
        let text = self.meta(key)?;
        text.parse().map_err(|_| file_err!("{}: metadata '{key}' has an invalid value '{text}'", self.source))
    }

    fn json<T: serde::de::DeserializeOwned>(&self, key: &str) -> Result<T> {
        let text = self.meta(key)?;
        serde_json::from_str(text)
            .map_err(|_| file_err!("{}: metadata '{key}' has an invalid value '{text}'", self.source))
    }

    fn raw(&self, name: &str, dtype: Dtype, shape: &[usize]) -> Result<TensorView<'a>> {
        let view = self.tensors.tensor(name).map_err(|_| file_err!("{}: missing tensor '{name}'", self.source))?;
        if view.dtype() != dtype {
            return Err(file_err!("{}: tensor '{name}' has dtype {:?}, expected {dtype:?}", self.source, view.dtype()));
        }
        if view.shape() != shape {
            return Err(file_err!("{}: tensor '{name}' has shape {:?}, expected {shape:?}", self.source, view.shape()));
        }
        Ok(view)
    }

    fn floats(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>> {
        let view = self.raw(name, Dtype::F32, shape)?;
        let values: Vec<f32> =
            view.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        if values.iter().any(|v| !v.is_finite()) {
            return Err(file_err!("{}: tensor '{name}' contains NaN or Inf", self.source));
        }
        Ok(values)
    }

    /// Fills `into` (whose shape is the expected one) with the tensors named `prefix` + its names.
    fn fill_params(&self, prefix: &str, into: &mut NetParams) -> Result<()> {
        let expected: Vec<(String, Vec<usize>)> = into.named_tensors().into_iter().map(|(n, s, _)| (n, s)).collect();
        for ((name, shape), slot) in expected.iter().zip(into.slices_mut()) {
            slot.copy_from_slice(&self.floats(&format!("{prefix}{name}"), shape)?);
        }
        Ok(())
    }
}

fn net_from_parsed(file: &Parsed, formats: &[&str]) -> Result<RewardNet> {
    let format = file.meta("format")?;
    if !formats.contains(&format) {
        return Err(file_err!("{}: format '{format}' is not one of {formats:?}", file.source));
    }
    let version: u32 = file.parse("format_version")?;
    if version != FORMAT_VERSION {
        return Err(file_err!(
            "{}: unknown format_version {version} (this build reads version {FORMAT_VERSION})",
            file.source
        ));
    }
    let obs_dim: usize = file.parse("obs_dim")?;
    let gamma: f32 = file.parse("gamma")?;
    let hidden: Vec<usize> = file.json("hidden")?;
    let obs_keys: Option<Vec<String>> = file.json("obs_keys")?;
    let level_weight: f32 =
        if file.has_meta("level_weight") { file.parse("level_weight")? } else { LEGACY_LEVEL_WEIGHT };
    let mut net = RewardNet::new(obs_dim, &hidden, gamma, 0, obs_keys)
        .and_then(|net| net.with_level_weight(level_weight))
        .map_err(|e| file_err!("{}: invalid metadata: {e}", file.source))?;
    file.fill_params("", &mut net.params)?;
    let mean = file.floats("obs_mean", &[obs_dim])?;
    let var = file.floats("obs_var", &[obs_dim])?;
    if var.iter().any(|&v| v < 0.0) {
        return Err(file_err!("{}: tensor 'obs_var' has negative entries", file.source));
    }
    net.norm = RunningNorm { mean: Array1::from(mean), var: Array1::from(var), count: 0.0 };
    net.demo_range = demo_range_from_parsed(file, obs_dim)?;
    if file.has_meta("level_threshold") {
        let threshold: f32 = file.parse("level_threshold")?;
        if !threshold.is_finite() {
            return Err(file_err!("{}: metadata 'level_threshold' must be finite, got {threshold}", file.source));
        }
        net.level_threshold = Some(LevelThreshold::Fixed(threshold));
    }
    Ok(net)
}

/// The demonstrations' range: both tensors or neither (a net without one).
fn demo_range_from_parsed(file: &Parsed, obs_dim: usize) -> Result<Option<StateRange>> {
    let has = |name: &str| file.tensors.tensor(name).is_ok();
    match (has("demo_low"), has("demo_high")) {
        (false, false) => Ok(None),
        (true, true) => {
            let low = Array1::from(file.floats("demo_low", &[obs_dim])?);
            let high = Array1::from(file.floats("demo_high", &[obs_dim])?);
            if low.iter().zip(&high).any(|(lo, hi)| lo > hi) {
                return Err(file_err!("{}: tensor 'demo_low' exceeds 'demo_high'", file.source));
            }
            Ok(Some(StateRange { low, high }))
        }
        _ => Err(file_err!("{}: tensors 'demo_low' and 'demo_high' must come together", file.source)),
    }
}

/// Reads a reward net from a reward-net or trainer file; `source` names it in errors.
pub fn net_from_bytes(bytes: &[u8], source: &str) -> Result<RewardNet> {
    net_from_parsed(&Parsed::new(bytes, source)?, &[NET_FORMAT, TRAINER_FORMAT])
}

/// The trainer, and the Python-only config fields stored with it (None in files written before they were).
pub fn trainer_from_bytes(bytes: &[u8], source: &str) -> Result<(Trainer, Option<String>)> {
    let file = Parsed::new(bytes, source)?;
    let net = net_from_parsed(&file, &[TRAINER_FORMAT])?;
    let config = TrainerConfig::from_json(file.meta("trainer_config")?).map_err(|e| file_err!("{source}: {e}"))?;
    if config.hidden != net.hidden || config.gamma != net.gamma || config.level_weight != net.level_weight {
        return Err(file_err!("{source}: trainer_config disagrees with the net's hidden/gamma/level_weight metadata"));
    }
    let mut trainer =
        Trainer::new(net.obs_dim, config, net.obs_keys.clone()).map_err(|e| file_err!("{source}: {e}"))?;
    let count = file.raw("obs_count", Dtype::F64, &[1])?.data();
    let count =
        f64::from_le_bytes(count.try_into().map_err(|_| file_err!("{source}: tensor 'obs_count' is malformed"))?);
    trainer.net = net;
    trainer.net.norm.count = count;
    for (prefix, opt, step_key) in [
        ("disc_adam", &mut trainer.disc_opt, "disc_adam_step"),
        ("shape_adam", &mut trainer.shape_opt, "shape_adam_step"),
    ] {
        let Optimizer { adam, m, v } = opt;
        file.fill_params(&format!("{prefix}.m."), m)?;
        file.fill_params(&format!("{prefix}.v."), v)?;
        adam.step = file.parse(step_key)?;
    }
    trainer.n_rounds = file.parse("n_rounds")?;
    let seed_hex = file.meta("rng_seed")?;
    let seed = parse_seed(seed_hex).ok_or_else(|| file_err!("{source}: metadata 'rng_seed' is not 64 hex digits"))?;
    let mut rng: ChaCha8Rng = rand::SeedableRng::from_seed(seed);
    rng.set_stream(file.parse("rng_stream")?);
    rng.set_word_pos(file.parse("rng_word_pos")?);
    trainer.sampler.rng = rng;
    Ok((trainer, file.meta.get(PYTHON_CONFIG_KEY).cloned()))
}

fn parse_seed(hex: &str) -> Option<[u8; 32]> {
    if hex.len() != 64 || !hex.is_ascii() {
        return None;
    }
    let mut seed = [0u8; 32];
    for (i, byte) in seed.iter_mut().enumerate() {
        *byte = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).ok()?;
    }
    Some(seed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_util::random_batch;
    use crate::trainer::tests::trainer_with_demos;
    use rand::SeedableRng;

    #[test]
    fn reward_net_round_trips() {
        let mut net = RewardNet::new(5, &[8, 4], 0.95, 3, Some(vec!["a".into(), "b".into()]))
            .and_then(|net| net.with_level_weight(0.03))
            .expect("valid");
        net.norm.mean.fill(0.5);
        let bytes = net_to_bytes(&net).expect("ok");
        let back = net_from_bytes(&bytes, "mem").expect("ok");
        assert_eq!(back.params, net.params);
        assert_eq!(back.norm.mean, net.norm.mean);
        assert_eq!(back.obs_keys, net.obs_keys);
        assert_eq!(back.hidden, net.hidden);
        assert_eq!(back.level_weight, 0.03);
        assert_eq!(back.demo_range, None);
        net.set_demo_range(&ndarray::array![[0.0f32, 1.0, 2.0, 3.0, 4.0], [1.0, 0.0, 2.0, 5.0, -4.0]].view())
            .expect("ok");
        let back = net_from_bytes(&net_to_bytes(&net).expect("ok"), "mem").expect("ok");
        assert_eq!(back.demo_range, net.demo_range);
    }

    #[test]
    fn a_net_written_before_the_level_weight_existed_loads_with_the_legacy_weight() {
        let net = RewardNet::new(2, &[4], 0.9, 0, None).and_then(|net| net.with_level_weight(0.5)).expect("valid");
        let mut metadata = net_metadata(&net, NET_FORMAT);
        metadata.remove("level_weight");
        let old = serialize(&net_tensors(&net), metadata).expect("ok");
        assert_eq!(net_from_bytes(&old, "old.st").expect("ok").level_weight, LEGACY_LEVEL_WEIGHT);
        let mut metadata = net_metadata(&net, NET_FORMAT);
        metadata.insert("level_weight".into(), "-1".into());
        let text = format!("{:?}", net_from_bytes(&serialize(&net_tensors(&net), metadata).expect("ok"), "neg.st"));
        assert!(text.contains("neg.st") && text.contains("level_weight"), "{text}");
    }

    #[test]
    fn an_anchored_level_threshold_is_saved_as_its_value_and_loads_fixed() {
        let mut net = RewardNet::new(2, &[4], 0.9, 0, None).expect("valid");
        let plain = net_from_bytes(&net_to_bytes(&net).expect("saved"), "plain.st").expect("ok");
        assert_eq!(plain.level_threshold, None);
        net.set_level_anchors(&ndarray::array![[0.1f32, 0.2]].view(), &ndarray::array![[0.5f32, -0.5]].view(), 0.8)
            .expect("ok");
        let value = net.level_threshold_value().expect("anchored");
        let back = net_from_bytes(&net_to_bytes(&net).expect("saved"), "top.st").expect("ok");
        assert_eq!(back.level_threshold, Some(LevelThreshold::Fixed(value)));
        let mut metadata = net_metadata(&net, NET_FORMAT);
        metadata.insert("level_threshold".into(), "inf".into());
        let bad = serialize(&net_tensors(&net), metadata).expect("ok");
        let err = net_from_bytes(&bad, "inf.st").expect_err("refused").to_string();
        assert!(err.contains("inf.st") && err.contains("level_threshold"), "{err}");
    }

    #[test]
    fn a_half_or_inverted_demo_range_is_an_error_naming_the_file() {
        let mut net = RewardNet::new(2, &[4], 0.9, 0, None).expect("valid");
        net.set_demo_range(&ndarray::array![[0.0f32, 1.0], [1.0, 2.0]].view()).expect("ok");
        let mut inverted = net.clone();
        if let Some(range) = inverted.demo_range.as_mut() {
            std::mem::swap(&mut range.low, &mut range.high);
        }
        let text =
            format!("{:?}", net_from_bytes(&net_to_bytes(&inverted).expect("ok"), "bad.st").expect_err("inverted"));
        assert!(text.contains("bad.st") && text.contains("demo_low"), "{text}");
        let tensors: Vec<OwnedTensor> = net_tensors(&net).into_iter().filter(|t| t.name != "demo_high").collect();
        let half = serialize(&tensors, net_metadata(&net, NET_FORMAT)).expect("ok");
        let text = format!("{:?}", net_from_bytes(&half, "half.st").expect_err("half"));
        assert!(text.contains("half.st") && text.contains("together"), "{text}");
    }

    #[test]
    fn trainer_round_trips_exactly_and_continues_identically() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut a = trainer_with_demos(8);
        let (e, p) = (random_batch(20, 3, &mut rng), random_batch(20, 3, &mut rng));
        a.train_round(&e, &p).expect("ok");
        let (mut b, python_config) =
            trainer_from_bytes(&trainer_to_bytes(&a, r#"{"backend": "torch"}"#).expect("ok"), "mem").expect("ok");
        assert_eq!(python_config.as_deref(), Some(r#"{"backend": "torch"}"#));
        b.demos = a.demos.clone();
        assert_eq!(b.net, a.net);
        assert_eq!(b.disc_opt, a.disc_opt);
        assert_eq!(b.shape_opt, a.shape_opt);
        for _ in 0..3 {
            a.train_round(&e, &p).expect("ok");
            b.train_round(&e, &p).expect("ok");
        }
        assert_eq!(b.net, a.net);
        assert_eq!(b.n_rounds, a.n_rounds);
    }

    #[test]
    fn corrupt_files_are_errors() {
        let net = RewardNet::new(3, &[4], 0.9, 0, None).expect("valid");
        let bytes = net_to_bytes(&net).expect("ok");
        assert!(net_from_bytes(&bytes[..bytes.len() - 7], "cut").is_err());
        assert!(net_from_bytes(b"not a model at all", "junk").is_err());
        assert!(net_from_bytes(&[], "empty").is_err());
        assert!(trainer_from_bytes(&bytes, "net-only").is_err());
        assert_eq!(net_to_bytes(&net).expect("ok"), bytes, "saving is deterministic");
        let text = format!("{:?}", net_from_bytes(&bytes[..20], "cut.safetensors").expect_err("cut"));
        assert!(text.contains("cut.safetensors"));
    }
}
