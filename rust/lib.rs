//! phirl-core: the math of PHIRL (AIRL discriminator and progress shaping) in Rust.
//!
//! Modules go from math to bindings: `nn` (MLP, Adam, normaliser), `reward` (the AIRL shaped reward
//! net), `airl` (discriminator loss), `trainer_config` (the trainer's settings), `shaping` (progress
//! losses), `sampler` (the trainer's random draws), `trainer` (one round of Algorithm 1), `io`
//! (safetensors), `error`, and `python` (the only module that knows pyo3).

pub mod error;

pub mod airl;
pub mod io;
pub mod nn;
pub mod reward;
pub mod sampler;
pub mod shaping;
pub mod trainer;
pub mod trainer_config;

#[cfg(feature = "python")]
mod python;

#[cfg(test)]
mod test_util;
